"""Forward kinematics and the automatic Jacobian of kinematic chains (ch. 3.4, app. E).

The skeleton link s(x, S) of the synthesis chain: a state x (DOFs) and constant skeleton data
S (segment lengths) give world coordinates of every bone frame and landmark, with derivatives
with respect to the DOFs and, when asked, the segment lengths (for estimating them).
:class:`LandmarkChain` gives the landmarks' Jacobian of :func:`landmark_jacobian` from the tree
compiled once, in a number of numpy calls that does not grow with the bones or frames; it also
gives directions fixed in bones (a template's side vector, :class:`DirectionJacobian`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body.chain_kernel import chain_items
from gaitfit.body.model import BodyModel, Operation
from gaitfit.geometry import elementary, elementary_derivative

__all__ = [
    "DirectionJacobian",
    "LandmarkChain",
    "LandmarkJacobian",
    "bone_jacobians",
    "bone_transforms",
    "landmark_chain",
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
    d = (
        np.einsum("...kij,...mj->...mik", dT[..., :3, :3], lp)
        + np.swapaxes(dT[..., :3, 3], -1, -2)[..., None, :, :]
    )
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


@dataclass(frozen=True)
class DirectionJacobian:
    """Directions fixed in bones, s = R_world_bone·v, with derivatives (the rotation part of E.1).

    Attributes
    ----------
    bones : tuple of str
        The bone of each direction.
    s : ndarray, shape (..., V, 3)
        World directions (the units of v).
    ds_dx : ndarray, shape (..., V, 3, n_dof)
    ds_dlengths : ndarray, shape (..., V, 3, n_lengths)
        Non-zero only where a length drives a rotation or scaling of the chain.
    """

    bones: tuple[str, ...]
    s: NDArray
    ds_dx: NDArray
    ds_dlengths: NDArray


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


# Entries of E_op and dE_op/dvalue (D.1, D.3), as codes into the basis of _LandmarkChain._basis:
# 0, 1, value, cos, sin, −sin, −cos.
_ZERO, _ONE, _VALUE, _COS, _SIN, _NSIN, _NCOS = range(7)
_ROTATION_PLANES = {"rx": (1, 2), "ry": (2, 0), "rz": (0, 1)}
_TRANSLATION_ROWS = {"tx": 0, "ty": 1, "tz": 2}
_SCALED_AXES = {"sx": (0,), "sy": (1,), "sz": (2,), "s": (0, 1, 2)}


def _entry_codes(op: str) -> tuple[NDArray, NDArray]:
    """The 16 entry codes (4, 4) of E_op and of dE_op/dvalue."""
    E = np.full((4, 4), _ZERO)
    dE = np.full((4, 4), _ZERO)
    if op in _ROTATION_PLANES:
        i, j = _ROTATION_PLANES[op]
        k = 3 - i - j
        E[k, k] = E[3, 3] = _ONE
        E[i, i], E[i, j], E[j, i], E[j, j] = _COS, _NSIN, _SIN, _COS
        dE[i, i], dE[i, j], dE[j, i], dE[j, j] = _NSIN, _NCOS, _COS, _NSIN
        return E, dE
    E[np.arange(4), np.arange(4)] = _ONE
    if op in _TRANSLATION_ROWS:
        E[_TRANSLATION_ROWS[op], 3] = _VALUE
        dE[_TRANSLATION_ROWS[op], 3] = _ONE
    else:
        for d in _SCALED_AXES[op]:
            E[d, d] = _VALUE
            dE[d, d] = _ONE
    return E, dE


@dataclass(frozen=True, eq=False)
class LandmarkChain:
    """A model's kinematic tree compiled for the landmarks ``names`` (:func:`landmark_chain`).

    Each operation q of the bones the landmarks hang on (and their ancestors) has the world
    transform P_q = P_q'·E_q, q' the operation before it in the tree and P_0 = I (3.26); a landmark
    is w = P_b·l, b the last operation of its bone — the products of :func:`bone_jacobians`, in the
    same order. The derivative with respect to the argument a_q = sign·x_i (or sign·L_i) of an
    operation is ∂w/∂a_q = P_q'·∂E_q/∂a·E_{q+1}⋯E_p·l = P_q'·∂E_q/∂a·[s; 1] with s = P_q⁻¹·w the
    landmark in the frame after q: the terms of the product rule (E.1), summed over the
    operations of the same parameter, and for the lengths the landmark's own coordinates (E.2).
    A direction v fixed in a bone is the same with the homogeneous coordinate 0: s = P_b·[v; 0],
    ∂s/∂a_q = P_q'·∂E_q/∂a·[R_q⁻¹·s; 0]. The tree is compiled into index tables once; an
    evaluation runs them through one compiled loop per state (:mod:`gaitfit.body.chain_kernel`).
    """

    model: BodyModel
    names: tuple[str, ...]
    direction_bones: tuple[str, ...]  # the bone of each direction (items J … J + V − 1)
    # per operation: entry codes (n_ops, 2, 4, 4) of E and dE/da, the argument's kind (0 DOF,
    # 1 length, 2 constant), index and value, sign, index into P of the transform before it (0 =
    # world); per operation with a parameter: index into P before it
    ops: tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]
    # per item: index into P of its bone frame, coordinates value + sign·L[length] (value, sign,
    # length index (J + V, 3)), homogeneous coordinate (1 landmark, 0 direction), ∂l/∂L; the
    # operations with a parameter (Q,); the (item, operation slot, column) pairs (M, 3)
    tables: tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]
    rigid: bool  # no scaling: P_q⁻¹ is the transpose

    def _items(self, x: ArrayLike, lengths: ArrayLike) -> tuple[NDArray, NDArray]:
        """All items (landmarks, then directions) (..., J + V, 3) and ∂/∂(x, L) (..., J + V, 3, n_par)."""
        x, L = _check_state(self.model, x, lengths)
        n_dof, n_len = len(self.model.dofs), len(self.model.length_names)
        batch = x.shape[:-1]
        w, dw = chain_items(x.reshape(-1, n_dof), L, self.ops, self.tables, self.rigid, n_dof + n_len)
        n_items = self.tables[0].size
        return w.reshape(batch + (n_items, 3)), dw.reshape(batch + (n_items, 3, n_dof + n_len))

    def jacobian(self, x: ArrayLike, lengths: ArrayLike) -> LandmarkJacobian:
        """The landmarks and their derivatives, as :func:`landmark_jacobian` gives them.

        Parameters
        ----------
        x : array_like, shape (..., n_dof)
            States (m, rad); leading axes are frames.
        lengths : array_like, shape (n_lengths,)
            Segment lengths, metres.

        Returns
        -------
        LandmarkJacobian
            w (..., J, 3), dw_dx (..., J, 3, n_dof), dw_dlengths (..., J, 3, n_lengths).
        """
        return self.jacobians(x, lengths)[0]

    def jacobians(self, x: ArrayLike, lengths: ArrayLike) -> tuple[LandmarkJacobian, DirectionJacobian]:
        """The landmarks and the bone-fixed directions with their derivatives, in one pass.

        Parameters
        ----------
        x : array_like, shape (..., n_dof)
            States (m, rad); leading axes are frames.
        lengths : array_like, shape (n_lengths,)
            Segment lengths, metres.

        Returns
        -------
        LandmarkJacobian
            As :meth:`jacobian`.
        DirectionJacobian
            s (..., V, 3), ds_dx (..., V, 3, n_dof), ds_dlengths (..., V, 3, n_lengths).
        """
        w, dw = self._items(x, lengths)
        J, n_dof = len(self.names), len(self.model.dofs)
        lm = LandmarkJacobian(self.names, w[..., :J, :], dw[..., :J, :, :n_dof], dw[..., :J, :, n_dof:])
        dirs = DirectionJacobian(
            self.direction_bones, w[..., J:, :], dw[..., J:, :, :n_dof], dw[..., J:, :, n_dof:]
        )
        return lm, dirs


def _tree_operations(
    model: BodyModel, bones: Sequence[str]
) -> tuple[list[Operation], list[int], dict[str, int], dict[str, list[int]]]:
    """The operations of ``bones`` (and their ancestors), parents first.

    Returns the operations, per operation the index into P of the transform before it, per bone
    the index into P of its frame and the operations of its chain from the world.
    """
    need: set[str] = set()
    for name in bones:
        b: str | None = name
        while b is not None and b not in need:
            need.add(b)
            b = model.bone(b).parent
    ops: list[Operation] = []
    prev: list[int] = []
    end: dict[str, int] = {}
    chain_ops: dict[str, list[int]] = {}
    for bone in model.bones:  # parents first
        if bone.name not in need:
            continue
        at = 0 if bone.parent is None else end[bone.parent]
        mine = [] if bone.parent is None else list(chain_ops[bone.parent])
        for op in bone.ops:
            prev.append(at)
            ops.append(op)
            mine.append(len(ops) - 1)
            at = len(ops)
        end[bone.name], chain_ops[bone.name] = at, mine
    return ops, prev, end, chain_ops


def _item_coordinates(
    model: BodyModel, names: tuple[str, ...], directions: tuple[tuple[str, tuple[float, ...]], ...]
) -> dict[str, NDArray]:
    """Local coordinates of the landmarks and directions: value, sign, length index, ∂/∂L, h."""
    coords = [model.landmark(name).at for name in names]
    n_len, V = len(model.length_names), len(directions)
    vectors = np.array([v for _, v in directions], dtype=float).reshape(V, 3)
    dlocal = [landmark_local(model, name, np.zeros(n_len))[2] for name in names]
    return {
        "local_value": np.concatenate(
            [np.array([[c.value for c in at] for at in coords], dtype=float).reshape(-1, 3), vectors]
        ),
        "local_sign": np.concatenate(
            [
                np.array([[c.sign if c.length else 0.0 for c in at] for at in coords]).reshape(-1, 3),
                np.zeros((V, 3)),
            ]
        ),
        "local_length": np.concatenate(
            [
                np.array(
                    [[model.length_index(c.length) if c.length else 0 for c in at] for at in coords],
                    dtype=int,
                ).reshape(-1, 3),
                np.zeros((V, 3), dtype=int),
            ]
        ),
        "dlocal": np.concatenate([np.array(dlocal).reshape(-1, 3, n_len), np.zeros((V, 3, n_len))]),
        "homogeneous": np.concatenate([np.ones(len(names)), np.zeros(V)])[:, None],
    }


def _compile_chain(
    model: BodyModel, names: tuple[str, ...], directions: tuple[tuple[str, tuple[float, ...]], ...]
) -> LandmarkChain:
    """The index tables of :class:`LandmarkChain` for ``names`` and ``directions`` of ``model``."""
    item_bones = [model.landmark(name).bone for name in names] + [bone for bone, _ in directions]
    ops, prev, end, chain_ops = _tree_operations(model, item_bones)
    n_dof, n_ops = len(model.dofs), len(ops)
    codes = [_entry_codes(op.op) for op in ops]
    dof_ops = [q for q, op in enumerate(ops) if op.dof is not None]
    length_ops = [q for q, op in enumerate(ops) if op.dof is None and op.length is not None]
    col = {q: model.dof_index(str(ops[q].dof)) for q in dof_ops}
    col.update({q: n_dof + model.length_index(str(ops[q].length)) for q in length_ops})
    param_ops = np.array(sorted(col), dtype=int)
    slot = {int(q): i for i, q in enumerate(param_ops)}
    pairs = [(j, slot[q], col[q]) for j, bone in enumerate(item_bones) for q in chain_ops[bone] if q in slot]
    items = _item_coordinates(model, names, directions)
    kind = [0 if op.dof is not None else (1 if op.length is not None else 2) for op in ops]
    index = [col[q] if kind[q] == 0 else (col[q] - n_dof if kind[q] == 1 else 0) for q in range(n_ops)]
    return LandmarkChain(
        model=model,
        names=names,
        direction_bones=tuple(bone for bone, _ in directions),
        ops=(
            np.array([np.stack(c) for c in codes], dtype=np.int64).reshape(n_ops, 2, 4, 4),
            np.array(kind, dtype=np.int64),
            np.array(index, dtype=np.int64),
            np.array([op.value if k == 2 else 0.0 for op, k in zip(ops, kind, strict=True)], dtype=float),
            np.array([op.sign for op in ops], dtype=float),
            np.array(prev, dtype=np.int64),
            np.array(prev, dtype=np.int64)[param_ops],
        ),
        tables=(
            np.array([end[bone] for bone in item_bones], dtype=np.int64),
            items["local_value"],
            items["local_sign"],
            items["local_length"].astype(np.int64),
            items["homogeneous"].reshape(-1),
            items["dlocal"],
            param_ops.astype(np.int64),
            np.array(pairs, dtype=np.int64).reshape(-1, 3),
        ),
        rigid=not any(op.op in _SCALED_AXES for op in ops),
    )


_CHAINS: dict[tuple, LandmarkChain] = {}


def landmark_chain(
    model: BodyModel,
    names: Sequence[str] | None = None,
    directions: Sequence[tuple[str, ArrayLike]] = (),
) -> LandmarkChain:
    """The :class:`LandmarkChain` of ``names`` (default: all landmarks) of ``model``, compiled once.

    ``directions`` are (bone, v) pairs: vectors v (3,) fixed in a bone's frame, whose world
    directions :meth:`LandmarkChain.jacobians` gives with the landmarks. A fit evaluates the same
    model's landmarks hundreds of times; the compiled chain is kept for the identical model object
    (models are immutable), a few at a time.
    """
    names = model.landmark_names if names is None else tuple(names)
    dirs = tuple(
        (str(bone), tuple(float(c) for c in np.asarray(v, dtype=float).reshape(3))) for bone, v in directions
    )
    key = (id(model), names, dirs)
    found = _CHAINS.get(key)
    if found is not None and found.model is model:
        return found
    if len(_CHAINS) >= 16:
        _CHAINS.clear()
    chain = _CHAINS[key] = _compile_chain(model, names, dirs)
    return chain
