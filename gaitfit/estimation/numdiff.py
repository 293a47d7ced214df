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


def central_difference(f: Callable[[NDArray], ArrayLike], x: ArrayLike, step: ArrayLike = 1e-6) -> NDArray:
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

    The error is, per column j (parameter), ``max|J_a − J_n| / max(max|J_n|, max|J_a|)`` over the
    column, and the largest of these: each parameter's derivative is held to the bound however
    its unit compares with the others'. Entries that are exactly zero do not blow it up, and a
    column that is (near) zero in both is measured against the largest entry overall.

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
    # per column (parameter): columns of mixed units (px/m next to px/rad) are each held to the
    # bound; a column that is zero in both is compared against the largest entry overall
    axes = tuple(range(Jn.ndim - 1))
    col_scale = np.maximum(
        np.max(np.abs(Jn), axis=axes, initial=0.0), np.max(np.abs(Ja), axis=axes, initial=0.0)
    )
    overall = max(float(np.max(col_scale, initial=0.0)), 1e-300)
    col_scale = np.where(col_scale > 1e-9 * overall, col_scale, overall)
    col_err = np.max(np.abs(Ja - Jn), axis=axes, initial=0.0) / col_scale
    return float(np.max(col_err, initial=0.0))
