"""Forward kinematics and the automatic Jacobian of kinematic chains (ch. 3.4, app. E).

The skeleton link s(x, S) of the synthesis chain: a state x (DOFs) and constant skeleton data
S (segment lengths) give world coordinates of every bone frame and landmark, with derivatives
with respect to the DOFs and, when asked, the segment lengths (for estimating them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body.model import BodyModel, Operation
from gaitfit.geometry import elementary, elementary_derivative

__all__ = [
    "LandmarkJacobian",
    "bone_transforms",
    "landmark_jacobian",
    "landmark_local",
    "landmark_positions",
    "point_jacobian",
]


def _check_state(model: BodyModel, x: ArrayLike, lengths: ArrayLike) -> tuple[NDArray, NDArray]:
    x = np.asarray(x, dtype=float)
    L = np.asarray(lengths, dtype=float)
    if x.shape[-1:] != (len(model.dofs),):
        raise ValueError(
            f"x must have shape (..., {len(model.dofs)}) for model {model.name!r}, got {x.shape}"
        )
    if L.shape != (len(model.length_names),):
        raise ValueError(f"lengths must have shape ({len(model.length_names)},), got {L.shape}")
    return x, L


def _op_argument(model: BodyModel, op: Operation, x: NDArray, L: NDArray) -> NDArray:
    """The argument of E_op for every leading index of x, shape x.shape[:-1]."""
    batch = x.shape[:-1]
    if op.dof is not None:
        return op.sign * x[..., model.dof_index(op.dof)]
    if op.length is not None:
        return np.full(batch, op.sign * L[model.length_index(op.length)])
    return np.full(batch, op.value)


def _local_frames(model: BodyModel, x: NDArray, L: NDArray) -> dict[str, NDArray]:
    """T_parent_bone of every bone, shape (..., 4, 4)."""
    out = {}
    for bone in model.bones:
        T = np.broadcast_to(np.eye(4), x.shape[:-1] + (4, 4))
        for op in bone.ops:
            T = T @ elementary(op.op, _op_argument(model, op, x, L))
        out[bone.name] = T
    return out


def bone_transforms(model: BodyModel, x: ArrayLike, lengths: ArrayLike) -> dict[str, NDArray]:
    """World transforms T_world_bone of all bones (3.26: T_0b = T_0a · T_ab).

    Parameters
    ----------
    model : BodyModel
    x : array_like, shape (..., n_dof)
        States (m, rad); leading axes are frames.
    lengths : array_like, shape (n_lengths,)
        Segment lengths in metres, ordered as ``model.length_names``.

    Returns
    -------
    dict of str to ndarray, each shape (..., 4, 4)
    """
    x, L = _check_state(model, x, lengths)
    local = _local_frames(model, x, L)
    world: dict[str, NDArray] = {}
    for bone in model.bones:  # parents come first
        T = local[bone.name]
        world[bone.name] = T if bone.parent is None else world[bone.parent] @ T
    return world


def landmark_local(model: BodyModel, name: str, L: NDArray) -> tuple[str, NDArray, NDArray]:
    """Bone, local coordinates (3,) and d(local)/d(lengths) (3, n_lengths) of a landmark."""
    lm = model.landmark(name)
    local = np.zeros(3)
    dlocal = np.zeros((3, len(model.length_names)))
    for i, c in enumerate(lm.at):
        local[i] = c.value
        if c.length is not None:
            k = model.length_index(c.length)
            local[i] += c.sign * L[k]
            dlocal[i, k] = c.sign
    return lm.bone, local, dlocal


def landmark_positions(
    model: BodyModel, x: ArrayLike, lengths: ArrayLike, names: Sequence[str] | None = None
) -> NDArray:
    """World coordinates of landmarks, shape (..., J, 3) for J names (default: all)."""
    names = model.landmark_names if names is None else tuple(names)
    T = bone_transforms(model, x, lengths)
    L = np.asarray(lengths, dtype=float)
    out = []
    for name in names:
        bone, local, _ = landmark_local(model, name, L)
        Tb = T[bone]
        out.append(np.einsum("...ij,j->...i", Tb[..., :3, :3], local) + Tb[..., :3, 3])
    return np.stack(out, axis=-2)


def point_jacobian(
    model: BodyModel,
    x: ArrayLike,
    lengths: ArrayLike,
    bone: str,
    local_points: ArrayLike,
    *,
    with_lengths: bool = False,
) -> tuple[NDArray, NDArray] | tuple[NDArray, NDArray, NDArray]:
    """World coordinates of points fixed on ``bone`` and their derivatives (E.1, E.2).

    ∂w/∂x_i = E_1 ⋯ E_{q−1} · ∂E_q/∂x_i · E_{q+1} ⋯ E_p · l_a, summed over every operation q of
    the chain that depends on x_i (a segment length shared by both legs appears several times;
    a DOF normally once).

    Parameters
    ----------
    local_points : array_like, shape (..., M, 3)
        Coordinates in the bone frame (m); the leading axes broadcast with those of x.
    with_lengths : bool
        Also return the derivatives with respect to the segment lengths (operations only; a
        landmark's own length-dependent coordinates are handled by :func:`landmark_jacobian`).

    Returns
    -------
    w : ndarray, shape (..., M, 3)
    dw_dx : ndarray, shape (..., M, 3, n_dof)
    dw_dlengths : ndarray, shape (..., M, 3, n_lengths), only when ``with_lengths``
    """
    x, L = _check_state(model, x, lengths)
    lp = np.asarray(local_points, dtype=float)
    chain = model.chain(bone)
    batch = np.broadcast_shapes(x.shape[:-1], lp.shape[:-2])
    x = np.broadcast_to(x, batch + x.shape[-1:])
    mats = [elementary(op.op, _op_argument(model, op, x, L)) for op in chain]
    # suffix vectors s_q = E_{q+1} ⋯ E_p · l (homogeneous, w = 1), built from the end
    s = np.concatenate(
        [np.broadcast_to(lp, batch + lp.shape[-2:]), np.ones(batch + lp.shape[-2:-1] + (1,))], axis=-1
    )
    suffix = [None] * len(chain)
    for q in range(len(chain) - 1, -1, -1):
        suffix[q] = s
        s = np.einsum("...ij,...mj->...mi", mats[q], s)
    w = s[..., :3]
    n_dof, n_len = len(model.dofs), len(model.length_names)
    dw_dx = np.zeros(w.shape + (n_dof,))
    dw_dL = np.zeros(w.shape + (n_len,)) if with_lengths else None
    prefix = np.broadcast_to(np.eye(4), batch + (4, 4))
    for q, op in enumerate(chain):
        if op.dof is not None or (with_lengths and op.length is not None):
            arg = _op_argument(model, op, x, L)
            d = np.einsum("...ij,...jk,...mk->...mi", prefix, elementary_derivative(op.op, arg), suffix[q])[
                ..., :3
            ]
            if op.dof is not None:
                dw_dx[..., model.dof_index(op.dof)] += op.sign * d
            else:
                dw_dL[..., model.length_index(op.length)] += op.sign * d
        prefix = prefix @ mats[q]
    if with_lengths:
        return w, dw_dx, dw_dL
    return w, dw_dx


@dataclass(frozen=True)
class LandmarkJacobian:
    """Landmark positions with derivatives.

    Attributes
    ----------
    names : tuple of str
    w : ndarray, shape (..., J, 3)
    dw_dx : ndarray, shape (..., J, 3, n_dof)
    dw_dlengths : ndarray, shape (..., J, 3, n_lengths)
    """

    names: tuple[str, ...]
    w: NDArray
    dw_dx: NDArray
    dw_dlengths: NDArray


def landmark_jacobian(
    model: BodyModel, x: ArrayLike, lengths: ArrayLike, names: Sequence[str] | None = None
) -> LandmarkJacobian:
    """Landmarks and their derivatives w.r.t. DOFs and segment lengths (E.2 and the product rule)."""
    names = model.landmark_names if names is None else tuple(names)
    x, L = _check_state(model, x, lengths)
    T = bone_transforms(model, x, L)
    n_dof, n_len = len(model.dofs), len(model.length_names)
    batch = x.shape[:-1]
    w = np.zeros(batch + (len(names), 3))
    dw_dx = np.zeros(batch + (len(names), 3, n_dof))
    dw_dL = np.zeros(batch + (len(names), 3, n_len))
    by_bone: dict[str, list[int]] = {}
    parts = [landmark_local(model, name, L) for name in names]
    for j, (bone, _, _) in enumerate(parts):
        by_bone.setdefault(bone, []).append(j)
    for bone, idx in by_bone.items():
        local = np.stack([parts[j][1] for j in idx])
        dlocal = np.stack([parts[j][2] for j in idx])  # (m, 3, n_len)
        wb, dxb, dLb = point_jacobian(model, x, L, bone, local, with_lengths=True)
        R = T[bone][..., :3, :3]
        w[..., idx, :] = wb
        dw_dx[..., idx, :, :] = dxb
        dw_dL[..., idx, :, :] = dLb + np.einsum("...ij,mjk->...mik", R, dlocal)
    return LandmarkJacobian(names, w, dw_dx, dw_dL)
