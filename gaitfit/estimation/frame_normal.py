"""The normal equations of rows over frames and global unknowns, in arrowhead form (app. B, C.5–C.8).

When the first F·L unknowns of an adjustment are F frames of L unknowns each, no row touches two
frames, and the other g unknowns are common to all frames (a trial's segment lengths), the normal
matrix ordered [global | frames] is

    N = [[A, B], [Bᵀ, D]]

with A (g × g), B (g × F·L) and D block-diagonal: frame t's own L × L block. It is an
:class:`~gaitfit.estimation.arrow.ArrowSystem` of lower bandwidth L − 1, solved by the Schur
complement in time linear in the frames, where the sparse LU of
:func:`~gaitfit.estimation.design.scaled_normal` works on the whole matrix. The same equations,
the same column scaling and damping (B.12): steps agree with the sparse path's to rounding.

At the solution (:meth:`FrameNormal.analyse`), the sparse path's rules where the factors allow:

* **Condition.** ‖N_s‖₁ (exact: the largest column sum) times the estimated ‖N_s⁻¹‖₁, the inverse
  applied by the blocks; inf where the factorisation meets a defect (D singular, a frame's scaled
  Cholesky pivot² ≤ rank_tol, or an eigenvalue of the Schur complement ≤ rank_tol times the
  largest) — a near defect too, where the sparse path's LU still gives a (huge) estimate.
* **Rank.** Where the factorisation met a defect or the condition exceeds 1/rank_tol, subspace
  inverse iteration with (N_s + 0.01·rank_tol·I)⁻¹ and a Rayleigh–Ritz step find the null space:
  the directions of eigenvalue ≤ rank_tol·‖N_s‖₁ (a frame's, the common unknowns', or both), with
  as many vectors as defects the factors met or the frame blocks' eigenvalues show, plus four.
* **Cofactors.** σ̂ of every unknown from the diagonal blocks of the inverse
  (Q_ll,tt = D_t⁻¹ + W_t·Q_gg·W_tᵀ, Q_gg = S⁺, W = D⁻¹Bᵀ), the requested columns of Q by the
  blocks; with a null space Z both are those of P·Q·P, P = I − ZZᵀ.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from gaitfit.estimation.arrow import ArrowNormal, ArrowSystem, lower_blocks
from gaitfit.estimation.design import Analysis, FrameRows, RowSystem, onenormest_reproducible
from gaitfit.estimation.engine import undetermined_mask

__all__ = ["FrameNormal", "frame_normal"]


def _local_first(dg: NDArray, dl: NDArray) -> NDArray:
    """A step of the arrow system (global, frames) in the adjustment's order (frames, global)."""
    return np.concatenate([dl, dg])


@dataclass(frozen=True)
class FrameNormal(ArrowNormal):
    """Column-scaled normal equations of FrameRows (the engine's NormalEquations).

    Attributes
    ----------
    w : ndarray, shape (n,)
        The robust weights the equations were formed with.
    """

    w: NDArray

    def analyse(self, cov_cols: NDArray) -> Analysis:
        """Rank, null space, condition and cofactors (of ``cov_cols``) of the undamped N_s."""
        arrow = self.system
        nl = arrow.bl.size
        cov = arrow.covariance(self.rank_tol, nl // arrow.L)
        s = np.concatenate([cov.sl, cov.sg])
        As, Bs, Dbs, _, _ = arrow.scaled(0.0)
        norm1 = _norm1(As, Bs, Dbs)
        met = int(cov.small_local.sum()) + cov.null_g.shape[1]  # defects the factorisation met
        met = max(met, int(cov.regularised))  # D singular, though its regularised pivots hide where

        def inverse(X: NDArray) -> NDArray:  # G·X by the blocks (solve_scaled: N_s⁻¹ where regular)
            yg, yl = cov.solve_scaled(X[nl:], X[:nl])
            return np.concatenate([yl, yg])

        condition = math.inf if met else norm1 * onenormest_reproducible(_operator(inverse, s.size))
        null = np.zeros((s.size, 0))
        if met or condition > 1.0 / self.rank_tol:
            null = _null_space(arrow, (As, Bs, Dbs), norm1, self.rank_tol, met)
        qs = np.concatenate([np.einsum("tii->ti", cov.Qll_u).reshape(-1), np.diag(cov.Qgg_u)]) * s**2
        if null.shape[1]:  # the diagonal of P·Q·P, P = I − ZZᵀ: the null space projected out
            QZ = inverse(null)
            qs = qs - 2.0 * np.sum(null * QZ, axis=1) + np.sum((null @ (null.T @ QZ)) * null, axis=1)
        qdiag = np.where(qs >= 0, qs, np.nan) / s**2  # nan where rounding made it negative (never a false 0)
        if null.shape[1]:
            qdiag[undetermined_mask(null)] = np.nan
        if not cov_cols.size:
            return Analysis(s.size - null.shape[1], null, condition, np.zeros((0, 0)), qdiag)
        E = np.zeros((s.size, cov_cols.size))
        E[cov_cols, np.arange(cov_cols.size)] = 1.0
        if null.shape[1]:
            E -= null @ (null.T @ E)
        X = inverse(E)
        if null.shape[1]:
            X -= null @ (null.T @ X)
        Q = X[cov_cols] / np.outer(s[cov_cols], s[cov_cols])
        return Analysis(s.size - null.shape[1], null, condition, Q, qdiag)


def frame_normal(system: RowSystem, sqrt_p: NDArray, w: NDArray, rank_tol: float) -> FrameNormal:
    """Column-scaled normal equations of rows over frames (``system.A`` a FrameRows) with the weights p·w.

    The arithmetic of :func:`~gaitfit.estimation.design.scaled_normal` — N = AᵀPWA,
    n = AᵀPW·Δy, cost vᵀPWv, scaled by sqrt(diag N) when solved — frame block by frame block.
    """
    rows = system.A
    if not isinstance(rows, FrameRows):
        raise TypeError(f"frame_normal needs rows assembled with frames=(F, L), got {type(rows).__name__}")
    sqrt_w = sqrt_p * np.sqrt(w)
    lw = sqrt_w * system.dy
    cost = float(lw @ lw)
    pad = rows.rows >= 0
    at = np.where(pad, rows.rows, 0)
    sw_t, lw_t = np.where(pad, sqrt_w[at], 0.0), np.where(pad, lw[at], 0.0)  # (F, m)
    Pl, Pg = rows.Jl * sw_t[..., None], rows.Jg * sw_t[..., None]
    PlT, PgT = Pl.transpose(0, 2, 1), Pg.transpose(0, 2, 1)
    Gf = rows.Jf * sqrt_w[rows.free, None]
    arrow = ArrowSystem.zeros(rows.g, rows.F, rows.L, np.zeros(rows.F * rows.L, bool), bandwidth=rows.L - 1)
    arrow.add_frame_blocks(
        (PgT @ Pg).sum(axis=0) + Gf.T @ Gf,
        PgT @ Pl,
        PlT @ Pl,
        (PgT @ lw_t[..., None]).sum(axis=0)[:, 0] + Gf.T @ lw[rows.free],
        (PlT @ lw_t[..., None])[..., 0],
    )
    return FrameNormal(arrow, cost, rank_tol, _local_first, w)


def _norm1(As: NDArray, Bs: NDArray, Dbs: NDArray) -> float:
    """‖N_s‖₁ of the scaled blocks, exactly: the largest column sum of |N_s|."""
    nl = Dbs.shape[1]
    absD = np.abs(Dbs)
    local = absD.sum(axis=0) + np.abs(Bs).sum(axis=0)  # D[j + k, j] below, then D[j − k, j] above
    for k in range(1, Dbs.shape[0]):
        local[k:] += absD[k, : nl - k]
    glob = np.abs(As).sum(axis=0) + np.abs(Bs).sum(axis=1)
    return float(max(local.max(initial=0.0), glob.max(initial=0.0)))


def _times(As: NDArray, Bs: NDArray, Dbs: NDArray, X: NDArray) -> NDArray:
    """N_s·X for X (F·L + g, m) in the adjustment's order (frames, global)."""
    nl = Dbs.shape[1]
    Xl, Xg = X[:nl], X[nl:]
    Yl = Dbs[0, :, None] * Xl + Bs.T @ Xg
    for k in range(1, Dbs.shape[0]):  # D[i + k, i] and its mirror D[i, i + k]
        d = Dbs[k, : nl - k, None]
        Yl[k:] += d * Xl[: nl - k]
        Yl[: nl - k] += d * Xl[k:]
    return np.concatenate([Yl, As @ Xg + Bs @ Xl])


def _operator(apply: Callable[[NDArray], NDArray], u: int) -> spla.LinearOperator:
    def vector_or_matrix(X: NDArray) -> NDArray:
        return apply(np.asarray(X, dtype=float))

    return spla.LinearOperator(
        (u, u), matvec=vector_or_matrix, rmatvec=vector_or_matrix, matmat=vector_or_matrix, dtype=float
    )


def _null_space(
    arrow: ArrowSystem, scaled: tuple[NDArray, NDArray, NDArray], norm1: float, rank_tol: float, met: int
) -> NDArray:
    """Orthonormal scaled null space (F·L + g, d) by subspace inverse iteration, as on the sparse path.

    (N_s + δI)⁻¹ amplifies the directions of eigenvalue ≤ rank_tol·‖N_s‖₁ by ~1/δ; three steps
    and a Rayleigh–Ritz step find them.
    """
    nl, L = arrow.bl.size, arrow.L
    u = nl + arrow.bg.size
    factor = arrow.regularised_factor(rank_tol)
    # as many vectors as defects the factorisation met or the frame blocks' own eigenvalues show, + 4
    low = lower_blocks(scaled[2], L)
    near = np.linalg.eigvalsh(low, UPLO="L") <= rank_tol * norm1
    Z = np.random.default_rng(0).standard_normal((u, min(u, max(met, int(near.sum()), 1) + 4)))
    for _ in range(3):
        yg, yl = factor.solve(Z[nl:], Z[:nl])
        Z = np.linalg.qr(np.concatenate([yl, yg]))[0]
    theta, V = np.linalg.eigh(Z.T @ _times(*scaled, Z))
    return (Z @ V)[:, theta <= rank_tol * norm1]
