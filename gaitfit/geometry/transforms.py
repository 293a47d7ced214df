"""Elementary homogeneous transforms, their inverses and derivatives (Calow 2005, app. D).

Every function is vectorised over leading axes: a parameter array of shape ``(...)`` gives
matrices of shape ``(..., 4, 4)``. Angles are in radians, lengths in metres.

Operation names (the vocabulary of model description files):

``tx ty tz``  translation along x, y, z (D.3, D.4)
``rx ry rz``  rotation about x, y, z (D.1, D.2)
``sx sy sz``  scaling of one axis (a factor, 1 = identity)
``s``         uniform scaling of all three axes
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "OPERATIONS",
    "elementary",
    "elementary_derivative",
    "elementary_inverse",
    "elementary_inverse_derivative",
    "invert_rigid",
    "to_homogeneous",
    "transform_points",
]

OPERATIONS = ("tx", "ty", "tz", "rx", "ry", "rz", "sx", "sy", "sz", "s")

# (row, col) of cos and sin entries for the rotation about each axis:
# E_rx: [1,1]=c, [1,2]=-s, [2,1]=s, [2,2]=c (D.1), and the same pattern for ry, rz.
_ROT_AXES = {"rx": (1, 2), "ry": (2, 0), "rz": (0, 1)}
_TRANS_ROW = {"tx": 0, "ty": 1, "tz": 2}
_SCALE_DIAG = {"sx": (0,), "sy": (1,), "sz": (2,), "s": (0, 1, 2)}


def _check_op(op: str) -> None:
    """Refuse an operation name that is not one of :data:`OPERATIONS`.

    Raises
    ------
    ValueError
        If ``op`` is not one of :data:`OPERATIONS` (model files are checked when read).
    """
    if op not in OPERATIONS:
        raise ValueError(f"unknown elementary operation {op!r}; expected one of {OPERATIONS}")


def _rotation(op: str, c: NDArray, s: NDArray, diag: float) -> NDArray:
    """Matrix with cos c, sin s in the plane of ``op``; ``diag`` on the axis (1 or 0)."""
    i, j = _ROT_AXES[op]
    k = 3 - i - j
    out = np.zeros(c.shape + (4, 4))
    out[..., k, k] = diag
    out[..., 3, 3] = diag
    out[..., i, i] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    out[..., j, j] = c
    return out


def elementary(op: str, value: ArrayLike) -> NDArray:
    """Elementary transform E_op(value).

    Parameters
    ----------
    op : str
        One of :data:`OPERATIONS`.
    value : array_like, shape (...)
        Angle (rad), distance (m) or scale factor.

    Returns
    -------
    ndarray, shape (..., 4, 4)
        Implements the tables D.1 and D.3 (and axis scaling).

    Raises
    ------
    ValueError
        If ``op`` is not one of :data:`OPERATIONS` (also in the derivative and inverse functions).
    """
    _check_op(op)
    v = np.asarray(value, dtype=float)
    if op in _ROT_AXES:
        return _rotation(op, np.cos(v), np.sin(v), 1.0)
    out = np.broadcast_to(np.eye(4), v.shape + (4, 4)).copy()
    if op in _TRANS_ROW:
        out[..., _TRANS_ROW[op], 3] = v
    else:
        for d in _SCALE_DIAG[op]:
            out[..., d, d] = v
    return out


def elementary_derivative(op: str, value: ArrayLike) -> NDArray:
    """Derivative dE_op/dvalue, shape (..., 4, 4) (right-hand columns of D.1 and D.3)."""
    _check_op(op)
    v = np.asarray(value, dtype=float)
    if op in _ROT_AXES:
        return _rotation(op, -np.sin(v), np.cos(v), 0.0)
    out = np.zeros(v.shape + (4, 4))
    if op in _TRANS_ROW:
        out[..., _TRANS_ROW[op], 3] = 1.0
    else:
        for d in _SCALE_DIAG[op]:
            out[..., d, d] = 1.0
    return out


def elementary_inverse(op: str, value: ArrayLike) -> NDArray:
    """Inverse (E_op(value))⁻¹, shape (..., 4, 4) (D.2, D.4).

    Raises
    ------
    ValueError
        If ``op`` is not one of :data:`OPERATIONS`, or it scales and ``value`` holds a 0.
    """
    _check_op(op)
    v = np.asarray(value, dtype=float)
    if op in _ROT_AXES or op in _TRANS_ROW:
        return elementary(op, -v)
    if np.any(v == 0):
        raise ValueError(f"scaling {op!r} by 0 has no inverse")
    return elementary(op, 1.0 / v)


def elementary_inverse_derivative(op: str, value: ArrayLike) -> NDArray:
    """Derivative d(E_op(value))⁻¹/dvalue, shape (..., 4, 4) (D.2, D.4)."""
    _check_op(op)
    v = np.asarray(value, dtype=float)
    if op in _ROT_AXES or op in _TRANS_ROW:
        return -elementary_derivative(op, -v)
    return -elementary_derivative(op, 1.0 / v) / (v**2)[..., None, None]


def invert_rigid(T: ArrayLike) -> NDArray:
    """Inverse of rigid transforms [R t; 0 1], shape (..., 4, 4) → (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def to_homogeneous(points: ArrayLike) -> NDArray:
    """Points (..., 3) → homogeneous points (..., 4) with w = 1.

    Raises
    ------
    ValueError
        If the last axis of ``points`` is not of length 3.
    """
    p = np.asarray(points, dtype=float)
    if p.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {p.shape}")
    return np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)


def transform_points(T: ArrayLike, points: ArrayLike) -> NDArray:
    """Apply transforms (..., 4, 4) to points (..., 3); returns (..., 3) (eq. 3.23)."""
    T = np.asarray(T, dtype=float)
    p = np.asarray(points, dtype=float)
    return np.einsum("...ij,...j->...i", T[..., :3, :3], p) + T[..., :3, 3]
