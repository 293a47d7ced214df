"""Reductions over the last axis of images and point lists, channel by channel.

numpy reduces over a short last axis (three colours, two or three coordinates) with an inner
loop of that length per pixel: 10–20× slower than combining the channel planes (numpy 2.4 here:
the minimum over the colours of a 120×160 grid 870 µs against 65 µs; the sum over the colours of
3000 pixels 63 µs against 10 µs). The values are the same: minimum and maximum are exact,
and the sum adds the channels in their order, as numpy's reduction does up to 8 channels (beyond,
numpy sums pairwise); for float arrays (an integer sum is not widened).
"""

from __future__ import annotations

from functools import reduce

import numpy as np
from numpy.typing import NDArray

__all__ = ["channel_max", "channel_min", "channel_sum"]


def _planes(a: NDArray) -> list[NDArray]:
    """The channel planes ``a[..., c]`` (views).

    Raises
    ------
    ValueError
        No last axis, or an empty one (a programming error).
    """
    if a.ndim == 0 or a.shape[-1] == 0:
        raise ValueError(f"need at least one channel in the last axis, got shape {a.shape}")
    return [a[..., c] for c in range(a.shape[-1])]


def _combine(op: np.ufunc, a: NDArray) -> NDArray:
    planes = _planes(a)
    return reduce(op, planes[1:], planes[0].copy())  # a new array, as numpy's reduction returns


def channel_min(a: NDArray) -> NDArray:
    """``a.min(axis=-1)``."""
    return _combine(np.minimum, a)


def channel_max(a: NDArray) -> NDArray:
    """``a.max(axis=-1)``."""
    return _combine(np.maximum, a)


def channel_sum(a: NDArray) -> NDArray:
    """``a.sum(axis=-1)`` of a float array of up to 8 channels, the channels added in order.

    Raises
    ------
    ValueError
        An integer array (numpy's sum would widen it) or more than 8 channels (summed pairwise).
    """
    if a.dtype.kind not in "fc" or a.shape[-1] > 8:
        raise ValueError(f"channel_sum: a float array of at most 8 channels, got {a.dtype} {a.shape}")
    return _combine(np.add, a)
