"""The compiled evaluation of a :class:`~gaitfit.body.kinematics.LandmarkChain` (3.26, E.1, E.2).

A chain is a few dozen 4×4 products and a few hundred 3-vectors per state; evaluated with numpy
each is a call of its own. :func:`chain_items` runs the chain's index tables through one compiled
loop per state: P_q = P_q'·E_q from the root (E_q and ∂E_q/∂a from entry codes into
[0, 1, a, cos a, sin a, −sin a, −cos a], D.1, D.3), each item (landmark or bone-fixed direction,
homogeneous coordinate h = 1 or 0) w = R_b·l + h·t_b, and for every operation q of its chain
∂w/∂a_q = A_q·[R_q⁻¹·(w − h·t_q); h] with A_q = P_q'[:3]·∂E_q/∂a·sign, summed into the column of
the operation's parameter, and the lengths in the item's own coordinates R_b·∂l/∂L.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

__all__ = ["chain_items"]


@njit(cache=True, error_model="numpy")
def _frames(
    x: NDArray, L: NDArray, codes: NDArray, arg_kind: NDArray, arg_index: NDArray, arg_value: NDArray,
    sign: NDArray, prev: NDArray, P: NDArray, dE: NDArray,
) -> None:  # fmt: skip
    """P (1 + n_ops, 4, 4) of one state and sign·∂E_q/∂a (n_ops, 4, 4), into the arrays."""
    basis, E = np.empty(7), np.empty((4, 4))
    basis[0], basis[1] = 0.0, 1.0
    P[0] = 0.0
    for i in range(4):
        P[0, i, i] = 1.0
    for q in range(prev.size):
        if arg_kind[q] == 0:
            a = sign[q] * x[arg_index[q]]
        elif arg_kind[q] == 1:
            a = sign[q] * L[arg_index[q]]
        else:
            a = arg_value[q]
        c, s = np.cos(a), np.sin(a)
        basis[2], basis[3], basis[4], basis[5], basis[6] = a, c, s, -s, -c
        for r in range(4):
            for k in range(4):
                E[r, k] = basis[codes[q, 0, r, k]]
                dE[q, r, k] = basis[codes[q, 1, r, k]] * sign[q]
        before = prev[q]
        for r in range(4):
            for k in range(4):
                acc = 0.0
                for m in range(4):
                    acc += P[before, r, m] * E[m, k]
                P[q + 1, r, k] = acc


@njit(cache=True, error_model="numpy")
def _inverse3(M: NDArray, out: NDArray) -> None:
    """The inverse of a 3×3 matrix (adjugate over determinant), into out."""
    c00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    c01 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
    c02 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
    det = M[0, 0] * c00 + M[0, 1] * c01 + M[0, 2] * c02
    out[0, 0], out[1, 0], out[2, 0] = c00 / det, c01 / det, c02 / det
    out[0, 1] = (M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]) / det
    out[0, 2] = (M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]) / det
    out[1, 1] = (M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]) / det
    out[1, 2] = (M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]) / det
    out[2, 1] = (M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]) / det
    out[2, 2] = (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]) / det


@njit(cache=True, error_model="numpy")
def _operation_terms(
    P: NDArray, dE: NDArray, param_ops: NDArray, param_prev: NDArray, rigid: bool, A: NDArray, Rinv: NDArray
) -> None:
    """A_q = P_q'[:3]·sign·∂E_q/∂a (Q, 3, 4) and R_q⁻¹ (Q, 3, 3) of the operations with a parameter."""
    for i in range(param_ops.size):
        q, before = param_ops[i], param_prev[i]
        for r in range(3):
            for k in range(4):
                acc = 0.0
                for m in range(4):
                    acc += P[before, r, m] * dE[q, m, k]
                A[i, r, k] = acc
        if rigid:
            for r in range(3):
                for k in range(3):
                    Rinv[i, r, k] = P[q + 1, k, r]
        else:
            _inverse3(P[q + 1, :3, :3], Rinv[i])


@njit(cache=True, error_model="numpy")
def _state_items(
    P: NDArray, L: NDArray, tables: tuple, A: NDArray, Rinv: NDArray, n_dof: int, w: NDArray, dw: NDArray
) -> None:
    """The items w (J + V, 3) and ∂w/∂(x, L) (J + V, 3, n_par) of one state, into the arrays."""
    end, local_value, local_sign, local_length, homogeneous, dlocal, param_ops, pairs = tables
    local, v = np.empty(3), np.empty(3)
    for j in range(end.size):
        b, h = end[j], homogeneous[j]
        for i in range(3):
            local[i] = local_value[j, i] + local_sign[j, i] * L[local_length[j, i]]
        for i in range(3):
            w[j, i] = (P[b, i, 0] * local[0] + P[b, i, 1] * local[1] + P[b, i, 2] * local[2]) + h * P[b, i, 3]
            for c in range(dlocal.shape[2]):  # the item's own coordinates along the lengths (E.2)
                dw[j, i, n_dof + c] = (
                    P[b, i, 0] * dlocal[j, 0, c] + P[b, i, 1] * dlocal[j, 1, c] + P[b, i, 2] * dlocal[j, 2, c]
                )
    for p in range(pairs.shape[0]):  # the product rule's terms (E.1), summed per parameter
        j, slot, col = pairs[p, 0], pairs[p, 1], pairs[p, 2]
        h, after = homogeneous[j], param_ops[slot] + 1
        for i in range(3):
            v[i] = w[j, i] - h * P[after, i, 3]
        for i in range(3):
            s_i = Rinv[slot, i, 0] * v[0] + Rinv[slot, i, 1] * v[1] + Rinv[slot, i, 2] * v[2]
            local[i] = s_i
        for i in range(3):
            d = (A[slot, i, 0] * local[0] + A[slot, i, 1] * local[1] + A[slot, i, 2] * local[2]) + h * A[
                slot, i, 3
            ]
            dw[j, i, col] += d


@njit(cache=True, error_model="numpy")
def _kernel(
    x: NDArray, L: NDArray, ops: tuple, tables: tuple, rigid: bool, n_par: int
) -> tuple[NDArray, NDArray]:
    """:func:`chain_items` for states x (B, n_dof)."""
    codes, arg_kind, arg_index, arg_value, sign, prev, param_prev = ops
    end, param_ops = tables[0], tables[6]
    B, n_dof, n_ops, Q = x.shape[0], x.shape[1], prev.size, param_ops.size
    w, dw = np.empty((B, end.size, 3)), np.zeros((B, end.size, 3, n_par))
    P, dE = np.empty((1 + n_ops, 4, 4)), np.empty((n_ops, 4, 4))
    A, Rinv = np.empty((Q, 3, 4)), np.empty((Q, 3, 3))
    for f in range(B):
        _frames(x[f], L, codes, arg_kind, arg_index, arg_value, sign, prev, P, dE)
        _operation_terms(P, dE, param_ops, param_prev, rigid, A, Rinv)
        _state_items(P, L, tables, A, Rinv, n_dof, w[f], dw[f])
    return w, dw


def _compiled_arg(a: ArrayLike) -> NDArray:
    """``a`` as a writable C-contiguous float array: the one array type the kernel is compiled for.

    (numba compiles a kernel once per combination of its arguments' layouts and read-only flags.)
    """
    a = np.asarray(a, dtype=float)
    return a if a.flags.c_contiguous and a.flags.writeable else np.array(a, order="C")


def chain_items(
    x: NDArray, L: NDArray, ops: tuple, tables: tuple, rigid: bool, n_par: int
) -> tuple[NDArray, NDArray]:
    """The items (J + V, 3) of a chain and their derivatives for states x (B, n_dof), unchecked.

    Parameters
    ----------
    x : ndarray, shape (B, n_dof)
        States (m, rad).
    L : ndarray, shape (n_lengths,)
        Segment lengths (m).
    ops : tuple of ndarray
        Per operation: entry codes (n_ops, 2, 4, 4) of E and ∂E/∂a, the argument's kind (0 DOF,
        1 length, 2 constant), index and constant value, sign, the index into P of the transform
        before it; and per operation with a parameter the index into P before it (Q,).
    tables : tuple of ndarray
        Per item the index into P of its bone frame (J + V,), its coordinates' value, sign and
        length index (J + V, 3), homogeneous coordinate (J + V,) and ∂l/∂L (J + V, 3, n_lengths);
        the operations with a parameter (Q,); the (item, operation slot, column) pairs (M, 3).
    rigid : bool
        No scaling: R_q⁻¹ is the transpose.
    n_par : int
        n_dof + n_lengths.

    Returns
    -------
    w : ndarray, shape (B, J + V, 3)
    dw : ndarray, shape (B, J + V, 3, n_par)
    """
    return _kernel(_compiled_arg(x), _compiled_arg(L), ops, tables, rigid, n_par)
