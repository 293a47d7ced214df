"""The background model follows slow changes of the light during a recording (R7.2, docs/segmentation.md)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.image.background import _MAD_TO_SIGMA, BackgroundModel, _as_image, _check_roi
from gaitfit.image.channels import channel_min

__all__ = ["IlluminationTracker"]


class IlluminationTracker:
    """A camera's background model that follows slow changes of the illumination (R7.2).

    Daylight, auto exposure and white balance change a scene's brightness over a recording; a
    static model then sees the whole floor as foreground once the change passes the segmenter's
    highlight limit (α > 1.25), or loses dark parts of the subject as it darkens. The change is
    smooth across the image, so it is estimated as a gain field per colour channel: every
    ``every`` frames, from the ratio image / empty scene at the pixels away from the subject
    (outside its box — the ROI the frame was segmented in — and outside the silhouette's bounding
    box grown by ``margin`` of its size, so that the subject's shadow stays out), smoothed by a
    quadratic in the image coordinates (:meth:`_smooth_field`). The gain is taken relative to the
    first frame's: what is followed is the change *during* the recording, and the offset between
    the empty-scene images and the trial's start is left as the segmenter meets it today (within
    ±25 % the brightness ratio α absorbs it; the synthetic rooms' background images, for one,
    lack the frames' vignetting, up to 11 % in the corners). The relative gain is smoothed
    over time (``smoothing``) and interpolated to every pixel, and the model's mean and spread are
    those of the empty scene times it (the mean clipped at 255 DN, where the sensor saturates).
    Measured against the *empty scene*, never against the previous estimate, so nothing the
    subject does is absorbed into the background.

    While the relative gain stays within ``tolerance`` of one the empty scene's own model is used,
    so a scene of constant light is segmented exactly as without the tracker.

    Parameters
    ----------
    background : BackgroundModel
        The empty scene.
    every : int, default 5
        Frames between gain estimates.
    grid : (columns, rows), default (8, 6)
        Tiles on whose centres the gain field is evaluated, compared with ``tolerance`` and
        interpolated to every pixel.
    margin : float, default 0.5
        Growth of the silhouette's bounding box (fraction of its width and height) excluded.
    smoothing : float, default 0.5
        Weight of a new estimate against the current gain.
    tolerance : float, default 0.05
        Largest change of the gain that leaves the current model in use (and largest |gain − 1| for
        which that is the empty scene's). The segmenter's brightness ratio α absorbs a gain of a few
        per cent; updating for less would follow compression and noise.

    Attributes
    ----------
    model : BackgroundModel
        The model to segment the next frame with.
    gain_ : ndarray, shape (rows, columns, channels), float32
        The illumination's change since the first frame, per tile.
    updates_ : int
        How often the model was replaced.
    """

    def __init__(
        self,
        background: BackgroundModel,
        every: int = 5,
        grid: tuple[int, int] = (8, 6),
        margin: float = 0.5,
        smoothing: float = 0.5,
        tolerance: float = 0.05,
    ) -> None:
        if not isinstance(background, BackgroundModel):
            raise InputError(f"background: expected a BackgroundModel, got {type(background).__name__}")
        if int(every) < 1:
            raise InputError(f"every: must be >= 1, got {every}")
        if len(grid) != 2 or min(int(g) for g in grid) < 1:
            raise InputError(f"grid: expected two tile counts >= 1, got {grid!r}")
        if not 0.0 < float(smoothing) <= 1.0:
            raise InputError(f"smoothing: must be in (0, 1], got {smoothing}")
        self.empty = background
        self.model = background
        self.every = int(every)
        self.grid = (int(grid[0]), int(grid[1]))
        self.margin = float(margin)
        self.smoothing = float(smoothing)
        self.tolerance = float(tolerance)
        channels = 1 if background.mean.ndim == 2 else background.mean.shape[2]
        self.gain_ = np.ones((self.grid[1], self.grid[0], channels), np.float32)
        self._applied = self.gain_.copy()
        self._reference: NDArray | None = None  # the first frame's gain against the empty scene
        self._count = 0
        self.updates_ = 0

    def update(self, image: ArrayLike, mask: ArrayLike, roi: Sequence[int] | None = None) -> BackgroundModel:
        """Take in a segmented frame; the model to segment the next one with.

        Parameters
        ----------
        image : ndarray, shape (H, W, 3) or (H, W)
            The frame, as given to the segmenter.
        mask : ndarray, shape (H, W), bool
            Its silhouette.
        roi : (x0, y0, x1, y1) px or None
            The box the frame was segmented in (the subject lies inside it).
        """
        self._count += 1
        if (self._count - 1) % self.every:
            return self.model
        img = _as_image(image, "image")
        H, W = self.empty.shape
        if img.shape[:2] != (H, W):
            raise InputError(
                f"image: size {img.shape[1]}x{img.shape[0]} differs from the background's {W}x{H}"
            )
        free = np.ones((H, W), bool)
        if roi is not None:
            x0, y0, x1, y1 = _check_roi(roi, (H, W))
            free[y0:y1, x0:x1] = False
        m = np.asarray(mask, bool)
        if m.any():
            x, y, w, h = cv2.boundingRect(m.view(np.uint8))
            gx, gy = int(np.ceil(self.margin * w)), int(np.ceil(self.margin * h))
            free[max(0, y - gy) : y + h + gy, max(0, x - gx) : x + w + gx] = False
        step = 4  # every 4th pixel in each direction: 1/16 of the image is plenty for a median
        e = self.empty.mean[::step, ::step]
        i = img[::step, ::step].astype(np.float32)  # only the pixels sampled
        ok = free[::step, ::step] & (channel_min(e.reshape(e.shape[0], e.shape[1], -1)) >= 16.0)
        if ok.sum() < 200:  # the subject fills the picture: nothing to measure against
            return self.model
        ratio = (i / np.maximum(e, 1.0)).reshape(ok.shape[0], ok.shape[1], -1)
        est = self._smooth_field(ratio, ok)
        if self._reference is None:
            self._reference = est
            return self.model
        est = est / np.maximum(self._reference, 1e-3)
        self.gain_ = ((1.0 - self.smoothing) * self.gain_ + self.smoothing * est).astype(np.float32)
        if np.abs(self.gain_ - self._applied).max() <= self.tolerance:
            return self.model
        self._applied = self.gain_.copy()
        self.updates_ += 1
        if np.abs(self.gain_ - 1.0).max() <= self.tolerance:
            self.model = self.empty
            return self.model
        g = cv2.resize(self.gain_, (W, H), interpolation=cv2.INTER_LINEAR).reshape(self.empty.mean.shape)
        # a sensor saturates: the brightened scene clips where the image does
        self.model = BackgroundModel(
            np.minimum(self.empty.mean * g, 255.0), self.empty.spread * g, self.empty.n_images
        )
        return self.model

    def _smooth_field(self, ratio: NDArray, ok: NDArray) -> NDArray:
        """The gain field (rows, columns, channels) on the grid's tile centres.

        A quadratic in the image coordinates per channel, fitted by least squares to the sampled
        ratios, once more without those 3 robust σ off: it holds a vignetting or a window's light
        falling off across the room, and unlike tile medians it does not move when the subject
        hides a different part of a tile.
        """
        h, w = ok.shape
        at = np.flatnonzero(ok)
        yy, xx = np.divmod(at, w)
        u, v = 2.0 * xx / max(1, w - 1) - 1.0, 2.0 * yy / max(1, h - 1) - 1.0
        A = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=1)
        # rows by index (np.take), medians along contiguous rows: numpy's boolean row masks and
        # its partition down a column of an (n, 3) array cost several times more
        r = np.take(ratio.reshape(-1, ratio.shape[2]), at, axis=0)  # (n, channels)
        coef = np.linalg.lstsq(A, r, rcond=None)[0]
        res_t = np.ascontiguousarray((r - A @ coef).T)  # (channels, n)
        mad = np.median(np.abs(res_t - np.median(res_t, axis=1)[:, None]), axis=1)
        limit = 3.0 * _MAD_TO_SIGMA * np.maximum(mad, 1e-3)[:, None]
        keep = np.flatnonzero((np.abs(res_t) <= limit).all(axis=0))
        if keep.size >= 6 * A.shape[1]:
            coef = np.linalg.lstsq(np.take(A, keep, axis=0), np.take(r, keep, axis=0), rcond=None)[0]
        cols, rows = self.grid
        gu, gv = np.meshgrid((2 * np.arange(cols) + 1) / cols - 1.0, (2 * np.arange(rows) + 1) / rows - 1.0)
        G = np.stack([np.ones_like(gu), gu, gv, gu * gu, gu * gv, gv * gv], axis=-1)
        return (G @ coef).astype(np.float32)
