"""The rows of an adjustment stacked into its design matrix, and their normal equations (app. B, C.5–C.8).

:func:`assemble` stacks the :class:`~gaitfit.estimation.observations.RowBlock` objects of
:func:`~gaitfit.estimation.adjust` into the design matrix A (dense, ``scipy.sparse``, or split into
frames of their own unknowns and the common ones as :class:`FrameRows`, whose normal equations
:mod:`~gaitfit.estimation.frame_normal` forms in arrowhead form), Δy, σ, kinds and groups;
:func:`scaled_normal` forms the column-scaled normal equations
N_s = S⁻¹AᵀPWAS⁻¹, S⁻¹AᵀPW·Δy (C.5 (2), :func:`~gaitfit.estimation.engine.column_scales`) as the
engine's :class:`ScaledNormal`: its Marquardt steps (B.12) and, at the solution, its rank and
cofactors (:meth:`ScaledNormal.analyse`):

* **Steps.** Dense: Cholesky of N_s + μI, the pseudo-inverse (B.11 with 1/s_i := 0) for μ = 0 or a
  matrix that is not positive definite; sparse: LU (``splu``), an exactly singular matrix
  regularised far below the rank tolerance.
* **Rank.** Dense: the UNDAMPED N_s is decomposed by SVD (app. B): singular values ≤ rank_tol·s_1
  count as zero, rank r is the number of the others, condition = s_1/s_u. The cofactor matrix is
  the pseudo-inverse Q = S⁻¹N_s⁺S⁻¹, which gives the correct cofactors of every determined
  parameter. Sparse: the LU pivots (|U_kk| ≤ rank_tol·max) and, when they or the 1-norm condition
  estimate hint at a defect, subspace inverse iteration with a Rayleigh–Ritz step find the null
  space. σ̂ of every parameter comes from the diagonal of the (pseudo-)inverse, solved in chunks of
  unit columns with the null space projected out; the full covariance block only for the requested
  columns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg.lapack as lapack
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from gaitfit.errors import InputError
from gaitfit.estimation.engine import column_scales, undetermined_mask
from gaitfit.estimation.observations import RowBlock

__all__ = [
    "Analysis",
    "FrameRows",
    "RowSystem",
    "ScaledNormal",
    "StackedRows",
    "assemble",
    "onenormest_reproducible",
    "scaled_normal",
    "stacked_rows",
]

_DIAGONAL_CHUNK = 512


@dataclass(frozen=True)
class FrameRows:
    """A design matrix whose first F·L columns are F frames of L unknowns, the other g global.

    No row touches the unknowns of two frames. Frame t's rows are the entries ≥ 0 of ``rows[t]``
    (padded with −1 to the most rows of a frame, m), their Jacobians ``Jl[t]`` (m, L) over its own
    unknowns and ``Jg[t]`` (m, g) over the global ones, zero in the padding; the rows that touch no
    frame are ``free``, with ``Jf`` (·, g).
    """

    F: int
    L: int
    rows: NDArray  # (F, m) int, −1 where padded
    Jl: NDArray  # (F, m, L)
    Jg: NDArray  # (F, m, g)
    free: NDArray  # (n_free,) int
    Jf: NDArray  # (n_free, g)

    @property
    def g(self) -> int:
        """Number of global unknowns."""
        return int(self.Jf.shape[1])


@dataclass(frozen=True)
class RowSystem:
    """All rows of an adjustment: A (n, u) dense, CSR or :class:`FrameRows`, Δy, σ, kinds and groups (n,)."""

    A: NDArray | sp.csr_matrix | FrameRows
    dy: NDArray
    sigma: NDArray
    kinds: NDArray
    groups: NDArray

    @property
    def n(self) -> int:
        """Number of rows."""
        return int(self.dy.shape[0])


def assemble(blocks: object, u: int, sparse: bool, frames: tuple[int, int] | None = None) -> RowSystem:
    """Stack the row blocks ``evaluate`` returned into one system of n rows over u parameters.

    Parameters
    ----------
    blocks : sequence of RowBlock
        The rows; their columns must lie in [0, u).
    u : int
        Number of parameters.
    sparse : bool
        A as ``scipy.sparse.csr_matrix`` instead of a dense (n, u) array.
    frames : (F, L), optional
        A as :class:`FrameRows` of F frames of L unknowns (``sparse`` is then ignored).

    Returns
    -------
    RowSystem

    Raises
    ------
    InputError
        When ``blocks`` is not a sequence of RowBlock, a column is out of range, there are no rows,
        or (with ``frames``) a row touches the unknowns of two frames.
    """
    rows = stacked_rows(blocks, u)
    n = rows.dy.shape[0]
    if frames is not None:
        return rows.system(_frame_rows(rows, u, *frames))
    if sparse:
        ri, ci, data = rows.triplets()
        A: NDArray | sp.csr_matrix = sp.csr_matrix((data, (ri, ci)), shape=(n, u))
    else:
        A = np.zeros((n, u))
        for s, b in zip(rows.starts, rows.blocks, strict=True):
            run = b.col_run
            A[s : s + b.n_rows, b.cols if run is None else run] = b.J
    return rows.system(A)


@dataclass(frozen=True)
class StackedRows:
    """Checked row blocks, where each starts, and their rows' Δy, σ, kinds and groups (n,)."""

    blocks: list[RowBlock]
    starts: list[int]
    dy: NDArray
    sigma: NDArray
    kinds: NDArray
    groups: NDArray

    def system(self, A: NDArray | sp.csr_matrix | FrameRows) -> RowSystem:
        """The rows with their design matrix."""
        return RowSystem(A, self.dy, self.sigma, self.kinds, self.groups)

    def triplets(self) -> tuple[NDArray, NDArray, NDArray]:
        """Row, column and value of every Jacobian entry of the blocks (the design matrix in COO form)."""
        at = zip(self.starts, self.blocks, strict=True)
        ri = np.concatenate([np.repeat(np.arange(s, s + b.n_rows), b.cols.size) for s, b in at])
        ci = np.concatenate([np.tile(b.cols, b.n_rows) for b in self.blocks])
        return ri, ci, np.concatenate([b.J.ravel() for b in self.blocks])


def _frame_rows(rows: StackedRows, u: int, F: int, L: int) -> FrameRows:
    """The blocks' rows split into F frames of L unknowns and the u − F·L global ones, block by block.

    Raises
    ------
    InputError
        A block touches the unknowns of two frames.
    """
    nl, g = F * L, u - F * L
    where = []  # per block: its frame (−1: none), its columns' places in the frame and the globals
    counts = np.zeros(F, np.intp)
    for b in rows.blocks:
        local = b.cols < nl
        frame = b.cols[local] // L
        t = int(frame[0]) if frame.size else -1
        if frame.size and (frame != t).any():
            raise InputError(
                f"a {b.kind!r} block touches the unknowns of two frames (frames of {L} unknowns)"
            )
        if t >= 0:
            counts[t] += b.n_rows
        where.append((t, local, b.cols[local] - t * L, b.cols[~local] - nl))
    m = int(counts.max(initial=0))
    out = np.full((F, m), -1, np.intp)
    Jl, Jg = np.zeros((F, m, L)), np.zeros((F, m, g))
    free, Jf = [], []
    filled = np.zeros(F, np.intp)
    for start, b, (t, local, lc, gc) in zip(rows.starts, rows.blocks, where, strict=True):
        at = np.arange(start, start + b.n_rows)
        if t < 0:
            free.append(at)
            Jf.append(np.zeros((b.n_rows, g)))
            Jf[-1][:, gc] = b.J
            continue
        k = slice(filled[t], filled[t] + b.n_rows)
        filled[t] += b.n_rows
        out[t, k] = at
        Jl[t][k, lc] = b.J[:, local]  # (Jl[t, k, lc] would put the column index first)
        Jg[t][k, gc] = b.J[:, ~local]
    cat = np.concatenate
    return FrameRows(
        F, L, out, Jl, Jg, cat(free) if free else np.zeros(0, np.intp), cat(Jf) if Jf else np.zeros((0, g))
    )


def stacked_rows(blocks: object, u: int) -> StackedRows:
    """The blocks ``evaluate`` returned, checked, with their rows' Δy, σ, kinds and groups stacked.

    Raises
    ------
    InputError
        As :func:`assemble`.
    """
    if isinstance(blocks, RowBlock) or not isinstance(blocks, Sequence):
        raise InputError("evaluate must return a sequence of RowBlock")
    blocks = [b for b in blocks]
    for b in blocks:
        if not isinstance(b, RowBlock):
            raise InputError(f"evaluate must return RowBlock objects, got {type(b).__name__}")
        if b.cols.size and int(b.cols.max()) >= u:
            raise InputError(
                f"evaluate returned a {b.kind!r} block with column {int(b.cols.max())} "
                f"but there are only {u} parameters"
            )
    sizes = [b.n_rows for b in blocks]
    n = int(sum(sizes))
    if n == 0:
        raise InputError("evaluate returned no observation rows")
    dy = np.concatenate([b.r for b in blocks])
    sigma = np.concatenate([b.sigma for b in blocks])
    kinds = np.repeat(np.array([b.kind for b in blocks]), sizes)
    groups = np.concatenate(
        [b.group if b.group is not None else np.full(b.n_rows, -1, np.int64) for b in blocks]
    )
    starts = [0]
    for m in sizes[:-1]:
        starts.append(starts[-1] + m)
    return StackedRows(blocks, starts, dy, sigma, kinds, groups)


@dataclass(frozen=True)
class ScaledNormal:
    """Column-scaled normal equations N_s·y = b_s at one point (the engine's NormalEquations).

    Attributes
    ----------
    Ns : ndarray or scipy.sparse.csc_matrix, shape (u, u)
        S⁻¹AᵀPWAS⁻¹.
    bs : ndarray, shape (u,)
        S⁻¹AᵀPW·Δy.
    s : ndarray, shape (u,)
        Column scales S_jj = sqrt(N_jj) (1 for a parameter no row touches).
    cost : float
        vᵀPWv at the point.
    w : ndarray, shape (n,)
        The robust weights the equations were formed with.
    rank_tol : float
        Relative threshold of the rank test.
    """

    Ns: NDArray | sp.csc_matrix
    bs: NDArray
    s: NDArray
    cost: float
    w: NDArray
    rank_tol: float

    def step(self, mu: float) -> NDArray:
        """Δx = S⁻¹y of (N_s + μI)·y = b_s (B.12); μ = 0 is plain Gauss–Newton (pseudo-inverse)."""
        return _solve(self.Ns, self.bs, mu, self.rank_tol) / self.s

    def predicted_decrease(self) -> float:
        """b_s·y of the Gauss–Newton step: the cost decrease of the linearised model."""
        return float(self.bs @ _solve(self.Ns, self.bs, 0.0, self.rank_tol))

    def analyse(self, cov_cols: NDArray) -> Analysis:
        """Rank, null space, condition and cofactors (of ``cov_cols``) of the undamped N_s."""
        if sp.issparse(self.Ns):
            return _analyse_sparse(self.Ns, self.s, self.rank_tol, cov_cols)
        return _analyse_dense(self.Ns, self.s, self.rank_tol, cov_cols)


def scaled_normal(system: RowSystem, sqrt_p: NDArray, w: NDArray, rank_tol: float) -> ScaledNormal:
    """Column-scaled normal equations of the rows with the weights p·w (C.4, C.5 (2)).

    N_s = S⁻¹AᵀPWAS⁻¹, b_s = S⁻¹AᵀPW·Δy, S = diag(sqrt(diag AᵀPWA)), cost vᵀPWv.

    Parameters
    ----------
    system : RowSystem
        The rows (n).
    sqrt_p : ndarray, shape (n,)
        sqrt(p_i) = σ0/σ_i.
    w : ndarray, shape (n,)
        Robust weights (ones without re-weighting).
    rank_tol : float
        Relative threshold of the rank test, kept for the steps and the analysis.

    Returns
    -------
    ScaledNormal
    """
    sqrt_w = sqrt_p * np.sqrt(w)
    lw = sqrt_w * system.dy
    cost = float(lw @ lw)
    if sp.issparse(system.A):
        Aw = sp.diags(sqrt_w) @ system.A
        N = (Aw.T @ Aw).tocsc()
        b = Aw.T @ lw
        s = column_scales(N.diagonal())
        Si = sp.diags(1.0 / s)
        Ns = (Si @ N @ Si).tocsc()
    else:
        Aw = system.A * sqrt_w[:, None]
        N = Aw.T @ Aw
        b = Aw.T @ lw
        s = column_scales(np.diag(N))
        Ns = N / np.outer(s, s)
    return ScaledNormal(Ns, b / s, s, cost, w, rank_tol)


def _pinv_solve(Ns: NDArray, bs: NDArray, rank_tol: float) -> NDArray:
    U, sv, Vt = np.linalg.svd(Ns)
    keep = sv > rank_tol * (sv[0] if sv.size else 0.0)
    return Vt[keep].T @ ((U[:, keep].T @ bs) / sv[keep])


def _solve(Ns: NDArray | sp.csc_matrix, bs: NDArray, mu: float, rank_tol: float) -> NDArray:
    """Scaled step y of (N_s + μI)·y = b_s; μ = 0 is plain Gauss–Newton (pseudo-inverse).

    Raises
    ------
    ValueError
        The damped equations hold an inf or a NaN (as ``cho_factor``/``cho_solve``: the rows
        that gave them are wrong).
    """
    u = bs.shape[0]
    if sp.issparse(Ns):
        M = (Ns + sp.identity(u, format="csc") * max(mu, 0.0)).tocsc()
        try:
            return spla.splu(M).solve(bs)
        except RuntimeError:  # exactly singular: regularise far below the rank tolerance
            M = (Ns + sp.identity(u, format="csc") * (0.01 * rank_tol)).tocsc()
            return spla.splu(M).solve(bs)
    if mu > 0 and u:
        M = np.array(Ns, dtype=float)
        M.flat[:: u + 1] += mu
        if not (np.isfinite(M).all() and np.isfinite(bs).all()):  # as cho_factor/cho_solve check
            raise ValueError("the normal equations contain infs or NaNs")
        # LAPACK's Cholesky directly (what cho_factor / cho_solve call, without their ~40 µs of
        # argument handling: a per-frame fit solves some thirty 12×12 systems)
        c, info = lapack.dpotrf(M, lower=0, clean=0, overwrite_a=1)
        if info == 0:
            y, info = lapack.dpotrs(c, bs, lower=0)
            if info == 0:
                return y
    return _pinv_solve(Ns, bs, rank_tol)


@dataclass(frozen=True)
class Analysis:
    """Rank analysis at the solution: rank, null space (u, d) of N_s, condition, cofactors."""

    rank: int
    null: NDArray  # (u, d) orthonormal basis of the null space of N_s
    condition: float
    Q: NDArray  # cofactor of cov_cols, original units
    qdiag: NDArray  # (u,) diag of Q, nan where not computed


def _analyse_dense(Ns: NDArray, s: NDArray, rank_tol: float, cov_cols: NDArray) -> Analysis:
    U, sv, Vt = np.linalg.svd(Ns)
    top = sv[0] if sv.size else 0.0
    keep = sv > rank_tol * top
    rank = int(np.count_nonzero(keep))
    condition = float(top / sv[-1]) if sv.size and sv[-1] > 0 else math.inf
    Qs = (Vt[keep].T / sv[keep]) @ U[:, keep].T  # (B.11) with 1/s_i := 0
    Q = Qs / np.outer(s, s)
    return Analysis(rank, Vt[~keep].T, condition, Q[np.ix_(cov_cols, cov_cols)], np.diag(Q))


def onenormest_reproducible(op: spla.LinearOperator) -> float:
    """``scipy.sparse.linalg.onenormest`` with the same answer every run.

    It draws its starting vectors from numpy's global random state, so the estimate (and a
    condition number, a rank decision and a calibration report with it) would change from run to
    run and with whatever drew random numbers before; here it draws from a fixed seed and the
    global state is left as it was.
    """
    # the legacy global state is what onenormest draws from (NPY002 is about new code's own draws)
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(0)  # noqa: NPY002
    try:
        return float(spla.onenormest(op))
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _analyse_sparse(Ns: sp.csc_matrix, s: NDArray, rank_tol: float, cov_cols: NDArray) -> Analysis:
    u = Ns.shape[0]
    eye = sp.identity(u, format="csc")
    try:
        lu = spla.splu(Ns)
        singular = False
    except RuntimeError:
        lu = spla.splu((Ns + eye * (0.01 * rank_tol)).tocsc())
        singular = True
    piv = np.abs(lu.U.diagonal())
    n_small = int(np.count_nonzero(piv <= rank_tol * piv.max()))
    norm1 = float(abs(Ns).sum(axis=0).max())  # exact: the largest column sum
    if singular:
        condition = math.inf
    else:
        inv = spla.LinearOperator((u, u), matvec=lu.solve, rmatvec=lu.solve, dtype=float)
        condition = norm1 * onenormest_reproducible(inv)
    null = np.zeros((u, 0))
    if n_small > 0 or condition > 1.0 / rank_tol:
        # subspace inverse iteration: (N_s + δI)⁻¹ amplifies null directions by ~1/δ
        solver = lu if singular else spla.splu((Ns + eye * (0.01 * rank_tol)).tocsc())
        m = min(u, max(n_small, 1) + 4)
        Z = np.random.default_rng(0).standard_normal((u, m))
        for _ in range(3):
            Z = np.linalg.qr(solver.solve(Z))[0]
        theta, W = np.linalg.eigh(Z.T @ (Ns @ Z))
        null = (Z @ W)[:, theta <= rank_tol * norm1]
    rank = u - null.shape[1]
    # Pseudo-inverse columns Q_s·E = P·(N_s + δI)⁻¹·P·E with P = I − ZZᵀ: projecting the null
    # space Z out of the right-hand side and the solution keeps its ~1/δ amplification out of
    # the determined parameters (for a regular N_s, P = I and the plain LU is used).
    solver = lu if null.shape[1] == 0 or singular else spla.splu((Ns + eye * (0.01 * rank_tol)).tocsc())

    def q_columns(cols: NDArray) -> NDArray:
        E = np.zeros((u, cols.size))
        E[cols, np.arange(cols.size)] = 1.0
        if null.shape[1]:
            E -= null @ (null.T @ E)
        X = solver.solve(E)
        if null.shape[1]:
            X -= null @ (null.T @ X)
        return X

    qs_diag = np.empty(u)
    for start in range(0, u, _DIAGONAL_CHUNK):  # the σ̂ of every parameter, in chunks of columns
        cols = np.arange(start, min(u, start + _DIAGONAL_CHUNK))
        qs_diag[cols] = q_columns(cols)[cols, np.arange(cols.size)]
    qdiag = np.where(qs_diag >= 0, qs_diag, np.nan) / s**2
    if null.shape[1]:
        qdiag[undetermined_mask(null)] = np.nan
    if cov_cols.size:
        Q = q_columns(cov_cols)[cov_cols] / np.outer(s[cov_cols], s[cov_cols])
    else:
        Q = np.zeros((0, 0))
    return Analysis(rank, null, condition, Q, qdiag)
