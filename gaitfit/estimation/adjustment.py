"""Weighted non-linear least-squares adjustment of observation rows (Calow 2005, ch. 2.2.3, app. B, C).

:func:`adjust` iterates Gauss–Newton steps on the weighted normal equations
N·Δx = n, N = AᵀPA, n = AᵀP·Δy, p_i = σ0²/σ_i² (C.4, C.5), damped by Levenberg–Marquardt (B.12),
optionally re-weighted robustly (IRLS), and reports σ̂0, redundancy, rank defect with the names of
the undetermined parameters, condition, cofactor and covariance matrices (C.5–C.9) in a frozen
:class:`AdjustmentResult`. Non-convergence is reported, never raised.

It is a thin front end: it checks its arguments and poses the rows as a problem of the one damped
Gauss–Newton engine (:mod:`~gaitfit.estimation.engine`: column scaling, damping schedule,
convergence test, status and message), on the dense or sparse design matrix and normal equations
of :mod:`~gaitfit.estimation.design` (steps, rank, null space, cofactors) with the robust weights
of :mod:`~gaitfit.estimation.robust`. Its own rules:

* **Step tolerance.** An accepted step is small when |Δx| ≤ tol·(|x| + tol); ``tol`` is also the
  engine's relative cost-decrease tolerance.
* **Robust phases.** Weights are recomputed at every linearisation from the residuals there and
  held while the damping searches a step. Tukey starts with Huber iterations until they converge
  (Tukey alone is not convex).
* **Redundancy** = n − r, with n the number of rows of non-zero weight (rows a Tukey weight
  rejects do not count); σ̂0 = sqrt(vᵀPWv/(n − r)) (C.5 (7)), nan when n − r ≤ 0, in which case
  the covariance uses σ0_prior. K = σ̂0²·Q (C.5 (8)), σ̂_i = σ̂0·sqrt(q_ii) (C.9).
* **Sparse path** (``sparse=True``, automatic for u > 200): A and N in ``scipy.sparse``; σ̂ of every
  parameter, the full covariance block only for ``covariance_cols`` (all when u ≤ 2000).
* **Frame path** (``frames=(F, L)``): the first F·L parameters are F frames of L each, no row
  touches two frames, the others are common to all; N in arrowhead form
  (:mod:`~gaitfit.estimation.frame_normal`), time linear in F; σ̂ of every parameter, the
  covariance block of the common ones unless ``covariance_cols`` asks for others.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.estimation.design import RowSystem, ScaledNormal, assemble, scaled_normal
from gaitfit.estimation.engine import (
    EstimationResult,
    Run,
    conclusion,
    gauss_newton,
    undetermined_mask,
)
from gaitfit.estimation.frame_normal import FrameNormal, frame_normal
from gaitfit.estimation.observations import RowBlock, _readonly
from gaitfit.estimation.robust import ROBUST_K, robust_variance_factor, robust_weights

__all__ = ["AdjustmentResult", "adjust"]

_DENSE_COVARIANCE_LIMIT = 2000


@dataclass(frozen=True)
class AdjustmentResult(EstimationResult):
    """Outcome of :func:`adjust`; all arrays are read-only.

    The fields of :class:`~gaitfit.estimation.engine.EstimationResult` (status, message, σ̂0 =
    sqrt(vᵀPWv / redundancy), redundancy, n_observations, n_unknowns, rank, rank_defect,
    undetermined, iterations, cost = vᵀPWv at the solution) and:

    Attributes
    ----------
    x : ndarray, shape (u,)
        Estimated parameters X̂.
    names : tuple of str
        Parameter names, length u.
    sigma0_prior : float
        A-priori σ0 used in the weights p_i = σ0²/σ_i² (C.4).
    cofactor : ndarray, shape (c, c)
        Cofactor matrix Q = N⁻¹ (pseudo-inverse when rank-deficient) of ``covariance_cols``.
    covariance : ndarray, shape (c, c)
        K = σ̂0²·Q (σ0_prior² when redundancy ≤ 0), parameter units squared.
    covariance_cols : tuple of int
        Parameter indices of the rows/columns of ``cofactor`` and ``covariance``.
    sd : ndarray, shape (u,)
        σ̂_i = σ̂0·sqrt(q_ii) (C.9); nan for undetermined parameters and parameters whose
        covariance was not computed.
    condition : float
        Condition number of the column-scaled normal matrix (2-norm; a 1-norm estimate on the
        sparse path); inf when singular.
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
    sigma0_prior: float
    cofactor: NDArray
    covariance: NDArray
    covariance_cols: tuple[int, ...]
    sd: NDArray
    condition: float
    residuals: NDArray
    normalized_residuals: NDArray
    robust_weights: NDArray
    kinds: NDArray
    groups: NDArray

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


class _RowProblem:
    """The rows of :func:`adjust` as a problem of the engine: weights, robust phase, update hook."""

    def __init__(
        self,
        evaluate: Callable[[NDArray], Sequence[RowBlock]],
        u: int,
        sparse: bool,
        update: Callable[[NDArray, NDArray], ArrayLike] | None,
        robust: str | None,
        robust_k: float,
        robust_kinds: Sequence[str] | None,
        sigma0_prior: float,
        rank_tol: float,
        tol: float,
        frames: tuple[int, int] | None = None,
    ) -> None:
        self.evaluate, self.u, self.sparse, self.update = evaluate, u, sparse, update
        self.frames = frames
        self.robust, self.robust_k, self.robust_kinds = robust, robust_k, robust_kinds
        self.sigma0_prior, self.rank_tol, self.tol = sigma0_prior, rank_tol, tol
        self.phase: str | None = "huber" if robust == "tukey" else robust

    def linearise(self, x: NDArray) -> RowSystem:
        return assemble(self.evaluate(x.copy()), self.u, self.sparse, self.frames)

    def _robust_args(self, system: RowSystem) -> tuple[float, NDArray]:
        k = self.robust_k if self.phase == self.robust else ROBUST_K["huber"]
        if self.robust_kinds is None:
            return k, np.ones(system.n, bool)
        robust = np.zeros(system.n, bool)
        for kind in self.robust_kinds:  # as np.isin, a third of its time for two kinds
            robust |= system.kinds == kind
        return k, robust

    def weights(self, system: RowSystem) -> NDArray:
        """IRLS weights of the current phase at ``system`` (all 1 without robust weighting)."""
        if self.phase is None:
            return np.ones(system.n)
        return robust_weights(system, self.phase, *self._robust_args(system))

    def variance_factor(self, system: RowSystem, w: NDArray) -> float:
        """Huber's correction of σ̂0² of an M-estimate (1 without robust weighting)."""
        if self.phase is None:
            return 1.0
        return robust_variance_factor(system, self.phase, *self._robust_args(system), w, self.u)

    def sqrt_p(self, system: RowSystem) -> NDArray:
        return self.sigma0_prior / system.sigma

    def normal_equations(self, system: RowSystem) -> ScaledNormal | FrameNormal:
        w = self.weights(system)
        if self.frames is not None:
            return frame_normal(system, self.sqrt_p(system), w, self.rank_tol)
        return scaled_normal(system, self.sqrt_p(system), w, self.rank_tol)

    def trial_cost(self, system: RowSystem, normal: ScaledNormal | FrameNormal) -> float:
        w = normal.w if system.n == normal.w.size else self.weights(system)
        return float(np.sum(w * (self.sqrt_p(system) * system.dy) ** 2))

    def apply(self, x: NDArray, dx: NDArray) -> NDArray:
        if self.update is None:
            return x + dx
        xn = np.array(self.update(x.copy(), dx.copy()), dtype=float)
        if xn.shape != (self.u,):
            raise InputError(f"update must return shape ({self.u},), got {xn.shape}")
        return xn

    def small_step(self, x: NDArray, dx: NDArray, x_new: NDArray) -> bool:
        return float(np.linalg.norm(dx)) <= self.tol * (float(np.linalg.norm(x)) + self.tol)

    def next_phase(self) -> bool:
        if self.phase == "huber" and self.robust == "tukey":
            self.phase = "tukey"
            return True
        return False


def _covariance_cols(
    covariance_cols: Sequence[int] | None, u: int, sparse: bool, frames: tuple[int, int] | None = None
) -> NDArray:
    """The parameters whose covariance block is returned, checked.

    By default all unless large and sparse, and the common ones on the frame path.
    """
    if covariance_cols is None and frames is not None:
        return np.arange(frames[0] * frames[1], u)
    if covariance_cols is None:
        return np.arange(u) if (u <= _DENSE_COVARIANCE_LIMIT or not sparse) else np.zeros(0, np.intp)
    cov_cols = np.asarray(covariance_cols)
    if cov_cols.ndim != 1 or (cov_cols.size and not np.issubdtype(cov_cols.dtype, np.integer)):
        raise InputError("covariance_cols must be a 1-D sequence of int")
    if cov_cols.size and (cov_cols.min() < 0 or cov_cols.max() >= u):
        raise InputError(f"covariance_cols must lie in [0, {u})")
    if np.unique(cov_cols).size != cov_cols.size:
        raise InputError("covariance_cols must be unique")
    return cov_cols.astype(np.intp)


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
    k = ROBUST_K.get(robust or "huber", 1.345) if robust_k is None else float(robust_k)
    if not (k > 0):
        raise InputError(f"robust_k must be > 0, got {robust_k!r}")
    if not (sigma0_prior > 0 and math.isfinite(sigma0_prior)):
        raise InputError(f"sigma0_prior must be finite and > 0, got {sigma0_prior!r}")
    rt = 1e-10 if rank_tol is None else float(rank_tol)
    if not (0 < rt < 1):
        raise InputError(f"rank_tol must be in (0, 1), got {rank_tol!r}")
    return x, nm, k, rt


def _check_frames(frames: object, u: int) -> tuple[int, int] | None:
    if frames is None:
        return None
    pair = tuple(frames) if isinstance(frames, tuple | list) else ()
    if len(pair) != 2 or not all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in pair):
        raise InputError(f"frames must be a pair of int (F, L), got {frames!r}")
    F, L = int(pair[0]), int(pair[1])
    if F < 1 or L < 1 or F * L > u:
        raise InputError(f"frames must be (F, L) with F, L ≥ 1 and F·L ≤ {u} parameters, got ({F}, {L})")
    return F, L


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
    frames: tuple[int, int] | None = None,
) -> AdjustmentResult:
    """Weighted Gauss–Newton / Levenberg–Marquardt adjustment of observation rows.

    Iterates X_{k+1} = X_k + Δx (C.6, 2.25) with Δx from the weighted normal equations
    (AᵀPA + μ·diag(AᵀPA))·Δx = AᵀP·Δy (C.5 (2), B.12), p_i = σ0²/σ_i² (C.4), on the engine
    :func:`~gaitfit.estimation.engine.gauss_newton` (damping, convergence, status and message as
    for every adjustment). See the module docstring for the tolerance, robust and redundancy rules.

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
        Levenberg–Marquardt damping, or plain Gauss–Newton (pseudo-inverse steps; on the sparse
        and frame paths a singular system regularised far below the rank tolerance).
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
        Relative singular-value threshold of the rank test, default 1e-10 (the sparse and frame
        paths' own forms of it: :mod:`~gaitfit.estimation.design`,
        :mod:`~gaitfit.estimation.frame_normal`).
    covariance_cols : sequence of int, optional
        Parameters whose cofactor/covariance block is returned; default all when u ≤ 2000 (and
        always on the dense path), none otherwise, the common ones with ``frames``. σ̂ of every
        parameter is returned regardless.
    frames : (F, L), optional
        The first F·L parameters are F frames of L parameters each and no row touches two frames
        (the rest are common to all frames): the normal equations are solved in arrowhead form
        (module docstring); ``sparse`` does not apply.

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
    use_sparse = (x.size > 200) if sparse is None else bool(sparse)
    fr = _check_frames(frames, x.size)
    cov_cols = _covariance_cols(covariance_cols, x.size, use_sparse, fr)
    problem = _RowProblem(
        evaluate, x.size, use_sparse, update, robust, k, robust_kinds, sigma0_prior, rt, tol, fr
    )
    run = gauss_newton(
        problem, x, max_iterations=max_iterations, mu0=mu0, damped=damping == "lm", tol_cost=tol
    )
    return _result(problem, run, nm, cov_cols)


def _result(problem: _RowProblem, run: Run, names: tuple[str, ...], cov_cols: NDArray) -> AdjustmentResult:
    """σ̂0, redundancy, rank analysis, covariance and the conclusion at the engine's solution."""
    system: RowSystem = run.point
    u = run.x.size
    normal = problem.normal_equations(system)
    w, cost = normal.w, normal.cost
    an = normal.analyse(cov_cols)
    d = u - an.rank
    und_mask = undetermined_mask(an.null)
    undetermined = tuple(n for n, m in zip(names, und_mask, strict=True) if m)
    redundancy = int(np.count_nonzero(w > 0)) - an.rank
    sigma0 = math.sqrt(cost * problem.variance_factor(system, w) / redundancy) if redundancy > 0 else math.nan
    factor = sigma0 if redundancy > 0 else problem.sigma0_prior
    # nan where the diagonal is undetermined or rounding made it negative (never a false 0)
    sd = factor * np.sqrt(np.where(an.qdiag >= 0, an.qdiag, np.nan))
    sd[und_mask] = np.nan
    status, message = conclusion(run, d, undetermined, sigma0, redundancy, an.condition)
    v = -system.dy
    return AdjustmentResult(
        x=_readonly(run.x),
        names=names,
        sigma0=sigma0,
        sigma0_prior=float(problem.sigma0_prior),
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
        iterations=run.iterations,
        status=status,
        message=message,
        cost=cost,
        residuals=_readonly(v),
        normalized_residuals=_readonly(v / system.sigma),
        robust_weights=_readonly(w),
        kinds=_readonly(system.kinds),
        groups=_readonly(system.groups),
    )
