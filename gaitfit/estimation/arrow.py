"""Normal equations of frames that share a few global unknowns, in their natural structure (arrowhead).

Ordered as [global | frame 0 | frame 1 | …], the normal matrix is

    N = [[A, B], [Bᵀ, D]]

with A (g × g) dense, B (g × F·L) dense and D banded. In the motion model's sequence adjustment
(8.14) the global unknowns are the Fourier coefficients (and the period T), frame t's its per-frame
unknowns and θ_t; a frame's unknowns meet only its own rows and, through the second-difference
conditions (8.28–8.30), the same unknown of the frames up to two away, so D has a lower bandwidth
of 2L. In a keypoint trial adjustment (:mod:`~gaitfit.estimation.frame_normal`) the global ones are
the segment lengths and the frames share nothing else: D is block-diagonal (bandwidth L − 1).
Steps are solved by the Schur complement S = A − B·D⁻¹·Bᵀ with a banded Cholesky factor of D
(LAPACK ``pbtrf``): time and memory grow linearly with the frames. The covariance blocks a frame's
σ needs — Q_gg, Q_gl,t, the diagonal block Q_ll,tt — come from S⁻¹ and the band of D⁻¹ by the
Takahashi recursion on the Cholesky factor (block by block where D is block-diagonal), never from
the full inverse (:meth:`ArrowSystem.covariance`, which also finds the rank: a scaled Cholesky
pivot² of D at most ``rank_tol``, an eigenvalue of S at most ``rank_tol`` times the largest). A
frame that has no θ column (the fixed frame) keeps a dummy slot: unit diagonal, no coupling, zero
step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from gaitfit.estimation.engine import column_scales

__all__ = [
    "ArrowCovariance",
    "ArrowFactor",
    "ArrowNormal",
    "ArrowSystem",
    "band_inverse_blocks",
    "lower_blocks",
]

T = TypeVar("T")


@dataclass
class ArrowSystem:
    """N = [[A, B], [Bᵀ, D]] and n = [b_g, b_l]; D in LAPACK lower band form ``Db[k, i] = D[i + k, i]``.

    Attributes
    ----------
    A : ndarray, shape (g, g)
    B : ndarray, shape (g, F·L)
    Db : ndarray, shape (w + 1, F·L)
        D's lower band, w its bandwidth (2L by default).
    bg : ndarray, shape (g,)
    bl : ndarray, shape (F·L,)
    L : int
        Unknowns per frame.
    dummy : ndarray of bool, shape (F·L,)
        Local slots that are not unknowns (held fixed).
    """

    A: NDArray
    B: NDArray
    Db: NDArray
    bg: NDArray
    bl: NDArray
    L: int
    dummy: NDArray

    @classmethod
    def zeros(cls, g: int, F: int, L: int, dummy: NDArray, bandwidth: int | None = None) -> ArrowSystem:
        """An empty system of g global unknowns and F frames of L unknowns.

        ``bandwidth``: the lower bandwidth of D, 2L by default (frames coupled up to two away);
        L − 1 holds frames that share nothing but the global unknowns.
        """
        nl = F * L
        w = 2 * L if bandwidth is None else bandwidth
        return cls(
            np.zeros((g, g)),
            np.zeros((g, nl)),
            np.zeros((w + 1, nl)),
            np.zeros(g),
            np.zeros(nl),
            L,
            dummy,
        )

    @property
    def bandwidth(self) -> int:
        """Lower bandwidth of D."""
        return self.Db.shape[0] - 1

    def add_frame_blocks(self, Ag: NDArray, Bgl: NDArray, Dll: NDArray, bg: NDArray, bl: NDArray) -> None:
        """Add every frame's Mᵀ·N_t·M split into (g, g) (summed), (F, g, L), (F, L, L), (g,), (F, L)."""
        L = self.L
        F = Dll.shape[0]
        self.A += Ag
        self.B += Bgl.transpose(1, 0, 2).reshape(self.B.shape[0], F * L)
        p, q = np.tril_indices(L)
        cols = (np.arange(F) * L)[:, None] + q[None, :]
        self.Db[np.broadcast_to(p - q, cols.shape), cols] += Dll[:, p, q]
        self.bg += bg
        self.bl += bl.reshape(-1)

    def add_band(self, i: NDArray, j: NDArray, value: NDArray) -> None:
        """D[i, j] += value (and D[j, i]) for local indices with |i − j| within the band.

        Raises
        ------
        ValueError
            An entry outside the band (a programming error of the caller's layout).
        """
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        k = hi - lo
        if np.any(k > self.bandwidth):
            raise ValueError("entry outside the band")
        np.add.at(self.Db, (k, lo), value)

    def finish(self) -> None:
        """Make the dummy slots inert: no coupling, unit diagonal, zero right-hand side."""
        idx = np.flatnonzero(self.dummy)
        if idx.size == 0:
            return
        self.B[:, idx] = 0.0
        self.bl[idx] = 0.0
        for k in range(self.bandwidth + 1):
            self.Db[k, idx] = 0.0  # entries (i + k, i) with i a dummy
            rows = idx - k
            ok = rows >= 0
            self.Db[k, rows[ok]] = 0.0  # entries (i, i − k)
        self.Db[0, idx] = 1.0

    def scales(self) -> tuple[NDArray, NDArray]:
        """Column scales sqrt(diag N) (1 where the diagonal is 0)."""
        return column_scales(np.diag(self.A)), column_scales(self.Db[0])

    def scaled(self, mu: float) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
        """The column-scaled system plus μ on the diagonal: A_s, B_s, Db_s, scales."""
        sg, sl = self.scales()
        As = self.A / np.outer(sg, sg) + mu * np.eye(sg.size)
        Bs = self.B / (sg[:, None] * sl[None, :])
        Dbs = self.Db.copy()
        n = sl.size
        for k in range(Dbs.shape[0]):
            Dbs[k, : n - k] /= sl[k:] * sl[: n - k]
            Dbs[k, n - k :] = 0.0
        Dbs[0] += mu
        Dbs[0, self.dummy] = 1.0
        return As, Bs, Dbs, sg, sl

    def solve(self, mu: float) -> tuple[NDArray, NDArray]:
        """Step (Δ_g, Δ_l) of (N_s + μI)·y = n_s, Δ = y/s (B.12); raises LinAlgError if not SPD."""
        return self.solve_with(self.factor(mu))

    def solve_with(self, factor: ArrowFactor) -> tuple[NDArray, NDArray]:
        """The step (Δ_g, Δ_l) with the factors of N_s + μI."""
        sg, sl = self.scales()
        yg, yl = factor.solve(self.bg / sg, self.bl / sl)
        return yg / sg, yl / sl

    def regularised_factor(self, rank_tol: float) -> ArrowFactor:
        """The factors of a singular N_s + δI, δ = 0.01·rank_tol or as little more as rounding needs."""
        return _regularised(self.factor, rank_tol)

    def factor(self, mu: float) -> ArrowFactor:
        """The factors of the scaled N_s + μI (raises LinAlgError if not SPD)."""
        As, Bs, Dbs, _, sl = self.scaled(mu)
        if sl.size == 0:
            return ArrowFactor(None, np.zeros((0, As.shape[0])), Bs, sla.cho_factor(As), self.dummy)
        c = sla.cholesky_banded(Dbs, lower=True)
        if As.shape[0] == 0:
            return ArrowFactor(c, np.zeros((sl.size, 0)), Bs, None, self.dummy)
        W = sla.cho_solve_banded((c, True), Bs.T)  # D⁻¹Bᵀ
        S = As - Bs @ W
        return ArrowFactor(c, W, Bs, sla.cho_factor(S), self.dummy)

    def covariance(self, rank_tol: float, n_frames: int) -> ArrowCovariance:
        """Rank, null space and the cofactor blocks of the undamped system at a solution.

        Parameters
        ----------
        rank_tol : float
            A frame's unknown is undetermined when its scaled Cholesky pivot² is ≤ rank_tol (where
            D is singular it is regularised by 0.01·rank_tol to go on, or by as little more as
            rounding needs, and ``regularised`` is set); a direction of the global ones when its
            eigenvalue of the scaled Schur complement S is ≤ rank_tol times the largest.
        n_frames : int
            F (the local unknowns are F·L).

        Returns
        -------
        ArrowCovariance
        """
        F, L = n_frames, self.L
        As, Bs, Dbs, sg, sl = self.scaled(0.0)
        regularised = False
        try:
            c = sla.cholesky_banded(Dbs, lower=True) if sl.size else np.zeros((1, 0))
        except np.linalg.LinAlgError:  # a frame's unknowns are exactly undetermined: regularise to find them
            c, regularised = (
                _regularised(lambda d: sla.cholesky_banded(Dbs + _on_diagonal(Dbs, d), lower=True), rank_tol),
                True,
            )
        small_local = (c[0] ** 2 <= rank_tol) & ~self.dummy
        W = sla.cho_solve_banded((c, True), Bs.T) if sl.size else np.zeros((0, sg.size))
        S = As - Bs @ W
        S = 0.5 * (S + S.T)
        w, V = np.linalg.eigh(S)
        keep = w > rank_tol * max(float(w[-1]) if w.size else 0.0, 1e-300)
        Qgg = (V[:, keep] / w[keep]) @ V[:, keep].T
        rank = int(keep.sum()) + int((~self.dummy).sum() - small_local.sum())
        # covariance blocks (scaled), then unscaled: Q_gg, Q_lg = −W·Q_gg, Q_ll,tt = (D⁻¹)_tt + W_t·Q_gg·W_tᵀ
        Zb = band_inverse_blocks(c, L) if L else np.zeros((F, 0, 0))
        Wt = W.reshape(F, L, sg.size)
        Qlg = -(Wt @ Qgg)  # (F, L, g)
        Qll = Zb - Qlg @ Wt.transpose(0, 2, 1)
        slt = sl.reshape(F, L)
        return ArrowCovariance(
            c, W, Qgg, V[:, ~keep], small_local, sg, sl, self.dummy, rank,
            Qgg / np.outer(sg, sg),
            Qlg / (slt[:, :, None] * sg[None, None, :]),
            Qll / (slt[:, :, None] * slt[:, None, :]),
            regularised,
        )  # fmt: skip


@dataclass(frozen=True)
class ArrowFactor:
    """The factors of a scaled arrow system N_s + μI (:meth:`ArrowSystem.factor`).

    D's band Cholesky factor ``c`` (None without local unknowns), W = D⁻¹B_sᵀ, B_s and the Schur
    complement's Cholesky factor ``S`` (None without global unknowns).
    """

    c: NDArray | None
    W: NDArray
    Bs: NDArray
    S: tuple[NDArray, bool] | None
    dummy: NDArray

    def solve(self, rg: NDArray, rl: NDArray) -> tuple[NDArray, NDArray]:
        """(y_g, y_l) of (N_s + μI)·y = (r_g, r_l), r of shape (g,), (F·L,) or (g, m), (F·L, m)."""
        if self.c is None:
            return sla.cho_solve(self.S, rg), np.zeros_like(rl)
        z = sla.cho_solve_banded((self.c, True), rl)
        if self.S is None:
            z[self.dummy] = 0.0
            return np.zeros_like(rg), z
        yg = sla.cho_solve(self.S, rg - self.Bs @ z)
        yl = z - self.W @ yg
        yl[self.dummy] = 0.0
        return yg, yl


@dataclass(frozen=True)
class ArrowCovariance:
    """Rank and cofactor blocks of an :class:`ArrowSystem` at a solution (:meth:`ArrowSystem.covariance`).

    Attributes
    ----------
    c : ndarray, shape (2L + 1, F·L)
        Lower band Cholesky factor of the scaled D.
    W : ndarray, shape (F·L, g)
        D_s⁻¹·B_sᵀ.
    Qgg : ndarray, shape (g, g)
        Scaled S⁺ (pseudo-inverse of the Schur complement).
    null_g : ndarray, shape (g, d_g)
        Orthonormal scaled null space of S.
    small_local : ndarray of bool, shape (F·L,)
        Local unknowns found undetermined.
    sg, sl : ndarray, shapes (g,), (F·L,)
        Column scales of the global and local unknowns.
    dummy : ndarray of bool, shape (F·L,)
        The system's dummy slots.
    rank : int
        Rank of the normal matrix (the dummy slots not counted).
    Qgg_u, Qlg_u, Qll_u : ndarray, shapes (g, g), (F, L, g), (F, L, L)
        Cofactor blocks in the unknowns' units: Q_gg, every frame's Q_lg,t and Q_ll,tt.
    regularised : bool
        D was singular and ``c`` is the factor of a regularised D.
    """

    c: NDArray
    W: NDArray
    Qgg: NDArray
    null_g: NDArray
    small_local: NDArray
    sg: NDArray
    sl: NDArray
    dummy: NDArray
    rank: int
    Qgg_u: NDArray
    Qlg_u: NDArray
    Qll_u: NDArray
    regularised: bool = False

    def null_space(self) -> tuple[NDArray, NDArray]:
        """The global null directions (g, d_g) and what they do to the local unknowns (F·L, d_g), unscaled.

        An undetermined direction of the global unknowns reaches the frames' own unknowns through
        −D⁻¹Bᵀ.
        """
        return self.null_g / self.sg[:, None], -(self.W @ self.null_g) / self.sl[:, None]

    def solve_scaled(self, rg: NDArray, rl: NDArray) -> tuple[NDArray, NDArray]:
        """(y_g, y_l) = G·(r_g, r_l) in scaled units, r of shape (g,) and (F·L,) or (g, m) and (F·L, m).

        By the blocks: z = D⁻¹r_l, y_g = Q_gg·(r_g − Wᵀr_l), y_l = z − W·y_g (B_s·D⁻¹ = Wᵀ). G is
        N_s⁻¹ where D and S are regular; with S singular (Q_gg = S⁺) a generalised inverse, not the
        pseudo-inverse; with D regularised the regularised inverse. Where there is a null space,
        project it out of r and y to get the pseudo-inverse's columns.
        """
        z = sla.cho_solve_banded((self.c, True), rl) if self.sl.size else np.zeros_like(rl)
        yg = self.Qgg @ (rg - self.W.T @ rl)
        return yg, z - self.W @ yg

    def local_variance(self, h: NDArray) -> float:
        """hᵀ·Q_ll·h of a linear function h (F·L,) of the local unknowns (their units; dummies ignored)."""
        hs = h / self.sl
        hs[self.dummy] = 0.0
        Wh = self.W.T @ hs
        return float(hs @ sla.cho_solve_banded((self.c, True), hs) + Wh @ self.Qgg @ Wh)


@dataclass(frozen=True)
class ArrowNormal:
    """An :class:`ArrowSystem` at one point as the engine's NormalEquations.

    ``order(Δ_g, Δ_l)`` puts a step into the problem's order of unknowns.
    """

    system: ArrowSystem
    cost: float
    rank_tol: float
    order: Callable[[NDArray, NDArray], NDArray]

    def step(self, mu: float) -> NDArray:
        """Δ of (N_s + μI)·y = n_s in the problem's order (B.12).

        A plain Gauss–Newton step (μ = 0) of a singular system is regularised by 0.01·rank_tol (or
        as little more as rounding needs), as the sparse path's LU is; its undetermined directions
        are reported at the solution.
        """
        try:
            return self.order(*self.system.solve(mu))
        except np.linalg.LinAlgError:
            if mu > 0:
                raise
            return self.order(*self.system.solve_with(self.system.regularised_factor(self.rank_tol)))

    def predicted_decrease(self) -> float:
        """nᵀΔ of the Gauss–Newton step (regularised far below the rank tolerance if singular)."""
        for mu in (0.0, 0.01 * self.rank_tol):
            try:
                dg, dl = self.system.solve(mu)
            except (np.linalg.LinAlgError, ValueError):
                continue
            return float(dg @ self.system.bg + dl @ self.system.bl)
        return math.nan


def band_inverse_blocks(c: NDArray, L: int) -> NDArray:
    """Diagonal L × L blocks of (C·Cᵀ)⁻¹ from a lower band Cholesky factor (Takahashi recursion).

    ``c`` is :func:`scipy.linalg.cholesky_banded` output (lower form, bandwidth w = rows − 1; a
    band narrower than L − 1 is widened by zero diagonals). Z = (CCᵀ)⁻¹ satisfies, for j from the
    last index down,
    Z_ij = −(1/C_jj)·Σ_k C_kj·Z_ik (i > j) and Z_jj = 1/C_jj² − (1/C_jj)·Σ_k C_kj·Z_kj,
    k over the band below j; only a w × w window of Z is ever needed. O(n·w²). A factor with no
    entry across blocks (w < L) is block-diagonal: Z_t = C_t⁻ᵀ·C_t⁻¹ of each block at once.

    Returns
    -------
    ndarray, shape (n // L, L, L)
    """
    w = c.shape[0] - 1
    n = c.shape[1]
    if n == 0:
        return np.zeros((0 if L == 0 else n // L, L, L))
    if w < L and not _couples_blocks(c, L):  # block-diagonal: each block's inverse on its own
        Ci = np.linalg.inv(lower_blocks(c, L))
        return Ci.transpose(0, 2, 1) @ Ci
    if w < L - 1:  # the recursion's window holds a block: widen the band by zero diagonals
        c = np.concatenate([c, np.zeros((L - 1 - w, n))])
        w = L - 1
    Z = np.zeros((w + 1, w + 1))  # window Z[j : j + w + 1, j : j + w + 1], shifted each step
    out = np.zeros((n // L, L, L))
    for j in range(n - 1, -1, -1):
        m = min(w, n - 1 - j)
        cj = c[0, j]
        lk = c[1 : m + 1, j]
        # shift the window down-right by one
        Z[1:, 1:] = Z[:-1, :-1]
        inner = Z[1 : m + 1, 1 : m + 1]
        zc = -(inner @ lk) / cj
        Z[1 : m + 1, 0] = zc
        Z[0, 1 : m + 1] = zc
        Z[0, 0] = 1.0 / cj**2 - (lk @ zc) / cj
        if m < w:
            Z[m + 1 :, :] = 0.0
            Z[:, m + 1 :] = 0.0
        if j % L == 0:
            out[j // L] = Z[:L, :L]
    return out


def lower_blocks(Db: NDArray, L: int) -> NDArray:
    """The lower triangles (F, L, L) of the diagonal L × L blocks of a matrix in lower band form."""
    n = Db.shape[1]
    out = np.zeros((n // L, L, L))
    for k in range(min(L, Db.shape[0])):
        i = np.arange(L - k)
        out[:, i + k, i] = Db[k].reshape(-1, L)[:, i]
    return out


def _couples_blocks(c: NDArray, L: int) -> bool:
    """Whether a band factor (bandwidth w < L) has an entry C[i + k, i] across two L × L blocks."""
    i = np.arange(c.shape[1]) % L
    return any(bool(np.any(c[k, i + k >= L])) for k in range(1, c.shape[0]))


def _regularised(make: Callable[[float], T], rank_tol: float) -> T:
    """``make(δ)``, the factorisation of a singular system plus δI, for δ = 0.01·rank_tol.

    Or for as much more (×100 at a time, up to 1e-6) as rounding needs for it to succeed.
    """
    delta = 0.01 * rank_tol
    while True:
        try:
            return make(delta)
        except np.linalg.LinAlgError:
            if delta >= 1e-6:
                raise
            delta *= 100.0


def _on_diagonal(Db: NDArray, delta: float) -> NDArray:
    """δ on the diagonal of a lower band form (its row 0), zeros elsewhere."""
    out = np.zeros_like(Db)
    out[0] = delta
    return out
