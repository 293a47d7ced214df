"""Weighted non-linear least-squares adjustment (Calow 2005, ch. 2.2.3, app. B and C).

:func:`adjust` iterates Gauss–Newton steps on the weighted normal equations
N·Δx = n, N = AᵀPA, n = AᵀP·Δy, p_i = σ0²/σ_i² (C.4, C.5), damped by Levenberg–Marquardt (B.12),
optionally re-weighted robustly (IRLS), and reports σ̂0, redundancy, rank defect with the names of
the undetermined parameters, condition, cofactor and covariance matrices (C.5–C.9) in a frozen
:class:`AdjustmentResult`. Non-convergence is reported, never raised.

Design decisions (documented here once):

* **Column scaling.** All linear algebra works on the column-scaled normal matrix
  N_s = S⁻¹NS⁻¹ with S = diag(sqrt(N_jj)) (S_jj = 1 for a parameter no row touches), so rank,
  condition and damping do not depend on the units of the parameters.
* **Damping.** Marquardt's form: (N_s + μ·I)·y = S⁻¹n, Δx = S⁻¹y, i.e. N + μ·diag(N) in the
  original units — (B.12) applied to the scaled system. μ starts at ``mu0``, is divided by 10
  after a step that does not increase the cost vᵀPv and multiplied by 10 (the same iteration is
  repeated) after one that does (app. B).
* **Convergence.** After an accepted step, when |Δx| ≤ tol·(|x| + tol), or when the relative cost
  decrease is ≤ tol for a nearly undamped step (μ ≤ 1). If no μ ≤ 1e16 decreases the cost, the
  fit has converged when the Gauss–Newton step predicts a relative decrease ≤ 1e-6 and diverged
  otherwise (typically an inconsistent Jacobian).
* **Rank.** At the solution the UNDAMPED N_s is decomposed by SVD (app. B): singular values
  ≤ rank_tol·s_1 count as zero (default rank_tol = 1e-10), rank r is the number of the others,
  rank defect d = u − r (C.8), condition = s_1/s_u. A parameter is *undetermined* when the
  orthogonal projection of its unit vector onto the null space has length > 0.1 (invariant to the
  choice of the null-space basis). The cofactor matrix is the pseudo-inverse Q = S⁻¹N_s⁺S⁻¹
  (B.11 with 1/s_i := 0), which gives the correct cofactors of every determined parameter.
* **Redundancy** = n − r, with n the number of rows of non-zero weight (rows a Tukey weight
  rejects do not count); σ̂0 = sqrt(vᵀPWv/(n − r)) (C.5 (7)), nan when n − r ≤ 0, in which case
  the covariance uses σ0_prior. K = σ̂0²·Q (C.5 (8)), σ̂_i = σ̂0·sqrt(q_ii) (C.9).
* **Sparse path** (``sparse=True``, automatic for u > 200): A and N in ``scipy.sparse``, steps by
  sparse LU (``splu``). The rank test uses the LU pivots (|U_kk| ≤ rank_tol·max) and, when they or
  the 1-norm condition estimate hint at a defect, subspace inverse iteration with a Rayleigh–Ritz
  step to find the null space. σ̂ of every parameter comes from the diagonal of the (pseudo-)
  inverse, solved in chunks of unit columns with the null space projected out; the full
  covariance block only for ``covariance_cols``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.estimation.observations import RowBlock, _readonly

__all__ = ["AdjustmentResult", "Status", "adjust"]

Status = Literal["converged", "max_iterations", "rank_defect", "diverged"]

_ROBUST_K = {"huber": 1.345, "tukey": 4.685}
_MU_MAX = 1e16
_MU_MIN = 1e-12  # keeps N_s + μI safely positive definite when N_s is singular
_UNDETERMINED_LEVEL = 0.1
_DENSE_COVARIANCE_LIMIT = 2000
_DIAGONAL_CHUNK = 512


@dataclass(frozen=True)
class AdjustmentResult:
    """Outcome of :func:`adjust`; all arrays are read-only.

    Attributes
    ----------
    x : ndarray, shape (u,)
        Estimated parameters X̂.
    names : tuple of str
        Parameter names, length u.
    sigma0 : float
        A-posteriori σ̂0 = sqrt(vᵀPWv / redundancy) (C.5 (7)); nan if redundancy ≤ 0.
    sigma0_prior : float
        A-priori σ0 used in the weights p_i = σ0²/σ_i² (C.4).
    redundancy : int
        n − rank, n counting rows of non-zero weight.
    n_observations, n_unknowns : int
        Number of rows n and of parameters u.
    cofactor : ndarray, shape (c, c)
        Cofactor matrix Q = N⁻¹ (pseudo-inverse when rank-deficient) of ``covariance_cols``.
    covariance : ndarray, shape (c, c)
        K = σ̂0²·Q (σ0_prior² when redundancy ≤ 0), parameter units squared.
    covariance_cols : tuple of int
        Parameter indices of the rows/columns of ``cofactor`` and ``covariance``.
    sd : ndarray, shape (u,)
        σ̂_i = σ̂0·sqrt(q_ii) (C.9); nan for undetermined parameters and parameters whose
        covariance was not computed.
    rank, rank_defect : int
        Rank r of the column-scaled normal matrix and d = u − r (C.8).
    undetermined : tuple of str
        Names of the parameters with a significant component in the null space.
    condition : float
        Condition number of the column-scaled normal matrix (2-norm; a 1-norm estimate on the
        sparse path); inf when singular.
    iterations : int
        Number of linearisations (outer iterations).
    status : {"converged", "max_iterations", "rank_defect", "diverged"}
        Outcome; "rank_defect" takes precedence over "converged" and "max_iterations".
    message : str
        Human-readable sentence; names the undetermined parameters for a rank defect.
    cost : float
        vᵀPWv at the solution.
    residuals : ndarray, shape (n,)
        v = model − observed (C.5 (4)) in observation units.
    normalized_residuals : ndarray, shape (n,)
        v/σ per row.
    robust_weights : ndarray, shape (n,)
        Final IRLS weights (all 1 without ``robust``).
    kinds : ndarray of str, shape (n,)
        Row kind of each residual.
    groups : ndarray of int, shape (n,)
        Row group of each residual (−1 for rows without a group).
    """

    x: NDArray
    names: tuple[str, ...]
    sigma0: float
    sigma0_prior: float
    redundancy: int
    n_observations: int
    n_unknowns: int
    cofactor: NDArray
    covariance: NDArray
    covariance_cols: tuple[int, ...]
    sd: NDArray
    rank: int
    rank_defect: int
    undetermined: tuple[str, ...]
    condition: float
    iterations: int
    status: Status
    message: str
    cost: float
    residuals: NDArray
    normalized_residuals: NDArray
    robust_weights: NDArray
    kinds: NDArray
    groups: NDArray

    @property
    def success(self) -> bool:
        """True when ``status == "converged"``."""
        return self.status == "converged"

    def index_of(self, name: str) -> int:
        """Index of parameter ``name`` (InputError if unknown)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"unknown parameter name {name!r}") from None

    def sd_of(self, name: str) -> float:
        """σ̂ of parameter ``name``, in its unit."""
        return float(self.sd[self.index_of(name)])

    def _mask(self, kind: str | None) -> NDArray:
        mask = self.groups >= 0
        if kind is not None:
            mask &= self.kinds == kind
        return mask

    def rms_by_group(self, kind: str | None = None) -> dict[int, float]:
        """RMS of the residuals v per group (e.g. camera), observation units.

        Parameters
        ----------
        kind : str, optional
            Only rows of this kind; all grouped rows by default. Rows without a group are ignored.

        Returns
        -------
        dict of int to float
            Group label → sqrt(mean(v²)).
        """
        mask = self._mask(kind)
        out: dict[int, float] = {}
        for g in np.unique(self.groups[mask]):
            v = self.residuals[mask & (self.groups == g)]
            out[int(g)] = float(np.sqrt(np.mean(v**2)))
        return out

    def count_by_group(self, kind: str | None = None) -> dict[int, int]:
        """Count the rows per group (see :meth:`rms_by_group`)."""
        mask = self._mask(kind)
        g, c = np.unique(self.groups[mask], return_counts=True)
        return {int(a): int(b) for a, b in zip(g, c, strict=True)}


# ---------------------------------------------------------------------------------------------
# assembly


@dataclass(frozen=True)
class _System:
    A: NDArray | sp.csr_matrix
    dy: NDArray
    sigma: NDArray
    kinds: NDArray
    groups: NDArray

    @property
    def n(self) -> int:
        return int(self.dy.shape[0])


def _assemble(blocks: object, u: int, sparse: bool) -> _System:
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
    starts = np.concatenate([[0], np.cumsum(sizes)])
    if sparse:
        ri = np.concatenate(
            [
                np.repeat(np.arange(s, s + b.n_rows), b.cols.size)
                for s, b in zip(starts[:-1], blocks, strict=True)
            ]
        )
        ci = np.concatenate([np.tile(b.cols, b.n_rows) for b in blocks])
        data = np.concatenate([b.J.ravel() for b in blocks])
        A: NDArray | sp.csr_matrix = sp.csr_matrix((data, (ri, ci)), shape=(n, u))
    else:
        A = np.zeros((n, u))
        for s, b in zip(starts[:-1], blocks, strict=True):
            A[np.ix_(np.arange(s, s + b.n_rows), b.cols)] = b.J
    return _System(A, dy, sigma, kinds, groups)


def _normal(system: _System, sqrt_w: NDArray) -> tuple[object, NDArray, NDArray, float]:
    """Column-scaled normal equations N_s, b_s = S⁻¹AᵀPW·Δy, scale S, cost vᵀPWv."""
    lw = sqrt_w * system.dy
    cost = float(lw @ lw)
    if sp.issparse(system.A):
        Aw = sp.diags(sqrt_w) @ system.A
        N = (Aw.T @ Aw).tocsc()
        b = Aw.T @ lw
        d = N.diagonal()
        s = np.where(d > 0, np.sqrt(np.where(d > 0, d, 1.0)), 1.0)
        Si = sp.diags(1.0 / s)
        Ns = (Si @ N @ Si).tocsc()
    else:
        Aw = system.A * sqrt_w[:, None]
        N = Aw.T @ Aw
        b = Aw.T @ lw
        d = np.diag(N)
        s = np.where(d > 0, np.sqrt(np.where(d > 0, d, 1.0)), 1.0)
        Ns = N / np.outer(s, s)
    return Ns, b / s, s, cost


def _pinv_solve(Ns: NDArray, bs: NDArray, rank_tol: float) -> NDArray:
    U, sv, Vt = np.linalg.svd(Ns)
    keep = sv > rank_tol * (sv[0] if sv.size else 0.0)
    return Vt[keep].T @ ((U[:, keep].T @ bs) / sv[keep])


def _solve(Ns: object, bs: NDArray, mu: float, rank_tol: float) -> NDArray:
    """Scaled step y of (N_s + μI)·y = b_s; μ = 0 is plain Gauss–Newton (pseudo-inverse)."""
    u = bs.shape[0]
    if sp.issparse(Ns):
        M = (Ns + sp.identity(u, format="csc") * max(mu, 0.0)).tocsc()
        try:
            return spla.splu(M).solve(bs)
        except RuntimeError:  # exactly singular: regularise far below the rank tolerance
            M = (Ns + sp.identity(u, format="csc") * (0.01 * rank_tol)).tocsc()
            return spla.splu(M).solve(bs)
    if mu > 0:
        try:
            return sla.cho_solve(sla.cho_factor(Ns + mu * np.eye(u)), bs)
        except np.linalg.LinAlgError:
            pass
    return _pinv_solve(Ns, bs, rank_tol)


def _scaled_residuals(system: _System, mask: NDArray) -> NDArray | None:
    """Normalised residuals e = Δy/σ of the robust rows over 1.4826·median|e| (MAD); None if all 0."""
    e = system.dy[mask] / system.sigma[mask]
    if e.size == 0:
        return None
    scale = 1.4826 * float(np.median(np.abs(e)))
    emax = float(np.max(np.abs(e)))
    if emax == 0.0:
        return None
    return e / max(scale, 1e-12 * emax)


def _robust_weights(system: _System, method: str, k: float, mask: NDArray) -> NDArray:
    """IRLS weights w = ψ(t)/t of the MAD-scaled normalised residuals t (Huber or Tukey)."""
    w = np.ones(system.n)
    t = _scaled_residuals(system, mask)
    if t is None:
        return w
    if method == "huber":
        w[mask] = np.minimum(1.0, k / np.maximum(np.abs(t), 1e-300))
    else:
        w[mask] = np.where(np.abs(t) < k, (1.0 - (t / k) ** 2) ** 2, 0.0)
    return w


def _robust_variance_factor(
    system: _System, method: str, k: float, mask: NDArray, w: NDArray, u: int
) -> float:
    """Huber's correction of σ̂0² for an M-estimate (Huber 1981, *Robust Statistics*, eq. 7.6.5).

    σ̂0² = K² · Σψ²/(n − u) / m², m = mean ψ', K = 1 + (u/n)·var(ψ')/m², with ψ = w·e on the
    rows (e = Δy/σ) and ψ' the derivative at the MAD-scaled residual (1 for rows not re-weighted).
    Without it σ̂0 from the down-weighted residuals understates the scatter: for Gaussian noise
    and Huber's k = 1.345 by about 13 %.
    Returns the factor by which the plain Σw·e²/(n − u) is to be multiplied.
    """
    e = system.dy / system.sigma
    dpsi = np.ones(system.n)
    t = _scaled_residuals(system, mask)
    if t is not None:
        if method == "huber":
            dpsi[mask] = (np.abs(t) <= k).astype(float)
        else:
            q = (t / k) ** 2
            dpsi[mask] = np.where(q < 1.0, (1.0 - q) * (1.0 - 5.0 * q), 0.0)
    n = system.n
    m = float(np.mean(dpsi))
    plain = float(np.sum(w * e**2))
    if m <= 0 or plain <= 0 or n <= u:
        return 1.0
    K = 1.0 + (u / n) * float(np.var(dpsi)) / m**2
    return K**2 * float(np.sum((w * e) ** 2)) / m**2 / plain


# ---------------------------------------------------------------------------------------------
# analysis at the solution


@dataclass(frozen=True)
class _Analysis:
    rank: int
    null: NDArray  # (u, d) orthonormal basis of the null space of N_s
    condition: float
    Q: NDArray  # cofactor of cov_cols, original units
    qdiag: NDArray  # (u,) diag of Q, nan where not computed


def _analyse_dense(Ns: NDArray, s: NDArray, rank_tol: float, cov_cols: NDArray) -> _Analysis:
    U, sv, Vt = np.linalg.svd(Ns)
    top = sv[0] if sv.size else 0.0
    keep = sv > rank_tol * top
    rank = int(np.count_nonzero(keep))
    condition = float(top / sv[-1]) if sv.size and sv[-1] > 0 else math.inf
    Qs = (Vt[keep].T / sv[keep]) @ U[:, keep].T  # (B.11) with 1/s_i := 0
    Q = Qs / np.outer(s, s)
    return _Analysis(rank, Vt[~keep].T, condition, Q[np.ix_(cov_cols, cov_cols)], np.diag(Q))


def _analyse_sparse(Ns: sp.csc_matrix, s: NDArray, rank_tol: float, cov_cols: NDArray) -> _Analysis:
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
    norm1 = spla.onenormest(Ns)
    if singular:
        condition = math.inf
    else:
        inv = spla.LinearOperator((u, u), matvec=lu.solve, rmatvec=lu.solve, dtype=float)
        condition = float(norm1 * spla.onenormest(inv))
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
        qdiag[np.sqrt(np.sum(null**2, axis=1)) > _UNDETERMINED_LEVEL] = np.nan
    if cov_cols.size:
        Q = q_columns(cov_cols)[cov_cols] / np.outer(s[cov_cols], s[cov_cols])
    else:
        Q = np.zeros((0, 0))
    return _Analysis(rank, null, condition, Q, qdiag)


# ---------------------------------------------------------------------------------------------
# the adjustment


def _check_args(
    x0: ArrayLike,
    names: Sequence[str],
    max_iterations: int,
    tol: float,
    damping: str | None,
    mu0: float,
    robust: str | None,
    robust_k: float | None,
    sigma0_prior: float,
    rank_tol: float | None,
) -> tuple[NDArray, tuple[str, ...], float, float]:
    x = np.array(x0, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise InputError(f"x0 must be a non-empty 1-D array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError("x0 must be finite")
    if isinstance(names, str):
        raise InputError("names must be a sequence of str, not a single str")
    nm = tuple(names)
    if len(nm) != x.size or not all(isinstance(a, str) for a in nm):
        raise InputError(f"names must hold {x.size} strings (one per element of x0), got {len(nm)}")
    if len(set(nm)) != len(nm):
        raise InputError("names must be unique")
    if not isinstance(max_iterations, int) or max_iterations < 1:
        raise InputError(f"max_iterations must be an int ≥ 1, got {max_iterations!r}")
    if not (tol > 0):
        raise InputError(f"tol must be > 0, got {tol!r}")
    if damping not in ("lm", None):
        raise InputError(f"damping must be 'lm' or None, got {damping!r}")
    if not (mu0 > 0):
        raise InputError(f"mu0 must be > 0, got {mu0!r}")
    if robust not in (None, "huber", "tukey"):
        raise InputError(f"robust must be None, 'huber' or 'tukey', got {robust!r}")
    k = _ROBUST_K.get(robust or "huber", 1.345) if robust_k is None else float(robust_k)
    if not (k > 0):
        raise InputError(f"robust_k must be > 0, got {robust_k!r}")
    if not (sigma0_prior > 0 and math.isfinite(sigma0_prior)):
        raise InputError(f"sigma0_prior must be finite and > 0, got {sigma0_prior!r}")
    rt = 1e-10 if rank_tol is None else float(rank_tol)
    if not (0 < rt < 1):
        raise InputError(f"rank_tol must be in (0, 1), got {rank_tol!r}")
    return x, nm, k, rt


def adjust(
    evaluate: Callable[[NDArray], Sequence[RowBlock]],
    x0: ArrayLike,
    names: Sequence[str],
    *,
    max_iterations: int = 50,
    tol: float = 1e-10,
    damping: Literal["lm"] | None = "lm",
    mu0: float = 1e-3,
    robust: Literal["huber", "tukey"] | None = None,
    robust_k: float | None = None,
    robust_kinds: Sequence[str] | None = None,
    update: Callable[[NDArray, NDArray], ArrayLike] | None = None,
    sparse: bool | None = None,
    sigma0_prior: float = 1.0,
    rank_tol: float | None = None,
    covariance_cols: Sequence[int] | None = None,
) -> AdjustmentResult:
    """Weighted Gauss–Newton / Levenberg–Marquardt adjustment of observation rows.

    Iterates X_{k+1} = X_k + Δx (C.6, 2.25) with Δx from the weighted normal equations
    (AᵀPA + μ·diag(AᵀPA))·Δx = AᵀP·Δy (C.5 (2), B.12), p_i = σ0²/σ_i² (C.4). See the module
    docstring for the damping, convergence, rank and redundancy rules.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(x) -> sequence of RowBlock`` linearised at ``x``: Jacobians of the model and
        Δy = observed − model. Must not modify ``x``.
    x0 : ndarray, shape (u,)
        Starting values.
    names : sequence of str, length u
        Unique parameter names (used in messages and ``undetermined``).
    max_iterations : int, default 50
        Maximum number of linearisations.
    tol : float, default 1e-10
        Relative step / cost-decrease tolerance of the convergence test.
    damping : {"lm", None}, default "lm"
        Levenberg–Marquardt damping, or plain Gauss–Newton (pseudo-inverse steps).
    mu0 : float, default 1e-3
        Initial μ, relative to the unit diagonal of the column-scaled normal matrix.
    robust : {None, "huber", "tukey"}, default None
        IRLS re-weighting of the rows by the Huber or Tukey-biweight weight of the normalised
        residual Δy/σ divided by its robust scale 1.4826·median|Δy/σ| (R2.6). Tukey starts with
        Huber iterations until they converge (Tukey alone is not convex).
    robust_k : float, optional
        Tuning constant in robust-scale units: 1.345 (Huber) or 4.685 (Tukey) by default.
    robust_kinds : sequence of str, optional
        Row kinds that are re-weighted and enter the robust scale; all rows by default. Exclude
        rows whose residual is zero by construction (air friction) — they would shrink the scale.
    update : callable, optional
        ``update(x, dx) -> x_new`` applies a step (e.g. to enforce joint limits); x + dx default.
    sparse : bool, optional
        Assemble A and N with ``scipy.sparse`` and solve by sparse LU; default: when u > 200.
    sigma0_prior : float, default 1.0
        A-priori σ0 of the weights (C.4).
    rank_tol : float, optional
        Relative singular-value threshold of the rank test, default 1e-10.
    covariance_cols : sequence of int, optional
        Parameters whose cofactor/covariance block is returned; default all when u ≤ 2000 (and
        always on the dense path), none otherwise. σ̂ of every parameter is returned regardless.

    Returns
    -------
    AdjustmentResult
        Estimate, σ̂0, redundancy, covariance, rank information, status and residuals.

    Raises
    ------
    InputError
        (a ``ValueError``) for bad arguments or malformed rows; the message names the argument.

    Examples
    --------
    >>> import numpy as np
    >>> from gaitfit.estimation import linear_rows
    >>> t = np.arange(5.0)
    >>> y = 1.0 + 2.0 * t
    >>> ev = lambda x: [linear_rows(np.c_[np.ones(5), t], [0, 1], y, x, 0.1, "line")]
    >>> res = adjust(ev, np.zeros(2), ["a", "b"])
    >>> np.round(res.x, 6).tolist(), res.status
    ([1.0, 2.0], 'converged')
    """
    x, nm, k, rt = _check_args(
        x0, names, max_iterations, tol, damping, mu0, robust, robust_k, sigma0_prior, rank_tol
    )
    u = x.size
    use_sparse = (u > 200) if sparse is None else bool(sparse)
    if covariance_cols is None:
        cov_cols = np.arange(u) if (u <= _DENSE_COVARIANCE_LIMIT or not use_sparse) else None
    else:
        cov_cols = np.asarray(covariance_cols)
        if cov_cols.ndim != 1 or (cov_cols.size and not np.issubdtype(cov_cols.dtype, np.integer)):
            raise InputError("covariance_cols must be a 1-D sequence of int")
        if cov_cols.size and (cov_cols.min() < 0 or cov_cols.max() >= u):
            raise InputError(f"covariance_cols must lie in [0, {u})")
        if np.unique(cov_cols).size != cov_cols.size:
            raise InputError("covariance_cols must be unique")
    cov_cols = np.zeros(0, np.intp) if cov_cols is None else cov_cols.astype(np.intp)

    def step(xk: NDArray, dx: NDArray) -> NDArray:
        if update is None:
            return xk + dx
        xn = np.array(update(xk.copy(), dx.copy()), dtype=float)
        if xn.shape != (u,):
            raise InputError(f"update must return shape ({u},), got {xn.shape}")
        return xn

    def robust_mask(system: _System) -> NDArray:
        if robust_kinds is None:
            return np.ones(system.n, bool)
        return np.isin(system.kinds, list(robust_kinds))

    def weights_for(system: _System, phase: str | None) -> NDArray:
        if phase is None:
            return np.ones(system.n)
        kk = k if phase == robust else _ROBUST_K["huber"]
        return _robust_weights(system, phase, kk, robust_mask(system))

    def variance_factor(system: _System, phase: str | None, w: NDArray) -> float:
        if phase is None:
            return 1.0
        kk = k if phase == robust else _ROBUST_K["huber"]
        return _robust_variance_factor(system, phase, kk, robust_mask(system), w, u)

    def sqrt_p(system: _System) -> NDArray:
        return sigma0_prior / system.sigma

    system = _assemble(evaluate(x.copy()), u, use_sparse)
    phase: str | None = "huber" if robust == "tukey" else robust
    mu = mu0 if damping == "lm" else 0.0
    status: Status = "max_iterations"
    note = ""
    cost0: float | None = None
    iterations = 0
    dx_norm = math.nan
    while iterations < max_iterations:
        iterations += 1
        w = weights_for(system, phase)
        Ns, bs, s, cost = _normal(system, sqrt_p(system) * np.sqrt(w))
        cost0 = cost if cost0 is None else cost0
        accepted = False
        while True:
            mu_used = mu
            dx = _solve(Ns, bs, mu, rt) / s
            x_try = step(x, dx)
            sys_try = _assemble(evaluate(x_try.copy()), u, use_sparse)
            w_try = w if sys_try.n == system.n else weights_for(sys_try, phase)
            with np.errstate(over="ignore", invalid="ignore"):  # a wild step: cost = inf
                cost_try = float(np.sum(w_try * (sqrt_p(sys_try) * sys_try.dy) ** 2))
            finite = math.isfinite(cost_try) and bool(np.all(np.isfinite(x_try)))
            if damping is None:
                if not finite or cost_try > 1e10 * max(cost0, 1e-300):
                    status, note = "diverged", "the cost grew without bound (plain Gauss–Newton)"
                else:
                    accepted = True
                break
            if finite and cost_try <= cost:
                accepted = True
                mu = max(mu / 10.0, _MU_MIN)
                break
            mu *= 10.0
            if mu > _MU_MAX:
                y_gn = _solve(Ns, bs, 0.0, rt)
                predicted = float(bs @ y_gn)
                if predicted <= 1e-6 * cost:
                    status, note = "converged", "no further decrease of the cost is possible"
                else:
                    status = "diverged"
                    note = (
                        f"no damped step reduces the cost although the linear model predicts "
                        f"a decrease of {predicted:.3g}; check the Jacobians"
                    )
                mu = mu0
                break
        if not accepted:
            break
        dx_norm = float(np.linalg.norm(dx))
        small_step = dx_norm <= tol * (float(np.linalg.norm(x)) + tol)
        small_cost = abs(cost - cost_try) <= tol * cost and mu_used <= 1.0
        x, system = x_try, sys_try
        if small_step or small_cost:
            if phase == "huber" and robust == "tukey":
                phase = "tukey"
                continue
            status = "converged"
            break
    return _result(
        system,
        x,
        nm,
        phase,
        weights_for,
        variance_factor,
        sqrt_p,
        rt,
        cov_cols,
        sigma0_prior,
        iterations,
        status,
        note,
        dx_norm,
    )


def _result(
    system: _System,
    x: NDArray,
    names: tuple[str, ...],
    phase: str | None,
    weights_for: Callable[[_System, str | None], NDArray],
    variance_factor: Callable[[_System, str | None, NDArray], float],
    sqrt_p: Callable[[_System], NDArray],
    rank_tol: float,
    cov_cols: NDArray,
    sigma0_prior: float,
    iterations: int,
    status: Status,
    note: str,
    dx_norm: float,
) -> AdjustmentResult:
    u = x.size
    w = weights_for(system, phase)
    Ns, _, s, cost = _normal(system, sqrt_p(system) * np.sqrt(w))
    if sp.issparse(Ns):
        an = _analyse_sparse(Ns, s, rank_tol, cov_cols)
    else:
        an = _analyse_dense(Ns, s, rank_tol, cov_cols)
    d = u - an.rank
    leverage = np.sqrt(np.sum(an.null**2, axis=1)) if an.null.size else np.zeros(u)
    und_mask = leverage > _UNDETERMINED_LEVEL
    undetermined = tuple(n for n, m in zip(names, und_mask, strict=True) if m)
    n_eff = int(np.count_nonzero(w > 0))
    redundancy = n_eff - an.rank
    sigma0 = math.sqrt(cost * variance_factor(system, phase, w) / redundancy) if redundancy > 0 else math.nan
    factor = sigma0 if redundancy > 0 else sigma0_prior
    # nan where the diagonal is undetermined or rounding made it negative (never a false 0)
    sd = factor * np.sqrt(np.where(an.qdiag >= 0, an.qdiag, np.nan))
    sd[und_mask] = np.nan

    if status == "diverged":
        message = f"diverged after {iterations} iterations: {note}"
    elif d > 0:
        status = "rank_defect"
        message = (
            f"rank defect {d}: the observations do not determine "
            f"{', '.join(undetermined) or 'some parameter combination'} "
            f"(only combinations of them); add observations or constraints"
        )
    elif status == "max_iterations":
        message = f"not converged after {iterations} iterations (last |Δx| = {dx_norm:.3g})"
    else:
        message = (
            f"converged after {iterations} iterations: σ̂0 = {sigma0:.4g} "
            f"(redundancy {redundancy}, condition {an.condition:.3g})"
        )
        if note:
            message += f"; {note}"
    v = -system.dy
    return AdjustmentResult(
        x=_readonly(x),
        names=names,
        sigma0=sigma0,
        sigma0_prior=float(sigma0_prior),
        redundancy=int(redundancy),
        n_observations=system.n,
        n_unknowns=u,
        cofactor=_readonly(an.Q),
        covariance=_readonly(factor**2 * an.Q),
        covariance_cols=tuple(int(c) for c in cov_cols),
        sd=_readonly(sd),
        rank=int(an.rank),
        rank_defect=int(d),
        undetermined=undetermined,
        condition=float(an.condition),
        iterations=iterations,
        status=status,
        message=message,
        cost=cost,
        residuals=_readonly(v),
        normalized_residuals=_readonly(v / system.sigma),
        robust_weights=_readonly(w),
        kinds=_readonly(system.kinds),
        groups=_readonly(system.groups),
    )
