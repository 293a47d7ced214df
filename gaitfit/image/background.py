"""The empty scene of one camera: its per-pixel colour and spread (R7.2, Calow 2005 ch. 7.2).

A :class:`BackgroundModel` holds, per camera, the per-pixel colour of the empty scene and its spread;
it is built from empty-scene images (``background/``) or estimated from the trial itself (temporal
median over frames spread through the trial while the subject moves). The segmenters
(:mod:`gaitfit.image.segmentation`, :mod:`gaitfit.image.colour_segmenter`) compare images with it and
:class:`~gaitfit.image.illumination.IlluminationTracker` follows it through changes of the light.

Images are ``(H, W, 3)`` uint8 (any channel order, as long as image and background use the same one)
or ``(H, W)`` grey; pixel coordinates are ``(x, y)`` = (column, row), origin at the top-left pixel.
A region of interest ``roi`` is ``(x0, y0, x1, y1)`` px, half-open: columns ``x0 <= x < x1``, rows
``y0 <= y < y1``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence, Sized
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError

__all__ = ["BackgroundModel"]

Roi = tuple[int, int, int, int]

_MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution times this is its standard deviation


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
    def from_images(cls, images: NDArray | Iterable[ArrayLike]) -> BackgroundModel:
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
        cls, frames: NDArray | Iterable[ArrayLike], n_samples: int = 25, n_frames: int | None = None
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
        if isinstance(frames, Sized) and hasattr(frames, "__getitem__"):
            n = len(frames)
            if n == 0:
                raise InputError("frames: no frames given")
            idx = np.unique(np.linspace(0, n - 1, min(n, n_samples)).round().astype(int))
            picked = [frames[int(i)] for i in idx]
        elif n_frames is not None:
            want = set(
                np.unique(
                    np.linspace(0, int(n_frames) - 1, min(int(n_frames), n_samples)).round().astype(int)
                ).tolist()
            )
            picked = [f for i, f in enumerate(frames) if i in want]
        else:
            allf = list(frames)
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


def _stack(images: NDArray | Iterable[ArrayLike], name: str) -> NDArray:
    """Images as one float32 array (N, H, W, 3)."""
    seq: list[ArrayLike]
    if isinstance(images, np.ndarray) and images.ndim in (2, 3):
        seq = [images]
    elif isinstance(images, np.ndarray) and images.ndim == 4:
        seq = list(images)
    else:
        seq = list(images)
    if not seq:
        raise InputError(f"{name}: no images given")
    out = [_as_image(im, f"{name}[{i}]") for i, im in enumerate(seq)]
    for i, im in enumerate(out):
        if im.shape != out[0].shape:
            raise InputError(f"{name}[{i}]: shape {im.shape} differs from {name}[0]'s {out[0].shape}")
    return np.stack(out).astype(np.float32)


class _CroppedBackground:
    """Background arrays cut to the ROI (views, no copies)."""

    def __init__(self, model: BackgroundModel, roi: Roi) -> None:
        x0, y0, x1, y1 = roi
        self.model = model
        self.roi = roi
        self.mean = model.mean[y0:y1, x0:x1]
        self.spread = model.spread[y0:y1, x0:x1]
