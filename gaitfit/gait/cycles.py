"""Normalisation to the gait cycle (R11.2): every stride resampled to 0–100 % from heel strike.

A stride of side s runs from one heel strike of s to the next. Each stride is resampled at
``percent`` by linear interpolation in the (sub-frame) time between its two heel strikes; a stride
touching a frame without a fit is left out. Over the strides of a side we give the mean, the
stride-to-stride SD (ddof = 1; nan with one stride) and — separately — the measurement σ̂
carried along: the RMS over the strides of the interpolated σ̂ of each stride, i.e. the σ̂ a
single stride's curve has at that percent. The two answer different questions (how much the
subject varies, how well we measured) and are reported apart. With n strides the σ̂ of the *mean*
curve is at most ``meas_sd`` (perfectly correlated errors) and at least ``meas_sd/√n``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Cycles", "PERCENT", "normalise"]

PERCENT = np.arange(101, dtype=float)
"""Percent of the gait cycle at which curves are given (0, 1, …, 100)."""


@dataclass(frozen=True)
class Cycles:
    """Cycle-normalised curves of one side.

    ``percent`` (P,); ``strides`` list of (first, next) heel-strike frames; ``curves`` (S, P, n)
    one curve per stride; ``mean``, ``sd`` (stride-to-stride), ``meas_sd`` (P, n).
    """

    side: str
    percent: NDArray
    strides: list[tuple[float, float]]
    curves: NDArray
    mean: NDArray
    sd: NDArray
    meas_sd: NDArray

    @property
    def n_strides(self) -> int:
        """Number of complete strides."""
        return len(self.strides)


def _at(values: NDArray, t: NDArray) -> NDArray:
    """Values (F, n) linearly interpolated at fractional frames t (P,) → (P, n); nan if a neighbour is."""
    i0 = np.clip(np.floor(t).astype(int), 0, values.shape[0] - 1)
    i1 = np.minimum(i0 + 1, values.shape[0] - 1)
    a = (t - i0)[:, None]
    return (1 - a) * values[i0] + a * values[i1]


def normalise(
    values: ArrayLike,
    sd: ArrayLike,
    heel_strikes: Sequence[float],
    side: str,
    frames: ArrayLike | None = None,
    percent: ArrayLike = PERCENT,
) -> Cycles:
    """Resample every stride between consecutive heel strikes to ``percent`` of the cycle.

    Parameters
    ----------
    values, sd : array_like, shape (F, n)
        A quantity per frame and its σ̂ (any units; nan for frames without a fit).
    heel_strikes : sequence of float
        Heel-strike instants of this side, in frames (sub-frame), sorted.
    side : str
        ``"l"`` or ``"r"``, stored with the result.
    frames : array_like of int, shape (F,), optional
        Frame numbers of the rows (default 0 … F−1); heel strikes are in these numbers.
    percent : array_like, shape (P,)

    Returns
    -------
    Cycles
        With no complete stride: ``curves`` of shape (0, P, n) and all-nan statistics.
    """
    X = np.asarray(values, dtype=float)
    S = np.asarray(sd, dtype=float)
    f0 = 0 if frames is None else int(np.asarray(frames)[0])
    pc = np.asarray(percent, dtype=float)
    hs = sorted(float(h) for h in heel_strikes)
    strides, curves, sds = [], [], []
    for a, b in zip(hs[:-1], hs[1:], strict=False):
        t = a - f0 + pc / 100.0 * (b - a)
        if t[0] < 0 or t[-1] > X.shape[0] - 1:
            continue
        c = _at(X, t)
        lo, hi = int(np.floor(t[0])), int(np.ceil(t[-1]))
        if not np.isfinite(X[lo : hi + 1]).all():
            continue
        strides.append((a, b))
        curves.append(c)
        sds.append(_at(S, t))
    n = X.shape[1]
    C = np.asarray(curves).reshape(len(curves), pc.size, n)
    D = np.asarray(sds).reshape(len(sds), pc.size, n)
    nan = np.full((pc.size, n), np.nan)
    if not strides:
        return Cycles(side, pc, [], C, nan, nan.copy(), nan.copy())
    mean = C.mean(axis=0)
    spread = C.std(axis=0, ddof=1) if len(strides) > 1 else nan.copy()
    meas = np.sqrt(np.mean(D**2, axis=0))
    return Cycles(side, pc, strides, C, mean, spread, meas)
