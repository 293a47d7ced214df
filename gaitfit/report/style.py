"""Colours and small plotting helpers shared by the report's figures.

Sides follow the clinical convention of gait labs (Vicon, Plug-in Gait): **left red, right
green**. When several trials are overlaid, each trial gets its own colour from :data:`TRIAL_COLOURS`
(no red or green, so a trial colour is never mistaken for a side) and the sides are told apart by the
line style: left solid, right dashed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "LEFT",
    "NORMAL",
    "PELVIS",
    "RIGHT",
    "SIDE_COLOURS",
    "SIDE_DASH",
    "SIDE_NAMES",
    "TRIAL_COLOURS",
    "band_polygon",
    "rgba",
    "trial_colour",
]

LEFT = "#d62728"
RIGHT = "#2ca02c"
PELVIS = "#444444"
NORMAL = "#9e9e9e"
SIDE_COLOURS = {"l": LEFT, "r": RIGHT}
SIDE_NAMES = {"l": "left", "r": "right"}
SIDE_DASH = {"l": "solid", "r": "dash"}
TRIAL_COLOURS = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")


def trial_colour(i: int) -> str:
    """The colour of the ``i``-th trial of a comparison."""
    return TRIAL_COLOURS[i % len(TRIAL_COLOURS)]


def rgba(colour: str, alpha: float) -> str:
    """``#rrggbb`` → ``rgba(r,g,b,alpha)``."""
    c = colour.lstrip("#")
    r, g, b = (int(c[i : i + 2], 16) for i in (0, 2, 4))
    return f"rgba({r},{g},{b},{alpha:g})"


def band_polygon(x: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> tuple[list, list]:
    """Closed outlines of a band for a plotly ``fill="toself"`` trace.

    Each run of consecutive samples where x, lower and upper are finite becomes one polygon —
    ``upper`` forwards, then ``lower`` backwards — and runs are separated by ``None`` (plotly closes
    each segment of a ``toself`` trace on its own), so frames that failed leave a gap.

    Parameters
    ----------
    x, lower, upper : array_like, shape (N,)

    Returns
    -------
    xs, ys : list of float or None
        The outline coordinates.

    Examples
    --------
    >>> band_polygon([0, 1, 2], [0, 0, 0], [1, 1, 1])
    ([0.0, 1.0, 2.0, 2.0, 1.0, 0.0], [1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    """
    x, lo, hi = (np.asarray(a, dtype=float) for a in (x, lower, upper))
    ok = np.isfinite(x) & np.isfinite(lo) & np.isfinite(hi)
    xs: list = []
    ys: list = []
    for run in _runs(ok):
        if xs:
            xs.append(None)
            ys.append(None)
        xs += x[run].tolist() + x[run][::-1].tolist()
        ys += hi[run].tolist() + lo[run][::-1].tolist()
    return xs, ys


def split_polygon(xs: Sequence, ys: Sequence) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Inverse of :func:`band_polygon`: per run ``(x, lower, upper)`` arrays."""
    out = []
    seg_x: list[float] = []
    seg_y: list[float] = []
    pairs: list[tuple[Any, Any]] = [*zip(xs, ys, strict=True), (None, None)]  # (None, None) ends the last run
    for a, b in pairs:
        if a is None or (isinstance(a, float) and math.isnan(a)):
            if seg_x:
                n = len(seg_x) // 2
                x = np.array(seg_x[:n])
                out.append((x, np.array(seg_y[n:][::-1]), np.array(seg_y[:n])))
            seg_x, seg_y = [], []
        else:
            seg_x.append(float(a))
            seg_y.append(float(b))
    return out


def _runs(ok: np.ndarray) -> list[slice]:
    """Slices of the runs of True in a boolean array."""
    edges = np.diff(np.concatenate([[0], ok.astype(int), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [slice(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]
