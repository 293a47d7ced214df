"""One frame's rows reduced to its normal equations, for adjustments over many frames (ch. 8.1, C.5).

A sequence adjustment (8.14) links every frame's rows A_t to the common unknowns through a small
map M_t = ∂x_t/∂v, so it needs only N_t = A_tᵀP_tW_tA_t and n_t = A_tᵀP_tW_t·Δy_t of each frame
(n_dof × n_dof): Σ_t M_tᵀN_tM_t is the sequence's normal matrix. Reducing in the process that
computed the rows keeps the hundreds of rows per frame where they are.

Robust weights (R2.6) are Huber's, of the normalised residuals e = Δy/σ divided by a *fixed*
scale s (the caller keeps s constant while it iterates, e.g. from :func:`robust_scale` at the
start of a round of correspondences), so the cost 2s²·Σρ(e/s) is one function of the state and
a damped step can be accepted or rejected on it; without down-weighting it is vᵀPv.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError
from gaitfit.estimation.observations import RowBlock
from gaitfit.estimation.robust import median

__all__ = ["NormalBlock", "jackknife_sd", "leave_one_group_out", "normal_block", "robust_scale"]

HUBER_K = 1.345


@dataclass(frozen=True)
class NormalBlock:
    """Normal equations of a set of rows over u parameters.

    Attributes
    ----------
    N : ndarray, shape (u, u)
        AᵀPWA.
    b : ndarray, shape (u,)
        AᵀPW·Δy.
    cost : float
        2s²·Σρ(e/s) (vᵀPv without robust weights).
    wss : float
        Σ w·e², the numerator of σ̂0² (C.5 (7)).
    n_rows : int
        Rows of non-zero weight.
    group_ss : dict of int to (float, int)
        Per group of ``kind_for_groups`` rows: Σ Δy² and count (for residual RMS per camera).
    groups : dict of int to (ndarray, ndarray)
        Per group label of the rows (a camera): that group's share (N_g, b_g) of ``N`` and ``b``, so
        that the normal equations without one camera are (N − N_g, b − b_g) (a jackknife).
    """

    N: NDArray
    b: NDArray
    cost: float
    wss: float
    n_rows: int
    group_ss: dict[int, tuple[float, int]] = field(default_factory=dict)
    groups: dict[int, tuple[NDArray, NDArray]] = field(default_factory=dict)

    def without(self, group: int) -> NormalBlock:
        """The normal equations without the rows of ``group`` (itself when it has none)."""
        if group not in self.groups:
            return self
        Ng, bg = self.groups[group]
        rest = {g: v for g, v in self.groups.items() if g != group}
        return NormalBlock(self.N - Ng, self.b - bg, self.cost, self.wss, self.n_rows, self.group_ss, rest)


def jackknife_sd(solutions: NDArray) -> NDArray:
    """The jackknife's σ from its K leave-one-out solutions (K, ...): sqrt((K−1)/K·Σ_k (x_k − x̄)²)."""
    X = np.asarray(solutions, dtype=float)
    K = X.shape[0]
    return np.sqrt((K - 1) / K * np.sum((X - X.mean(axis=0)) ** 2, axis=0))


def leave_one_group_out(
    nb: NormalBlock,
    n: int,
    shifts: dict[int, NDArray] | None = None,
    max_sd_growth: float = 10.0,
) -> dict[int, NDArray]:
    """One Gauss–Newton step from the solution without each group's rows: the jackknife's solutions.

    For the normal equations (N, b) at a solution over ``n`` unknowns (and, when ``nb`` has more
    columns, parameters held fixed after them, such as segment lengths), leaving out group g gives
    (N − N_g)·Δx = (b − b_g) − N_xL·ΔL_g: the rows without that group, and the held parameters
    moved by ``shifts[g]`` (ΔL_g, e.g. the shape fit's own jackknife; none: not moved). For a
    linear problem the step is exactly the solution without the group.

    A group without which some unknown is barely determined — its σ from (N − N_g)⁻¹ more than
    ``max_sd_growth`` times its σ from N⁻¹, as a foot that only one camera sees — is left out:
    such a step measures what the other groups cannot see, not an error the group brings, and
    one of them would dominate the scatter.

    Returns
    -------
    dict of group to ndarray, shape (n,)
        Δx per group kept.
    """
    out: dict[int, NDArray] = {}
    try:
        var_all = np.diag(np.linalg.inv(nb.N[:n, :n]))
    except np.linalg.LinAlgError:
        return out
    for g in nb.groups:
        r = nb.without(g)
        N, b = r.N[:n, :n], r.b[:n].copy()
        if shifts is not None and g in shifts and r.N.shape[0] > n:
            b -= r.N[:n, n:] @ np.asarray(shifts[g], dtype=float)
        try:
            inv = np.linalg.inv(N)
        except np.linalg.LinAlgError:
            continue
        var = np.diag(inv)
        if not (np.all(np.isfinite(inv)) and np.all(var > 0) and np.all(var <= max_sd_growth**2 * var_all)):
            continue
        out[g] = inv @ b
    return out


def robust_scale(blocks: Sequence[RowBlock], kinds: Sequence[str]) -> float:
    """1.4826·median|Δy/σ| of the rows of ``kinds`` (the MAD scale of the normalised residuals); 1 if none."""
    e = [b.r / b.sigma for b in blocks if b.kind in kinds]
    if not e or sum(x.size for x in e) == 0:
        return 1.0
    s = 1.4826 * median(np.abs(np.concatenate(e)))
    return s if s > 0 else 1.0


def _group_rows(group: NDArray) -> list[tuple[int, slice | NDArray]]:
    """(label, rows) of each group in increasing order: slices when the labels are sorted (the usual)."""
    if group.size > 1 and bool((group[1:] >= group[:-1]).all()):
        cut = [0, *(np.flatnonzero(group[1:] != group[:-1]) + 1).tolist(), group.size]
        return [(int(group[a]), slice(a, z)) for a, z in zip(cut[:-1], cut[1:], strict=True)]
    return [(int(g), group == g) for g in np.unique(group)]


def normal_block(
    blocks: Sequence[RowBlock],
    u: int,
    *,
    scale: float | None = None,
    robust_kinds: Sequence[str] = (),
    kind_for_groups: str = "contour",
) -> NormalBlock:
    """Reduce rows to their normal equations, rows of ``robust_kinds`` Huber-weighted at ``scale``.

    Parameters
    ----------
    blocks : sequence of RowBlock
        Rows whose columns lie in [0, u).
    u : int
        Parameters.
    scale : float, optional
        Robust scale s of the normalised residuals; None: no robust weights.
    robust_kinds : sequence of str
        Row kinds that are re-weighted.
    kind_for_groups : str
        Row kind whose Σ Δy² per group is returned.

    Returns
    -------
    NormalBlock
    """
    if scale is not None and not scale > 0:
        raise InputError(f"scale must be > 0, got {scale}")
    N = np.zeros((u, u))
    b = np.zeros(u)
    cost = wss = 0.0
    n_rows = 0
    group_ss: dict[int, tuple[float, int]] = {}
    groups: dict[int, tuple[NDArray, NDArray]] = {}
    for blk in blocks:
        if blk.n_rows == 0:
            continue
        if blk.cols.size and int(blk.cols.max()) >= u:
            raise InputError(f"a {blk.kind!r} block has column {int(blk.cols.max())} but u = {u}")
        e = blk.r / blk.sigma
        if scale is not None and blk.kind in robust_kinds:
            t = np.abs(e) / scale
            k = HUBER_K
            w = np.minimum(1.0, k / np.maximum(t, 1e-300))
            rho = np.where(t <= k, 0.5 * t**2, k * t - 0.5 * k**2)
            cost += 2.0 * scale**2 * float(rho.sum())
        else:
            w = np.ones_like(e)
            cost += float(e @ e)
        wss += float(np.sum(w * e**2))
        n_rows += int(np.count_nonzero(w > 0))
        Aw = blk.J * (np.sqrt(w) / blk.sigma)[:, None]
        we = np.sqrt(w) * e
        run = blk.col_run
        ix, cb = (np.ix_(blk.cols, blk.cols), blk.cols) if run is None else ((run, run), run)
        if blk.group is None:
            N[ix] += Aw.T @ Aw
            b[cb] += Aw.T @ we
            continue
        parts = _group_rows(blk.group)
        for g, m in parts:  # N and b as the sums of the groups' shares: no product computed twice
            Ag = Aw[m]
            # the general product (gemm) as always, not the symmetric one numpy picks for Aᵀ·A of one
            # array (syrk, which rounds differently): the same normal equations as before
            Ng_part, bg_part = Ag.T @ Ag.copy(), Ag.T @ we[m]
            N[ix] += Ng_part
            b[cb] += bg_part
            Ng, bg = groups.setdefault(g, (np.zeros((u, u)), np.zeros(u)))
            Ng[ix] += Ng_part
            bg[cb] += bg_part
        if blk.kind == kind_for_groups:
            for g, m in parts:
                r = blk.r[m]
                ss, c = group_ss.get(g, (0.0, 0))
                group_ss[g] = (ss + float(np.sum(r**2)), c + r.size)
    return NormalBlock(N, b, cost, wss, n_rows, group_ss, groups)
