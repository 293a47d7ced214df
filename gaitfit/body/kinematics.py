"""Forward kinematics and the automatic Jacobian of kinematic chains (ch. 3.4, app. E).

The skeleton link s(x, S) of the synthesis chain: a state x (DOFs) and constant skeleton data
S (segment lengths) give world coordinates of every bone frame and landmark, with derivatives
with respect to the DOFs and, when asked, the segment lengths (for estimating them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body.model import BodyModel, Operation
from gaitfit.geometry import elementary, elementary_derivative

__all__ = [
    "LandmarkJacobian",
    "bone_jacobians",
    "bone_transforms",
    "landmark_jacobian",
    "landmark_local",
    "landmark_positions",
    "point_jacobian",
]


def _check_state(model: BodyModel, x: ArrayLike, lengths: ArrayLike) -> tuple[NDArray, NDArray]:
    """Check a state and lengths against the model.

    Raises
    ------
    ValueError
        ``x`` without the model's DOFs in its last axis, or ``lengths`` not one per segment length
        (a programming error).
    """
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


def bone_jacobians(
    model: BodyModel,
    x: ArrayLike,
    lengths: ArrayLike,
    *,
    with_lengths: bool = False,
    bones: Sequence[str] | None = None,
) -> dict[str, tuple[NDArray, NDArray]]:
    """T_world_bone of the bones and its derivatives ∂T/∂x_i (and ∂T/∂L_j), down the tree (E.1).

    T_0b = T_0a·E_1⋯E_p (3.26) and ∂T_0b/∂x_i = ∂T_0a/∂x_i·E_1⋯E_p + Σ_q T_0a·E_1⋯∂E_q/∂x_i⋯E_p,
    accumulated operation by operation from the root, so that every bone's chain is built once
    (a length in several operations, and the parent's chain shared by both legs, add up).

    Parameters
    ----------
    x : array_like, shape (..., n_dof)
        States (m, rad); leading axes are frames.
    lengths : array_like, shape (n_lengths,)
    with_lengths : bool
        The derivative axis also holds the segment lengths, after the DOFs.
    bones : sequence of str, optional
        Only these bones (and their ancestors, which they need); all by default.

    Returns
    -------
    dict of str to (ndarray (..., 4, 4), ndarray (..., n_par, 4, 4))
        Per bone T_world_bone and its derivatives, n_par = n_dof (+ n_lengths).
    """
    x, L = _check_state(model, x, lengths)
    n_dof = len(model.dofs)
    n_par = n_dof + (len(model.length_names) if with_lengths else 0)
    need: set[str] | None = None
    if bones is not None:
        need = set()
        for name in bones:
            b: str | None = name
            while b is not None and b not in need:
                need.add(b)
                b = model.bone(b).parent
    batch = x.shape[:-1]
    out: dict[str, tuple[NDArray, NDArray]] = {}
    for bone in model.bones:  # parents come first
        if need is not None and bone.name not in need:
            continue
        if bone.parent is None:
            T, dT = np.broadcast_to(np.eye(4), batch + (4, 4)), np.zeros(batch + (n_par, 4, 4))
        else:
            T, dT = out[bone.parent]
        for op in bone.ops:
            i = None
            if op.dof is not None:
                i = model.dof_index(op.dof)
            elif op.length is not None and with_lengths:
                i = n_dof + model.length_index(op.length)
            arg = _op_argument(model, op, x, L)
            E = elementary(op.op, arg)
            dT = dT @ E[..., None, :, :]
            if i is not None:
                dT[..., i, :, :] += op.sign * (T @ elementary_derivative(op.op, arg))
            T = T @ E
        out[bone.name] = (T, dT)
    return out


@overload
def point_jacobian(
    model: BodyModel,
    x: ArrayLike,
    lengths: ArrayLike,
    bone: str,
    local_points: ArrayLike,
    *,
    with_lengths: Literal[False] = False,
) -> tuple[NDArray, NDArray]: ...


@overload
def point_jacobian(
    model: BodyModel,
    x: ArrayLike,
    lengths: ArrayLike,
    bone: str,
    local_points: ArrayLike,
    *,
    with_lengths: Literal[True],
) -> tuple[NDArray, NDArray, NDArray]: ...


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
    a DOF normally once); the chain's products come from :func:`bone_jacobians`.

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
    batch = np.broadcast_shapes(x.shape[:-1], lp.shape[:-2])
    x = np.broadcast_to(x, batch + x.shape[-1:])
    T, dT = bone_jacobians(model, x, L, with_lengths=with_lengths, bones=(bone,))[bone]
    w, d = _points_on(T, dT, np.broadcast_to(lp, batch + lp.shape[-2:]))
    if with_lengths:
        n_dof = len(model.dofs)
        return w, d[..., :n_dof], d[..., n_dof:]
    return w, d


def _points_on(T: NDArray, dT: NDArray, lp: NDArray) -> tuple[NDArray, NDArray]:
    """Points lp (..., M, 3) on a bone: w = T·l and ∂w = ∂T·l (..., M, 3, P) for the P parameters of dT."""
    w = np.einsum("...ij,...mj->...mi", T[..., :3, :3], lp) + T[..., None, :3, 3]
    d = np.einsum("...kij,...mj->...mik", dT[..., :3, :3], lp) + np.swapaxes(dT[..., :3, 3], -1, -2)[
        ..., None, :, :
    ]
    return w, d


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
    n_dof, n_len = len(model.dofs), len(model.length_names)
    batch = x.shape[:-1]
    w = np.zeros(batch + (len(names), 3))
    dw_dx = np.zeros(batch + (len(names), 3, n_dof))
    dw_dL = np.zeros(batch + (len(names), 3, n_len))
    by_bone: dict[str, list[int]] = {}
    parts = [landmark_local(model, name, L) for name in names]
    for j, (bone, _, _) in enumerate(parts):
        by_bone.setdefault(bone, []).append(j)
    tree = bone_jacobians(model, x, L, with_lengths=True, bones=tuple(by_bone))
    for bone, idx in by_bone.items():
        local = np.stack([parts[j][1] for j in idx])
        dlocal = np.stack([parts[j][2] for j in idx])  # (m, 3, n_len)
        T, dT = tree[bone]
        wb, db = _points_on(T, dT, np.broadcast_to(local, batch + local.shape))
        dxb, dLb = db[..., :n_dof], db[..., n_dof:]
        R = T[..., :3, :3]
        w[..., idx, :] = wb
        dw_dx[..., idx, :, :] = dxb
        dw_dL[..., idx, :, :] = dLb + np.einsum("...ij,mjk->...mik", R, dlocal)
    return LandmarkJacobian(names, w, dw_dx, dw_dL)
