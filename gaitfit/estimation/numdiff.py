"""Numerical derivatives by central differences (Calow 2005, app. F).

Every analytic Jacobian in gaitfit is tested against :func:`central_difference`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError

__all__ = ["central_difference", "check_jacobian"]


def _steps(step: ArrayLike, u: int) -> NDArray:
    h = np.asarray(step, dtype=float)
    if h.ndim == 0:
        h = np.full(u, float(h))
    if h.shape != (u,):
        raise InputError(f"step must be a scalar or have shape ({u},), got {h.shape}")
    if not np.all(np.isfinite(h) & (h > 0)):
        raise InputError("step must be finite and > 0")
    return h


def central_difference(
    f: Callable[[NDArray], ArrayLike], x: ArrayLike, step: ArrayLike = 1e-6
) -> NDArray:
    """Jacobian of ``f`` at ``x`` by central differences (F.1–F.3).

    For each component j: x± = x ± Δx_j·e_j (F.1, F.2) and
    ∂f/∂x_j ≈ (f(x₊) − f(x₋)) / (2Δx_j) (F.3). Costs 2·u evaluations of ``f``.

    Parameters
    ----------
    f : callable
        ``f(x) -> array`` of any shape S; must not modify its argument.
    x : ndarray, shape (u,)
        Working point.
    step : float or ndarray, shape (u,), default 1e-6
        Absolute step Δx_j per component, in the unit of x_j. Too large a step suffers from the
        non-linearity of f, too small a step from rounding (app. F).

    Returns
    -------
    ndarray, shape S + (u,)
        J[..., j] = ∂f/∂x_j.

    Examples
    --------
    >>> import numpy as np
    >>> f = lambda x: np.array([x[0] * x[1], np.sin(x[1])])
    >>> J = central_difference(f, np.array([2.0, 0.0]))
    >>> np.round(J, 6).tolist()
    [[0.0, 2.0], [0.0, 1.0]]
    """
    x0 = np.asarray(x, dtype=float)
    if x0.ndim != 1:
        raise InputError(f"x must be 1-D, got shape {x0.shape}")
    u = x0.shape[0]
    h = _steps(step, u)
    f0 = np.asarray(f(x0.copy()), dtype=float)
    J = np.empty(f0.shape + (u,))
    for j in range(u):
        xp = x0.copy()
        xm = x0.copy()
        xp[j] += h[j]
        xm[j] -= h[j]
        fp = np.asarray(f(xp), dtype=float)
        fm = np.asarray(f(xm), dtype=float)
        if fp.shape != f0.shape or fm.shape != f0.shape:
            raise InputError("f must return arrays of the same shape for every x")
        # divide by the representable step x₊ − x₋ rather than 2Δx_j (less rounding error)
        J[..., j] = (fp - fm) / (xp[j] - xm[j])
    return J


def check_jacobian(
    f: Callable[[NDArray], ArrayLike],
    jac: Callable[[NDArray], ArrayLike] | ArrayLike,
    x: ArrayLike,
    step: ArrayLike = 1e-6,
) -> float:
    """Maximum relative error of an analytic Jacobian against central differences.

    The error is ``max|J_a − J_n| / max(max|J_n|, max|J_a|, 1e-300)``: the largest deviation
    relative to the largest entry, so it does not blow up for entries that are exactly zero.

    Parameters
    ----------
    f : callable
        ``f(x) -> array`` of shape S.
    jac : callable or ndarray
        ``jac(x) -> array`` of shape S + (u,), or that array itself.
    x : ndarray, shape (u,)
        Working point.
    step : float or ndarray, shape (u,), default 1e-6
        Step of :func:`central_difference`.

    Returns
    -------
    float
        The maximum relative error (0 for a perfect match).

    Raises
    ------
    InputError
        If the analytic Jacobian does not have the shape of the numerical one.
    """
    x0 = np.asarray(x, dtype=float)
    Jn = central_difference(f, x0, step)
    Ja = np.asarray(jac(x0.copy()) if callable(jac) else jac, dtype=float)
    if Ja.shape != Jn.shape:
        raise InputError(f"jac has shape {Ja.shape}, central differences give {Jn.shape}")
    scale = max(float(np.max(np.abs(Jn), initial=0.0)), float(np.max(np.abs(Ja), initial=0.0)))
    return float(np.max(np.abs(Ja - Jn), initial=0.0) / max(scale, 1e-300))
