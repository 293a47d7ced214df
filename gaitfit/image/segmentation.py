"""Silhouette segmentation of the subject against a static background (R7.2, Calow 2005 ch. 7.2).

A :class:`BackgroundModel` holds, per camera, the per-pixel colour of the empty scene and its spread;
it is built from empty-scene images (``background/``) or estimated from the trial itself (temporal
median over frames spread through the trial while the subject moves).

Segmenters share one shape (STYLE "Interchangeable algorithms share a shape"): configuration in
``__init__``, data in :meth:`Segmenter.segment` which returns ``self``, results in trailing-underscore
attributes (``mask_``, ``score_``, ...).

* :class:`ColourSegmenter` (default): colour distance to the background with shadow suppression by
  brightness vs chromaticity distortion (Horprasert, Harwood & Davis 1999), morphology, the largest
  connected component (or the one nearest an expected position) and filling of small holes.
* :class:`ThresholdSegmenter`: the source's mode for a dark (black cloth) background: a fixed grey
  threshold inside a rectangular region of interest.

Images are ``(H, W, 3)`` uint8 (any channel order, as long as image and background use the same one)
or ``(H, W)`` grey; pixel coordinates are ``(x, y)`` = (column, row), origin at the top-left pixel.
A region of interest ``roi`` is ``(x0, y0, x1, y1)`` px, half-open: columns ``x0 <= x < x1``, rows
``y0 <= y < y1``.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError

try:
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None

__all__ = [
    "BackgroundModel",
    "Segmenter",
    "ColourSegmenter",
    "ThresholdSegmenter",
    "iou",
]

Roi = tuple[int, int, int, int]

_MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution times this is its standard deviation
_GREY_SATURATION = 0.25  # a background up to this saturation counts as grey (the synthetic floor: 0.15)


def _as_image(image: ArrayLike, name: str) -> NDArray:
    """``image`` as an (H, W, 3) array (grey images are repeated into three channels)."""
    a = np.asarray(image)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise InputError(f"{name}: expected an image of shape (H, W, 3) or (H, W), got {np.shape(image)}")
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise InputError(f"{name}: expected a numeric image, got dtype {a.dtype}")
    return a


def _check_roi(roi: Sequence[int] | None, shape: tuple[int, int], name: str = "roi") -> Roi:
    """The ROI clipped to the image; the whole image when ``roi`` is None."""
    H, W = shape
    if roi is None:
        return 0, 0, W, H
    try:
        x0, y0, x1, y1 = (int(v) for v in roi)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected (x0, y0, x1, y1) in px, got {roi!r}") from None
    x0, x1 = max(0, x0), min(W, x1)
    y0, y1 = max(0, y0), min(H, y1)
    if x1 <= x0 or y1 <= y0:
        raise InputError(f"{name}: {roi!r} is empty inside the {W}x{H} image")
    return x0, y0, x1, y1


@dataclass(frozen=True, eq=False)
class BackgroundModel:
    """Per-pixel colour of the empty scene and its spread, for one camera.

    Attributes
    ----------
    mean : ndarray, shape (H, W, 3), float32, DN
        Colour of the empty scene (robust: median over the images when there are three or more).
    spread : ndarray, shape (H, W, 3), float32, DN
        Per-pixel, per-channel standard deviation (robust: 1.4826 MAD when there are three or more
        images; zero from a single image). Segmenters apply their own floor to it.
    n_images : int
        Number of images the model was estimated from.

    Both arrays are read-only.
    """

    mean: NDArray
    spread: NDArray
    n_images: int = 1

    def __post_init__(self) -> None:
        mean = _as_image(self.mean, "mean").astype(np.float32)
        spread = _as_image(self.spread, "spread").astype(np.float32)
        if spread.shape != mean.shape:
            raise InputError(f"spread: shape {spread.shape} differs from mean's {mean.shape}")
        if not (np.isfinite(mean).all() and np.isfinite(spread).all()) or (spread < 0).any():
            raise InputError("mean/spread: must be finite and spread >= 0")
        mean.flags.writeable = False
        spread.flags.writeable = False
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "spread", spread)

    @property
    def shape(self) -> tuple[int, int]:
        """Image size ``(H, W)`` in px."""
        return self.mean.shape[0], self.mean.shape[1]

    @classmethod
    def from_images(cls, images: ArrayLike | Iterable[ArrayLike]) -> BackgroundModel:
        """Background model from one or more empty-scene images.

        Parameters
        ----------
        images : ndarray, shape (H, W, 3) or (H, W), or a sequence of them, or (N, H, W, 3)
            Images of the scene without the subject, all of the same size.

        Returns
        -------
        BackgroundModel
            Median and 1.4826 MAD per pixel for N >= 3; mean and standard deviation for N = 2;
            the image and zero spread for N = 1.

        Raises
        ------
        InputError
            No images, or images of different shapes.
        """
        stack = _stack(images, "images")
        return cls._from_stack(stack)

    @classmethod
    def from_frames(
        cls, frames: ArrayLike | Iterable[ArrayLike], n_samples: int = 25, n_frames: int | None = None
    ) -> BackgroundModel:
        """Background model estimated from the trial itself (subject present but moving).

        The temporal median of ``n_samples`` frames spread evenly through the trial is the background
        wherever the subject covers a pixel in fewer than half of the sampled frames; the spread is
        the 1.4826 MAD over the same frames (inflated where the subject passes; segmenters cap it).

        Parameters
        ----------
        frames : sequence or iterator of ndarray (H, W, 3) or (H, W), or an array (N, H, W, 3)
            The trial's frames of one camera. An iterator is consumed once; only the sampled frames
            are kept in memory, but then ``n_frames`` must give its length for even spreading
            (otherwise every frame is kept and sampled afterwards).
        n_samples : int, optional
            Number of frames to take the median over (all frames when there are fewer).
        n_frames : int or None, optional
            Length of ``frames`` when it is an iterator without ``len``.

        Returns
        -------
        BackgroundModel

        Raises
        ------
        InputError
            ``n_samples`` < 1, no frames, or frames of different shapes.
        """
        if int(n_samples) < 1:
            raise InputError(f"n_samples: must be >= 1, got {n_samples}")
        n_samples = int(n_samples)
        if hasattr(frames, "__len__") and hasattr(frames, "__getitem__"):
            n = len(frames)  # type: ignore[arg-type]
            if n == 0:
                raise InputError("frames: no frames given")
            idx = np.unique(np.linspace(0, n - 1, min(n, n_samples)).round().astype(int))
            picked = [frames[int(i)] for i in idx]  # type: ignore[index]
        elif n_frames is not None:
            want = set(
                np.unique(
                    np.linspace(0, int(n_frames) - 1, min(int(n_frames), n_samples)).round().astype(int)
                ).tolist()
            )
            picked = [f for i, f in enumerate(frames) if i in want]  # type: ignore[union-attr]
        else:
            allf = list(frames)  # type: ignore[arg-type]
            if not allf:
                raise InputError("frames: no frames given")
            idx = np.unique(np.linspace(0, len(allf) - 1, min(len(allf), n_samples)).round().astype(int))
            picked = [allf[int(i)] for i in idx]
        return cls._from_stack(_stack(picked, "frames"))

    @classmethod
    def _from_stack(cls, stack: NDArray) -> BackgroundModel:
        n = stack.shape[0]
        if n >= 3:
            mean = np.median(stack, axis=0)
            spread = _MAD_TO_SIGMA * np.median(np.abs(stack - mean), axis=0)
        elif n == 2:
            mean = stack.mean(axis=0)
            spread = stack.std(axis=0, ddof=1)
        else:
            mean = stack[0]
            spread = np.zeros_like(mean)
        return cls(mean.astype(np.float32), spread.astype(np.float32), n)


def _stack(images: ArrayLike | Iterable[ArrayLike], name: str) -> NDArray:
    """Images as one float32 array (N, H, W, 3)."""
    if isinstance(images, np.ndarray) and images.ndim in (2, 3):
        seq = [images]
    elif isinstance(images, np.ndarray) and images.ndim == 4:
        seq = list(images)
    else:
        seq = list(images)  # type: ignore[arg-type]
    if not seq:
        raise InputError(f"{name}: no images given")
    out = [_as_image(im, f"{name}[{i}]") for i, im in enumerate(seq)]
    for i, im in enumerate(out):
        if im.shape != out[0].shape:
            raise InputError(f"{name}[{i}]: shape {im.shape} differs from {name}[0]'s {out[0].shape}")
    return np.stack(out).astype(np.float32)


class Segmenter:
    """Base class of silhouette segmenters.

    Subclasses implement :meth:`_raw` (per-pixel foreground decision inside the ROI); this class
    validates inputs, applies the ROI and the shared mask cleaning.

    Attributes
    ----------
    mask_ : ndarray, shape (H, W), bool
        The subject's silhouette after cleaning (set by :meth:`segment`).
    score_ : ndarray, shape (H, W), float32
        Per-pixel foreground score in units of the decision threshold: > 1 is foreground before
        cleaning; 0 outside the ROI.
    raw_mask_ : ndarray, shape (H, W), bool
        The per-pixel decision before morphology and component selection.
    n_components_ : int
        Number of connected components of the raw mask after opening (before selection).
    roi_ : tuple of int
        The ROI used, ``(x0, y0, x1, y1)`` px.
    """

    requires_background: bool = False

    def __init__(
        self,
        open_px: int = 3,
        close_px: int = 5,
        keep: str = "largest",
        min_component_fraction: float = 0.0,
        expected_xy: Sequence[float] | None = None,
        fill_holes_max_fraction: float = 0.02,
    ) -> None:
        """Configure the mask cleaning shared by all segmenters.

        Parameters
        ----------
        open_px, close_px : int, optional
            Diameters (px) of the elliptic kernels of the morphological opening (removes specks) and
            closing (bridges thin gaps); 0 or 1 disables a step.
        keep : {"largest", "nearest", "all"}, optional
            Which connected component(s) to keep: the largest one, the one nearest ``expected_xy``
            (falls back to the largest when no position is given), or all.
        min_component_fraction : float, optional
            Also keep every other component whose area is at least this fraction of the kept
            one's (0 keeps only one; with ``keep="all"`` components smaller than this fraction of the
            largest are dropped).
        expected_xy : (x, y) px or None, optional
            Default expected subject position for ``keep="nearest"``.
        fill_holes_max_fraction : float, optional
            Fill holes of the kept silhouette smaller than this fraction of its area (0 disables; 1
            fills all). Larger holes, such as the gap between an arm and the trunk, stay.
        """
        if keep not in ("largest", "nearest", "all"):
            raise InputError(f"keep: expected 'largest', 'nearest' or 'all', got {keep!r}")
        for name, v in (("open_px", open_px), ("close_px", close_px)):
            if int(v) < 0:
                raise InputError(f"{name}: must be >= 0, got {v}")
        if not 0.0 <= float(min_component_fraction) <= 1.0:
            raise InputError(f"min_component_fraction: must be in [0, 1], got {min_component_fraction}")
        if not 0.0 <= float(fill_holes_max_fraction) <= 1.0:
            raise InputError(f"fill_holes_max_fraction: must be in [0, 1], got {fill_holes_max_fraction}")
        self.open_px = int(open_px)
        self.close_px = int(close_px)
        self.keep = keep
        self.min_component_fraction = float(min_component_fraction)
        self.expected_xy = None if expected_xy is None else _check_xy(expected_xy)
        self.fill_holes_max_fraction = float(fill_holes_max_fraction)

    def segment(
        self,
        image: ArrayLike,
        background: BackgroundModel | None = None,
        roi: Sequence[int] | None = None,
        expected_xy: Sequence[float] | None = None,
    ) -> Segmenter:
        """Segment the subject in one camera image.

        Parameters
        ----------
        image : ndarray, shape (H, W, 3) or (H, W)
            Camera image, DN (uint8 or float in 0..255).
        background : BackgroundModel or None
            The camera's background model, of the same size (required by :class:`ColourSegmenter`).
        roi : (x0, y0, x1, y1) px or None
            Region of interest; the mask is False outside.
        expected_xy : (x, y) px or None
            Expected subject position (e.g. the projected pelvis) for ``keep="nearest"``; overrides
            the one given at construction.

        Returns
        -------
        Segmenter
            ``self``, with ``mask_``, ``score_``, ``raw_mask_``, ``n_components_``, ``roi_`` set.

        Raises
        ------
        InputError
            Bad image shape, missing or mismatched background, bad ROI.
        """
        img = _as_image(image, "image")
        H, W = img.shape[:2]
        if background is not None:
            if not isinstance(background, BackgroundModel):
                raise InputError(f"background: expected a BackgroundModel, got {type(background).__name__}")
            if background.shape != (H, W):
                raise InputError(
                    f"background: size {background.shape[1]}x{background.shape[0]} differs from the "
                    f"image's {W}x{H}"
                )
        elif self.requires_background:
            raise InputError(f"background: {type(self).__name__} needs a BackgroundModel")
        x0, y0, x1, y1 = self.roi_ = _check_roi(roi, (H, W))
        xy = self.expected_xy if expected_xy is None else _check_xy(expected_xy)
        crop = img[y0:y1, x0:x1]
        bg = None if background is None else _CroppedBackground(background, (x0, y0, x1, y1))
        raw, score = self._raw(crop, bg)
        clean, ncomp = self._clean(raw, None if xy is None else (xy[0] - x0, xy[1] - y0))
        clean = self._refine(clean, crop, bg)
        self.mask_ = np.zeros((H, W), bool)
        self.mask_[y0:y1, x0:x1] = clean
        self.raw_mask_ = np.zeros((H, W), bool)
        self.raw_mask_[y0:y1, x0:x1] = raw
        self.score_ = np.zeros((H, W), np.float32)
        self.score_[y0:y1, x0:x1] = score
        self.n_components_ = ncomp
        return self

    def _raw(self, image: NDArray, background: _CroppedBackground | None) -> tuple[NDArray, NDArray]:
        """Per-pixel decision (h, w) bool and score (h, w) float32 on the ROI crop."""
        raise NotImplementedError

    def _refine(self, mask: NDArray, image: NDArray, background: _CroppedBackground | None) -> NDArray:
        """Optional outline refinement of the cleaned mask (h, w) bool; none by default."""
        return mask

    def _clean(self, raw: NDArray, xy: tuple[float, float] | None) -> tuple[NDArray, int]:
        """Morphology, component selection and hole filling; returns (mask bool, n components)."""
        m = raw.view(np.uint8) if raw.dtype == bool else raw.astype(np.uint8)
        if self.open_px > 1:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _kernel(self.open_px))
        if self.close_px > 1:  # before the selection, so a limb cut by a background edge stays joined
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _kernel(self.close_px))
        n, labels, stats, cents = cv2.connectedComponentsWithStats(m, connectivity=8)
        ncomp = n - 1
        if ncomp == 0:
            return np.zeros(raw.shape, bool), 0
        areas = stats[1:, cv2.CC_STAT_AREA]
        if self.keep == "all":
            keep = np.flatnonzero(areas >= self.min_component_fraction * areas.max()) + 1
        else:
            if self.keep == "nearest" and xy is not None:
                main = _nearest_component(labels, stats, xy)
            else:
                main = int(np.argmax(areas)) + 1
            keep = [main]
            if self.min_component_fraction > 0:
                extra = np.flatnonzero(areas >= self.min_component_fraction * areas[main - 1]) + 1
                keep = sorted(set(keep) | set(extra.tolist()))
        lut = np.zeros(n, np.uint8)
        lut[np.asarray(keep)] = 1
        m = lut[labels]
        if self.fill_holes_max_fraction > 0:
            m = _fill_holes(m, self.fill_holes_max_fraction)
        return m.astype(bool), ncomp


def _check_xy(xy: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(xy, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.isfinite(a).all():
        raise InputError(f"expected_xy: expected a finite (x, y) in px, got {xy!r}")
    return float(a[0]), float(a[1])


def _kernel(d: int) -> NDArray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))


def _nearest_component(labels: NDArray, stats: NDArray, xy: tuple[float, float]) -> int:
    """Label of the component with a pixel nearest ``xy`` (first by bounding box, then exactly)."""
    x, y = xy
    left, top = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
    right = left + stats[1:, cv2.CC_STAT_WIDTH] - 1
    bottom = top + stats[1:, cv2.CC_STAT_HEIGHT] - 1
    dx = np.maximum(0, np.maximum(left - x, x - right))
    dy = np.maximum(0, np.maximum(top - y, y - bottom))
    box_d = np.hypot(dx, dy)
    best, best_d = 0, np.inf
    for k in np.argsort(box_d):
        if box_d[k] >= best_d:
            break
        ys, xs = np.nonzero(labels[top[k] : bottom[k] + 1, left[k] : right[k] + 1] == k + 1)
        d = np.sqrt(((xs + left[k] - x) ** 2 + (ys + top[k] - y) ** 2).min())
        if d < best_d:
            best, best_d = int(k) + 1, d
    return best


def _fill_holes(mask: NDArray, max_fraction: float) -> NDArray:
    """Fill holes (background regions not touching the border) smaller than a fraction of the area."""
    area = int(cv2.countNonZero(mask))
    if area == 0:
        return mask
    x, y, w, h = cv2.boundingRect(mask)
    sub = mask[y : y + h, x : x + w]
    inv = np.pad(1 - sub, 1, constant_values=1)  # a frame of background joins all outside regions
    n, lab, st, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
    outside = lab[0, 0]
    holes = np.ones(n, bool)
    holes[0] = False  # label 0 is the silhouette itself
    holes[outside] = False
    holes &= st[:, cv2.CC_STAT_AREA] <= max_fraction * area
    if not holes[1:].any():
        return mask
    out = mask.copy()
    out[y : y + h, x : x + w] |= holes[lab[1:-1, 1:-1]].view(np.uint8)
    return out


class _CroppedBackground:
    """Background arrays cut to the ROI (views, no copies)."""

    def __init__(self, model: BackgroundModel, roi: Roi) -> None:
        x0, y0, x1, y1 = roi
        self.model = model
        self.roi = roi
        self.mean = model.mean[y0:y1, x0:x1]
        self.spread = model.spread[y0:y1, x0:x1]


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
        """Per-pixel E/s² (h, w, 3), 1/s² (h, w, 3) and ||E/s||² (h, w) in the ROI.

        Computed once per background model for the whole image (one entry per camera) and cut
        to the ROI, which changes from frame to frame.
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
        x0, y0, x1, y1 = bg.roi
        ew, w, d = hit[2]
        return (
            np.ascontiguousarray(ew[y0:y1, x0:x1]),
            np.ascontiguousarray(w[y0:y1, x0:x1]),
            np.ascontiguousarray(d[y0:y1, x0:x1]),
        )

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
        fg = fsum[ok] / wsum[ok][:, None]
        e = background.mean[y0:y1, x0:x1][ok]
        ii = i[ok]
        lo: float | NDArray = self.refine_alpha_min
        if self.refine_alpha_min_chromatic < self.refine_alpha_min:
            # on a coloured floor a shadow keeps the floor's hue, which a dark shoe does not share:
            # there band pixels may be explained as shadowed background (saturation 0.25 → 0.5)
            top = e.max(1)
            sat = (top - e.min(1)) / np.maximum(top, 1.0)
            w = np.clip((sat - _GREY_SATURATION) / _GREY_SATURATION, 0.0, 1.0)
            lo = self.refine_alpha_min + w * (self.refine_alpha_min_chromatic - self.refine_alpha_min)
        alpha = np.clip((ii * e).sum(1) / np.maximum((e * e).sum(1), 1e-6), lo, self.highlight_alpha_max)
        d_bg = ((ii - alpha[:, None] * e) ** 2).sum(1)
        d_fg = ((ii - fg) ** 2).sum(1)
        out = sub.astype(bool)
        out[ok] = d_fg < d_bg
        # reassignment can cut a thin part (a chair leg, a finger) off: keep only the pieces that
        # hold interior pixels, so the refined mask has no more components than the cleaned one
        n, lab = cv2.connectedComponents(out.view(np.uint8), connectivity=8)
        if n > 2:
            held = np.zeros(n, bool)
            held[np.unique(lab[inner > 0])] = True
            held[0] = False
            if held.any():
                out = held[lab]
        res = mask.copy()
        res[y0:y1, x0:x1] = out
        return res


if _numba is not None:
    # serial on purpose: faster than numba's thread pool on the subject's crops (3.7 vs 4.9 ms per
    # 640×480 image), and no thread pool in a process that forks workers (gaitfit analyze)
    @_numba.njit(cache=True, fastmath=True)
    def _horprasert(img, ew, w, d, score, inv_cd, bd_thr, a_min, a_max):  # noqa: ANN001, ANN202
        H, W = score.shape
        for y in range(H):
            for x in range(W):
                i0, i1, i2 = np.float32(img[y, x, 0]), np.float32(img[y, x, 1]), np.float32(img[y, x, 2])
                num = i0 * ew[y, x, 0] + i1 * ew[y, x, 1] + i2 * ew[y, x, 2]
                q = i0 * i0 * w[y, x, 0] + i1 * i1 * w[y, x, 1] + i2 * i2 * w[y, x, 2]
                dd = d[y, x]
                alpha = num / dd
                c2 = q - alpha * num
                sc = np.float32(np.sqrt(c2 if c2 > 0 else 0.0) * inv_cd)
                bd = (alpha - 1.0) * np.sqrt(dd)
                if (alpha < a_min and bd < -bd_thr) or (alpha > a_max and bd > bd_thr):
                    sc = max(sc, np.float32(1.001))
                score[y, x] = sc

else:  # pragma: no cover - numba is a dependency; this keeps the module importable without it

    def _horprasert(img, ew, w, d, score, inv_cd, bd_thr, a_min, a_max):  # noqa: ANN001, ANN202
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


class ThresholdSegmenter(Segmenter):
    """Fixed grey threshold inside a region of interest, for a dark (black cloth) background.

    The source's mode (Calow 2005 ch. 7.2): background and floor covered in matt black stage cloth,
    a fixed threshold set during calibration and a rectangular ROI per camera give near-optimal
    masks without shadow problems. The grey value is the mean of the channels; a pixel is foreground
    if it exceeds ``threshold_dn`` (or, when a background model is given, if it exceeds the
    background's grey value by ``threshold_dn``).
    """

    def __init__(
        self,
        threshold_dn: float = 40.0,
        roi: Sequence[int] | None = None,
        open_px: int = 3,
        close_px: int = 5,
        keep: str = "largest",
        min_component_fraction: float = 0.0,
        expected_xy: Sequence[float] | None = None,
        fill_holes_max_fraction: float = 0.02,
    ) -> None:
        """Configure the threshold segmenter.

        Parameters
        ----------
        threshold_dn : float, optional
            Grey threshold (DN of 255).
        roi : (x0, y0, x1, y1) px or None, optional
            Default region of interest of this camera (``segment(roi=...)`` overrides it).
        open_px, close_px, keep, min_component_fraction, expected_xy, fill_holes_max_fraction
            Mask cleaning, see :class:`Segmenter`.
        """
        super().__init__(
            open_px, close_px, keep, min_component_fraction, expected_xy, fill_holes_max_fraction
        )
        if not np.isfinite(threshold_dn) or threshold_dn < 0:
            raise InputError(f"threshold_dn: must be a finite value >= 0, got {threshold_dn}")
        self.threshold_dn = float(threshold_dn)
        self.roi = None if roi is None else tuple(int(v) for v in roi)

    def segment(
        self,
        image: ArrayLike,
        background: BackgroundModel | None = None,
        roi: Sequence[int] | None = None,
        expected_xy: Sequence[float] | None = None,
    ) -> ThresholdSegmenter:
        """Segment by threshold; see :meth:`Segmenter.segment` (``roi`` defaults to the configured one)."""
        super().segment(image, background, self.roi if roi is None else roi, expected_xy)
        return self

    def _raw(self, image: NDArray, background: _CroppedBackground | None) -> tuple[NDArray, NDArray]:
        grey = image.astype(np.float32).mean(axis=2)
        if background is not None:
            grey -= background.mean.mean(axis=2)
        score = grey * np.float32(1.0 / max(self.threshold_dn, 1e-6))
        return score > 1.0, score


def iou(mask: ArrayLike, truth: ArrayLike) -> float:
    """Intersection over union of two masks.

    Parameters
    ----------
    mask, truth : ndarray, shape (H, W)
        Masks (nonzero = foreground).

    Returns
    -------
    float
        |mask ∧ truth| / |mask ∨ truth| in [0, 1]; 1.0 when both are empty.

    Raises
    ------
    InputError
        The masks are not 2-D or differ in shape.
    """
    a, b = np.asarray(mask), np.asarray(truth)
    if a.ndim != 2:
        raise InputError(f"mask: expected shape (H, W), got {a.shape}")
    if b.shape != a.shape:
        raise InputError(f"truth: shape {b.shape} differs from mask's {a.shape}")
    a, b = a.astype(bool), b.astype(bool)
    union = int(np.count_nonzero(a | b))
    if union == 0:
        return 1.0
    return int(np.count_nonzero(a & b)) / union
