"""Silhouette segmentation of the subject against a static background (R7.2, Calow 2005 ch. 7.2).

Segmenters share one shape (STYLE "Interchangeable algorithms share a shape"): configuration in
``__init__``, data in :meth:`Segmenter.segment` which returns ``self``, results in trailing-underscore
attributes (``mask_``, ``score_``, ...). The background they compare with is a
:class:`~gaitfit.image.background.BackgroundModel`.

* :class:`~gaitfit.image.colour_segmenter.ColourSegmenter` (default, its own module): colour
  distance to the background with shadow suppression by brightness vs chromaticity distortion
  (Horprasert, Harwood & Davis 1999).
* :class:`ThresholdSegmenter`: the source's mode for a dark (black cloth) background: a fixed grey
  threshold inside a rectangular region of interest.

Both clean the per-pixel decision the same way (:class:`Segmenter`): morphology, the largest
connected component (or the one nearest an expected position) and filling of small holes.
:func:`iou` measures a mask against the truth.

Images are ``(H, W, 3)`` uint8 (any channel order, as long as image and background use the same one)
or ``(H, W)`` grey; pixel coordinates are ``(x, y)`` = (column, row), origin at the top-left pixel.
A region of interest ``roi`` is ``(x0, y0, x1, y1)`` px, half-open: columns ``x0 <= x < x1``, rows
``y0 <= y < y1``.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.image.background import BackgroundModel, _as_image, _check_roi, _CroppedBackground

__all__ = [
    "Segmenter",
    "ThresholdSegmenter",
    "iou",
]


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
        m: NDArray = raw.view(np.uint8) if raw.dtype == bool else raw.astype(np.uint8)
        if self.open_px > 1:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _kernel(self.open_px))
        if self.close_px > 1:  # before the selection, so a limb cut by a background edge stays joined
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _kernel(self.close_px))
        n, labels, stats, cents = cv2.connectedComponentsWithStats(m, connectivity=8)
        ncomp = n - 1
        if ncomp == 0:
            return np.zeros(raw.shape, bool), 0
        areas = stats[1:, cv2.CC_STAT_AREA]
        keep: NDArray | list[int]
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
        m = lut[labels]  # type: ignore[index]  # cv2 stubs: int32 labels typed as an int or float MatLike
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
    out[y : y + h, x : x + w] |= holes[lab[1:-1, 1:-1]].view(np.uint8)  # type: ignore[index]  # cv2 stubs: int32 labels typed as an int or float MatLike
    return out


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
