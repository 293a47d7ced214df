"""Colour segmentation with shadow suppression (Horprasert, Harwood & Davis 1999; R7.2, ch. 7.2).

:class:`ColourSegmenter`, the default segmenter: colour distance to the background with shadow
suppression by brightness vs chromaticity distortion, then the mask cleaning every
:class:`~gaitfit.image.segmentation.Segmenter` shares (morphology, the largest connected component
or the one nearest an expected position, filling of small holes), and a refinement of the outline
by the nearer of the local subject colour and the background colour. Images, background and ROI
follow :mod:`gaitfit.image.background`.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from types import ModuleType

import cv2
import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError
from gaitfit.image.background import _CroppedBackground
from gaitfit.image.channels import channel_max, channel_min, channel_sum
from gaitfit.image.segmentation import Segmenter, _kernel

_numba: ModuleType | None
try:
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None

__all__ = ["ColourSegmenter"]

_GREY_SATURATION = 0.25  # a background up to this saturation counts as grey (the synthetic floor: 0.15)


class ColourSegmenter(Segmenter):
    """Colour distance to the background with shadow suppression (Horprasert et al. 1999).

    With the background colour E and spread s of a pixel and its current colour I (per channel,
    σ-weighted), the brightness distortion is the scale α minimising ||(I − α E)/s||:
    α = Σ I E / s² / Σ E² / s², the chromaticity distortion CD = ||(I − α E)/s|| (σ units), and the
    brightness deviation BD = (α − 1)·||E/s|| (σ units along E). A pixel is

    * foreground if CD > ``chroma_threshold``, or it is darker than any shadow
      (α < ``shadow_alpha_min`` and BD < −``brightness_threshold``), or brighter than any highlight
      (α > ``highlight_alpha_max`` and BD > ``brightness_threshold``);
    * otherwise background, shadow (α < 1: darker, same chromaticity) or highlight.

    The spread is floored at ``spread_floor_dn`` (a single background image has none, and video
    compression adds error the empty scene does not show) and capped at ``spread_max_dn`` (a
    background estimated from the trial is inflated where the subject passed).
    """

    requires_background = True

    def __init__(
        self,
        chroma_threshold: float = 5.0,
        brightness_threshold: float = 6.0,
        shadow_alpha_min: float = 0.5,
        highlight_alpha_max: float = 1.25,
        spread_floor_dn: float = 2.0,
        spread_max_dn: float = 12.0,
        edge_spread_px: float = 0.0,
        refine_px: int = 2,
        refine_alpha_min: float = 1.0,
        refine_alpha_min_chromatic: float = 0.7,
        open_px: int = 3,
        close_px: int = 5,
        keep: str = "largest",
        min_component_fraction: float = 0.0,
        expected_xy: Sequence[float] | None = None,
        fill_holes_max_fraction: float = 0.02,
    ) -> None:
        """Configure the colour segmenter.

        Parameters
        ----------
        chroma_threshold : float, optional
            Chromaticity distortion (σ units, summed over the three channels) above which a pixel is
            foreground.
        brightness_threshold : float, optional
            Brightness deviation (σ units) a too-dark or too-bright pixel must also exceed.
        shadow_alpha_min : float, optional
            Darkest brightness ratio α a shadow can have; darker pixels of the background's
            chromaticity are subject (e.g. skin before a beige floor). Synthetic shadows reach 0.55.
        highlight_alpha_max : float, optional
            Brightest ratio α still taken as background (lighting changes, vignetting).
        spread_floor_dn, spread_max_dn : float, optional
            Floor and cap (DN) of the per-pixel, per-channel spread.
        edge_spread_px : float, optional
            Expected misalignment (px) between background and image: the spread is raised by this
            times the background's colour gradient (DN/px), so background edges are not foreground.
        refine_px : int, optional
            Half-width (px) of the band around the cleaned outline whose pixels are reassigned to the
            nearer of the local subject colour and the background colour (0 disables). Removes the
            1–2 px halo that video compression rings around high-contrast edges.
        refine_alpha_min : float, optional
            Lowest brightness ratio α the refinement scales the background colour by (clipped to
            [``refine_alpha_min``, ``highlight_alpha_max``]). 1 compares band pixels with the unshadowed
            background: with ``shadow_alpha_min`` dark subject edges (shoes, shorts) would be
            explained as shadowed floor and dropped.
        refine_alpha_min_chromatic : float, optional
            The same limit where the background is coloured (saturation (max − min)/max ≥ 0.5 of its
            channels; linear from ``refine_alpha_min`` at 0.25): a shadow on a green mat stays
            green, a dark shoe does not, so there the band's shadowed floor beside a shoe goes to
            the background (on the UU rig's footage the feet's extra pixels 20 → 6 %).
        open_px, close_px, keep, min_component_fraction, expected_xy, fill_holes_max_fraction
            Mask cleaning, see :class:`Segmenter`.
        """
        super().__init__(
            open_px, close_px, keep, min_component_fraction, expected_xy, fill_holes_max_fraction
        )
        for name, v in (
            ("chroma_threshold", chroma_threshold),
            ("brightness_threshold", brightness_threshold),
            ("spread_floor_dn", spread_floor_dn),
        ):
            if not float(v) > 0:
                raise InputError(f"{name}: must be > 0, got {v}")
        if not 0.0 <= float(shadow_alpha_min) < 1.0:
            raise InputError(f"shadow_alpha_min: must be in [0, 1), got {shadow_alpha_min}")
        if not float(highlight_alpha_max) > 1.0:
            raise InputError(f"highlight_alpha_max: must be > 1, got {highlight_alpha_max}")
        if not float(spread_max_dn) >= float(spread_floor_dn):
            raise InputError(f"spread_max_dn: must be >= spread_floor_dn, got {spread_max_dn}")
        self.chroma_threshold = float(chroma_threshold)
        self.brightness_threshold = float(brightness_threshold)
        self.shadow_alpha_min = float(shadow_alpha_min)
        self.highlight_alpha_max = float(highlight_alpha_max)
        self.spread_floor_dn = float(spread_floor_dn)
        self.spread_max_dn = float(spread_max_dn)
        if not float(edge_spread_px) >= 0:
            raise InputError(f"edge_spread_px: must be >= 0, got {edge_spread_px}")
        self.edge_spread_px = float(edge_spread_px)
        if int(refine_px) < 0:
            raise InputError(f"refine_px: must be >= 0, got {refine_px}")
        self.refine_px = int(refine_px)
        if not 0.0 <= float(refine_alpha_min) <= float(highlight_alpha_max):
            raise InputError(f"refine_alpha_min: must be in [0, highlight_alpha_max], got {refine_alpha_min}")
        self.refine_alpha_min = float(refine_alpha_min)
        if not 0.0 <= float(refine_alpha_min_chromatic) <= float(highlight_alpha_max):
            raise InputError(
                "refine_alpha_min_chromatic: must be in [0, highlight_alpha_max], got "
                f"{refine_alpha_min_chromatic}"
            )
        self.refine_alpha_min_chromatic = float(refine_alpha_min_chromatic)
        # per background model (camera): (weak reference to the model, settings key, full-image weights)
        self._cache: dict[
            int, tuple[weakref.ref, tuple[float, float, float], tuple[NDArray, NDArray, NDArray]]
        ] = {}

    def _weights(self, bg: _CroppedBackground) -> tuple[NDArray, NDArray, NDArray]:
        """Per-pixel E/s² (H, W, 3), 1/s² (H, W, 3) and ||E/s||² (H, W) of the whole image.

        Computed once per background model (one entry per camera); the kernel reads them at the
        ROI's pixels, which change from frame to frame.
        """
        key = (self.spread_floor_dn, self.spread_max_dn, self.edge_spread_px)
        hit = self._cache.get(id(bg.model))
        if hit is None or hit[0]() is not bg.model or hit[1] != key:
            m = bg.model
            s = np.clip(m.spread, self.spread_floor_dn, self.spread_max_dn)
            if self.edge_spread_px > 0:
                # at background edges a sub-pixel shift or blur (compression, camera jitter) changes
                # the colour by about |grad E| per px of shift, so those pixels get a larger spread
                mean = np.ascontiguousarray(m.mean)
                gx = cv2.Sobel(mean, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
                gy = cv2.Sobel(mean, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
                g2 = (gx * gx + gy * gy).sum(axis=2, keepdims=True) / 3.0
                s = np.sqrt(s * s + np.float32(self.edge_spread_px**2) * g2)
            w = (1.0 / (s * s)).astype(np.float32)
            ew = m.mean * w
            d = np.maximum((m.mean * ew).sum(axis=2), np.float32(1e-6)).astype(np.float32)
            hit = (weakref.ref(m), key, (ew, w, d))
            if id(m) not in self._cache:  # the entry goes with its model (an IlluminationTracker makes many)
                weakref.finalize(m, self._cache.pop, id(m), None)
            self._cache[id(m)] = hit
        return hit[2]

    def _raw(self, image: NDArray, background: _CroppedBackground | None) -> tuple[NDArray, NDArray]:
        if background is None:  # segment() checks this; kept for direct callers
            raise InputError("background: ColourSegmenter needs a BackgroundModel")
        ew, w, d = self._weights(background)
        img = (
            np.ascontiguousarray(image, dtype=np.uint8)
            if image.dtype == np.uint8
            else (np.ascontiguousarray(np.clip(image, 0, 255), dtype=np.float32))
        )
        score = np.empty(image.shape[:2], np.float32)
        _horprasert(
            img,
            ew,
            w,
            d,
            background.roi[0],
            background.roi[1],
            score,
            1.0 / self.chroma_threshold,
            self.brightness_threshold,
            self.shadow_alpha_min,
            self.highlight_alpha_max,
        )
        return score > 1.0, score

    def _refine(self, mask: NDArray, image: NDArray, background: _CroppedBackground | None) -> NDArray:
        """Reassign the pixels of a thin band around the outline to the nearer of two colours.

        A boundary pixel mixes subject and background (blur, motion blur, compression); the fixed
        threshold takes it as subject as soon as the subject part is detectable. It is subject if it is
        nearer the local subject colour (the mean over interior pixels in a window) than the
        background colour (scaled by its brightness ratio α, clipped to [``refine_alpha_min``,
        ``highlight_alpha_max``]; by default the unshadowed background, so a dark subject edge pixel
        is not explained as shadow).
        """
        r = self.refine_px
        if r <= 0 or background is None or not mask.any():
            return mask
        m8 = mask.view(np.uint8)
        x, y, w, h = cv2.boundingRect(m8)
        pad = 2 * r + 2
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(mask.shape[1], x + w + pad), min(mask.shape[0], y + h + pad)
        sub = m8[y0:y1, x0:x1]
        k = _kernel(2 * r + 1)
        inner = cv2.erode(sub, k)
        band = (cv2.dilate(sub, k) > 0) & (inner == 0)
        i = image[y0:y1, x0:x1].astype(np.float32)
        win = (4 * r + 3, 4 * r + 3)
        wsum = cv2.boxFilter(inner.astype(np.float32), -1, win, normalize=False)
        fsum = cv2.boxFilter(i * inner[..., None], -1, win, normalize=False)
        ok = band & (wsum > 0.5)
        # the band's pixels by index (np.take): a boolean mask over a colour image costs ~10× more
        at = np.flatnonzero(ok)
        C = i.shape[2]
        fg = np.take(fsum.reshape(-1, C), at, axis=0) / np.take(wsum.reshape(-1), at)[:, None]
        ii = np.take(i.reshape(-1, C), at, axis=0)
        # background.mean is the model's mean cut to the ROI: the pixels by their place in the model
        full, (rx, ry) = background.model.mean, background.roi[:2]
        rows, cols = np.divmod(at, x1 - x0)
        e = np.take(full.reshape(-1, C), (rows + y0 + ry) * full.shape[1] + cols + x0 + rx, axis=0)
        lo: float | NDArray = self.refine_alpha_min
        if self.refine_alpha_min_chromatic < self.refine_alpha_min:
            # on a coloured floor a shadow keeps the floor's hue, which a dark shoe does not share:
            # there band pixels may be explained as shadowed background (saturation 0.25 → 0.5)
            top = channel_max(e)
            sat = (top - channel_min(e)) / np.maximum(top, 1.0)
            w = np.clip((sat - _GREY_SATURATION) / _GREY_SATURATION, 0.0, 1.0)
            lo = self.refine_alpha_min + w * (self.refine_alpha_min_chromatic - self.refine_alpha_min)
        alpha = np.clip(
            channel_sum(ii * e) / np.maximum(channel_sum(e * e), 1e-6), lo, self.highlight_alpha_max
        )
        d_bg = channel_sum((ii - alpha[:, None] * e) ** 2)
        d_fg = channel_sum((ii - fg) ** 2)
        out = sub.astype(bool)
        out[ok] = d_fg < d_bg
        # reassignment can cut a thin part (a chair leg, a finger) off: keep only the pieces that
        # hold interior pixels, so the refined mask has no more components than the cleaned one
        n, lab = cv2.connectedComponents(out.view(np.uint8), connectivity=8)
        if n > 2:
            held = np.zeros(n, bool)
            held[lab[inner > 0]] = True  # type: ignore[index]  # cv2 stubs: int32 labels typed as an int or float MatLike
            held[0] = False
            if held.any():
                out = held[lab]  # type: ignore[index]  # cv2 stubs: int32 labels typed as an int or float MatLike
        res = mask.copy()
        res[y0:y1, x0:x1] = out
        return res


if _numba is not None:
    # serial on purpose: faster than numba's thread pool on the subject's crops (3.7 vs 4.9 ms per
    # 640×480 image), and no thread pool in a process that forks workers (gaitfit analyze)
    @_numba.njit(cache=True, fastmath=True, nogil=True)
    def _horprasert(img, ew, w, d, x0, y0, score, inv_cd, bd_thr, a_min, a_max):  # noqa: ANN001, ANN202
        """The score of the crop ``img`` whose pixel (0, 0) is (x0, y0) of the full-image weights."""
        H, W = score.shape
        for y in range(H):
            for x in range(W):
                i0, i1, i2 = np.float32(img[y, x, 0]), np.float32(img[y, x, 1]), np.float32(img[y, x, 2])
                u, v = x + x0, y + y0
                num = i0 * ew[v, u, 0] + i1 * ew[v, u, 1] + i2 * ew[v, u, 2]
                q = i0 * i0 * w[v, u, 0] + i1 * i1 * w[v, u, 1] + i2 * i2 * w[v, u, 2]
                dd = d[v, u]
                alpha = num / dd
                c2 = q - alpha * num
                sc = np.float32(np.sqrt(c2 if c2 > 0 else 0.0) * inv_cd)
                bd = (alpha - 1.0) * np.sqrt(dd)
                if (alpha < a_min and bd < -bd_thr) or (alpha > a_max and bd > bd_thr):
                    sc = max(sc, np.float32(1.001))
                score[y, x] = sc

else:  # pragma: no cover - numba is a dependency; this keeps the module importable without it

    def _horprasert(img, ew, w, d, x0, y0, score, inv_cd, bd_thr, a_min, a_max):  # noqa: ANN001, ANN202
        h, w_ = score.shape
        ew, w, d = ew[y0 : y0 + h, x0 : x0 + w_], w[y0 : y0 + h, x0 : x0 + w_], d[y0 : y0 + h, x0 : x0 + w_]
        i = img.astype(np.float32)
        num = (i * ew).sum(axis=2)
        q = (i * i * w).sum(axis=2)
        alpha = num / d
        # ||(I - αE)/s||² = Σ I²/s² - α Σ I E/s²  (α minimises it)
        sc = np.sqrt(np.maximum(q - alpha * num, 0.0)) * np.float32(inv_cd)
        bd = (alpha - 1.0) * np.sqrt(d)
        out = ((alpha < a_min) & (bd < -bd_thr)) | ((alpha > a_max) & (bd > bd_thr))
        sc[out] = np.maximum(sc[out], 1.001)
        score[...] = sc
