"""Robust re-weighting of an adjustment's rows (IRLS; Calow 2005, R2.6; Huber 1981).

The normalised residuals e = Δy/σ of the re-weighted rows are divided by their robust scale
1.4826·median|e| (the MAD); the weight of a row is ψ(t)/t of that scaled residual t, Huber's
(k = 1.345) or Tukey's biweight (k = 4.685), and σ̂0 of an M-estimate gets Huber's correction
(:func:`robust_variance_factor`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gaitfit.estimation.design import RowSystem

__all__ = ["ROBUST_K", "median", "robust_variance_factor", "robust_weights"]

#: Default tuning constants in robust-scale units.
ROBUST_K = {"huber": 1.345, "tukey": 4.685}


def median(a: NDArray) -> float:
    """``np.median`` of a 1-D float array, the same value (nan with a nan) for a quarter of its time.

    The middle value, or (a + b)/2 of the two middle ones as numpy's mean of them gives it, found by
    ``np.partition``: numpy's median spends 15–30 µs of a call on handling its arguments, and the
    robust scales of the per-frame fits take some forty medians a frame.
    """
    n = a.size
    if n == 0 or np.isnan(a).any():
        return float("nan")
    h = n // 2
    if n % 2:
        return float(np.partition(a, h)[h])
    p = np.partition(a, (h - 1, h))
    return float((p[h - 1] + p[h]) / 2.0)


def _scaled_residuals(system: RowSystem, mask: NDArray) -> NDArray | None:
    """Normalised residuals e = Δy/σ of the robust rows over 1.4826·median|e| (MAD); None if all 0."""
    e = system.dy[mask] / system.sigma[mask]
    if e.size == 0:
        return None
    scale = 1.4826 * median(np.abs(e))
    emax = float(np.max(np.abs(e)))
    if emax == 0.0:
        return None
    return e / max(scale, 1e-12 * emax)


def robust_weights(system: RowSystem, method: str, k: float, mask: NDArray) -> NDArray:
    """IRLS weights w = ψ(t)/t of the MAD-scaled normalised residuals t (Huber or Tukey)."""
    w = np.ones(system.n)
    t = _scaled_residuals(system, mask)
    if t is None:
        return w
    if method == "huber":
        w[mask] = np.minimum(1.0, k / np.maximum(np.abs(t), 1e-300))
    else:
        w[mask] = np.where(np.abs(t) < k, (1.0 - (t / k) ** 2) ** 2, 0.0)
    return w


def robust_variance_factor(
    system: RowSystem, method: str, k: float, mask: NDArray, w: NDArray, u: int
) -> float:
    """Huber's correction of σ̂0² for an M-estimate (Huber 1981, *Robust Statistics*, eq. 7.6.5).

    σ̂0² = K² · Σψ²/(n − u) / m², m = mean ψ', K = 1 + (u/n)·var(ψ')/m², with ψ = w·e on the
    rows (e = Δy/σ) and ψ' the derivative at the MAD-scaled residual (1 for rows not re-weighted).
    Without it σ̂0 from the down-weighted residuals understates the scatter: for Gaussian noise
    and Huber's k = 1.345 by about 13 %.
    Returns the factor by which the plain Σw·e²/(n − u) is to be multiplied.
    """
    e = system.dy / system.sigma
    dpsi = np.ones(system.n)
    t = _scaled_residuals(system, mask)
    if t is not None:
        if method == "huber":
            dpsi[mask] = (np.abs(t) <= k).astype(float)
        else:
            q = (t / k) ** 2
            dpsi[mask] = np.where(q < 1.0, (1.0 - q) * (1.0 - 5.0 * q), 0.0)
    n = system.n
    m = float(np.mean(dpsi))
    plain = float(np.sum(w * e**2))
    if m <= 0 or plain <= 0 or n <= u:
        return 1.0
    K = 1.0 + (u / n) * float(np.var(dpsi)) / m**2
    return K**2 * float(np.sum((w * e) ** 2)) / m**2 / plain
