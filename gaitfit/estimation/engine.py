"""The one damped Gauss–Newton engine of every adjustment (Calow 2005, ch. 2.2.3, app. B, C.5–C.8).

:func:`gauss_newton` iterates X_{k+1} = X_k + Δx (C.6, 2.25) on a :class:`Problem`: whatever
linearises the model and solves its normal equations — the stacked rows of
:func:`~gaitfit.estimation.adjust` (dense or ``scipy.sparse``, :mod:`~gaitfit.estimation.design`),
the arrowhead system of :func:`~gaitfit.motion.sequence.sequence_adjust`
(:mod:`~gaitfit.estimation.arrow`). What they share is decided here, once:

* **Column scaling.** The normal matrix is solved as N_s = S⁻¹NS⁻¹ with S = diag(sqrt(N_jj))
  (:func:`column_scales`; S_jj = 1 for a parameter no row touches), so rank, condition and damping
  do not depend on the parameters' units.
* **Damping** (B.12, Marquardt's form): the problem solves (N_s + μI)·y = S⁻¹n, Δx = S⁻¹y, i.e.
  N + μ·diag(N) in the original units. μ starts at ``mu0``; after a step that does not increase
  the cost it is divided by 10 (not below 10⁻¹², which keeps N_s + μI positive definite when N_s
  is singular); after one that does, or whose system cannot be solved, it is multiplied by 10 and
  the same iteration repeated. Without damping (plain Gauss–Newton) every finite step is taken,
  and the fit has diverged when the cost grows 10¹⁰-fold.
* **Convergence.** "Converged" means one of: (1) an accepted step is small by the problem's own
  tolerance (:meth:`Problem.small_step`: a relative |Δx| for :func:`adjust`, a change of every
  frame's state for the sequence); (2) an accepted, nearly undamped step (μ ≤ 1) lowers the cost
  by no more than ``tol_cost`` relative; (3) no damped step up to μ = 10¹⁶ lowers the cost and the
  undamped Gauss–Newton step predicts a relative decrease ≤ 10⁻⁶ — a minimum to working precision.
  When it predicts more, the fit has *diverged* (typically an inconsistent Jacobian). Otherwise the
  status after ``max_iterations`` linearisations is "max_iterations".
* **Status and message** (:func:`conclusion`): "diverged" first; then "rank_defect" when the rank
  analysis at the solution finds a defect d = u − r > 0 (C.8), over "converged" and
  "max_iterations". A parameter is *undetermined* when the orthogonal projection of its unit vector
  onto the null space is longer than 0.1 (:func:`undetermined_mask`; invariant to the choice of
  the null-space basis).
* **Result.** Every adjustment returns a frozen subclass of :class:`EstimationResult`: status,
  message, σ̂0, redundancy, rank, rank defect and the undetermined parameters' names.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Literal, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "EstimationResult",
    "NormalEquations",
    "Problem",
    "Run",
    "Status",
    "column_scales",
    "conclusion",
    "gauss_newton",
    "undetermined_mask",
]

log = logging.getLogger(__name__)

Status = Literal["converged", "max_iterations", "rank_defect", "diverged"]

MU_MIN = 1e-12
MU_MAX = 1e16
TOL_COST = 1e-10
PREDICTED_DECREASE = 1e-6  # relative: below it a stalled fit sits at a minimum
UNDETERMINED_LEVEL = 0.1
DIVERGED_GROWTH = 1e10  # plain Gauss–Newton: the cost grew this much


@dataclass(frozen=True)
class EstimationResult:
    """What every adjustment returns: its outcome and the figures of its quality (C.5–C.9).

    Attributes
    ----------
    sigma0 : float
        A-posteriori σ̂0 = sqrt(Σw·e² / redundancy) (C.5 (7)); nan when redundancy ≤ 0.
    redundancy : int
        n − r, n counting the rows of non-zero weight.
    n_observations, n_unknowns : int
        Number of rows n and of unknowns u.
    rank, rank_defect : int
        Rank r of the column-scaled normal matrix and d = u − r (C.8).
    undetermined : tuple of str
        Names of the unknowns with a significant component in the null space.
    iterations : int
        Number of linearisations (outer iterations).
    status : {"converged", "max_iterations", "rank_defect", "diverged"}
        Outcome (module docstring); "rank_defect" takes precedence over "converged" and
        "max_iterations".
    message : str
        Human-readable sentence; names the undetermined unknowns for a rank defect.
    cost : float
        The cost at the solution (vᵀPWv; with robust weights at a fixed scale 2s²·Σρ(e/s)).
    """

    sigma0: float
    redundancy: int
    n_observations: int
    n_unknowns: int
    rank: int
    rank_defect: int
    undetermined: tuple[str, ...]
    iterations: int
    status: Status
    message: str
    cost: float

    @property
    def success(self) -> bool:
        """True when ``status == "converged"``."""
        return self.status == "converged"


class NormalEquations(Protocol):
    """The normal equations at one point, as the engine uses them."""

    @property
    def cost(self) -> float:
        """The cost at the point."""
        ...

    def step(self, mu: float) -> NDArray:
        """Δx of (N_s + μI)·y = S⁻¹n, Δx = S⁻¹y; raises LinAlgError (or ValueError) if it cannot be solved."""
        ...

    def predicted_decrease(self) -> float:
        """nᵀΔx of the undamped step: the decrease of the cost the linear model predicts (nan: none)."""
        ...


PointT = TypeVar("PointT")
NormalT = TypeVar("NormalT", bound=NormalEquations)


class Problem(Protocol[PointT, NormalT]):
    """What an adjustment gives the engine: its model linearised, its normal equations, its tolerance.

    Generic in the problem's own types of a linearisation (*point*) and of its normal equations.
    """

    def linearise(self, x: NDArray) -> PointT:
        """The model at x (rows, frames' normal equations, …), the engine's *point*."""
        ...

    def normal_equations(self, point: PointT) -> NormalT:
        """The normal equations an iteration starts from at ``point`` (weights decided here)."""
        ...

    def trial_cost(self, point: PointT, normal: NormalT) -> float:
        """The cost at a trial ``point``, comparable with ``normal.cost`` (the same weights)."""
        ...

    def apply(self, x: NDArray, dx: NDArray) -> NDArray:
        """The parameters after the step dx (x + dx, or e.g. with joint limits enforced)."""
        ...

    def small_step(self, x: NDArray, dx: NDArray, x_new: NDArray) -> bool:
        """Whether the accepted step x → x_new (proposed dx) is within the problem's tolerance."""
        ...

    def next_phase(self) -> bool:
        """At convergence: True when the problem starts another phase (Huber → Tukey) instead."""
        ...


@dataclass(frozen=True)
class Run:
    """The engine's outcome before the rank analysis.

    Attributes
    ----------
    x : ndarray, shape (u,)
        The last accepted parameters.
    point : object
        The problem's linearisation at ``x``.
    iterations : int
        Linearisations.
    status : {"converged", "max_iterations", "diverged"}
    note : str
        Why a fit stopped without an accepted step ("" otherwise).
    step_norm : float
        |Δx| of the last accepted step (nan if none).
    """

    x: NDArray
    point: Any
    iterations: int
    status: Literal["converged", "max_iterations", "diverged"]
    note: str
    step_norm: float


@dataclass(frozen=True)
class _Trial:
    x: NDArray
    point: Any
    dx: NDArray
    cost: float
    mu: float  # the damping the step was solved with
    finite: bool  # cost and x_try finite


@dataclass(frozen=True)
class _Stop:
    status: Literal["converged", "diverged"]
    note: str


def column_scales(diagonal: NDArray) -> NDArray:
    """S_jj = sqrt(N_jj) of the column scaling; 1 where the diagonal is not positive."""
    d = np.asarray(diagonal)
    return np.where(d > 0, np.sqrt(np.where(d > 0, d, 1.0)), 1.0)


def undetermined_mask(null: NDArray) -> NDArray:
    """Parameters whose unit vector projects onto the null space (u, d) longer than 0.1, shape (u,)."""
    return np.sqrt(np.sum(null**2, axis=1)) > UNDETERMINED_LEVEL


def gauss_newton(
    problem: Problem[PointT, NormalT],
    x0: NDArray,
    *,
    max_iterations: int,
    mu0: float = 1e-3,
    damped: bool = True,
    tol_cost: float = TOL_COST,
    point0: PointT | None = None,
) -> Run:
    """Damped Gauss–Newton iterations (B.12, C.6) until converged, diverged or ``max_iterations``.

    Parameters
    ----------
    problem : Problem
        The adjustment's model and normal equations.
    x0 : ndarray, shape (u,)
        Starting parameters.
    max_iterations : int
        Most linearisations.
    mu0 : float, default 1e-3
        Initial μ, relative to the unit diagonal of the column-scaled normal matrix.
    damped : bool, default True
        Levenberg–Marquardt damping, or plain Gauss–Newton steps (μ = 0).
    tol_cost : float, default 1e-10
        Relative cost decrease of a nearly undamped step that counts as converged.
    point0 : object, optional
        ``problem.linearise(x0)`` when the caller already has it.

    Returns
    -------
    Run
        x, its linearisation, iterations, status ("converged", "max_iterations", "diverged").
    """
    x = x0
    point = problem.linearise(x) if point0 is None else point0
    mu = mu0 if damped else 0.0
    status: Literal["converged", "max_iterations", "diverged"] = "max_iterations"
    note = ""
    iterations = 0
    step_norm = math.nan
    cost0: float | None = None
    while iterations < max_iterations:
        iterations += 1
        normal = problem.normal_equations(point)
        cost0 = normal.cost if cost0 is None else cost0
        found = _damped_step(problem, normal, x, mu) if damped else _plain_step(problem, normal, x, cost0)
        if isinstance(found, _Stop):
            status, note = found.status, found.note
            break
        mu = max(found.mu / 10.0, MU_MIN) if damped else 0.0
        step_norm = float(np.linalg.norm(found.dx))
        small = problem.small_step(x, found.dx, found.x) or (
            abs(normal.cost - found.cost) <= tol_cost * normal.cost and found.mu <= 1.0
        )
        x, point = found.x, found.point
        log.debug("step %d: cost %.6g, μ %.3g, |Δx| %.3g", iterations, found.cost, found.mu, step_norm)
        if small:
            if problem.next_phase():
                continue
            status = "converged"
            break
    return Run(x, point, iterations, status, note, step_norm)


def _trial(problem: Problem[PointT, NormalT], normal: NormalT, x: NDArray, mu: float) -> _Trial | None:
    """The step solved with μ and the cost after it; None when the system cannot be solved."""
    try:
        dx = normal.step(mu)
    except (np.linalg.LinAlgError, ValueError):  # not positive definite, or not finite
        return None
    x_try = problem.apply(x, dx)
    point = problem.linearise(x_try)
    with np.errstate(over="ignore", invalid="ignore"):  # a wild step: cost = inf
        cost = problem.trial_cost(point, normal)
    finite = math.isfinite(cost) and bool(np.all(np.isfinite(x_try)))
    return _Trial(x_try, point, dx, cost, mu, finite)


def _damped_step(problem: Problem[PointT, NormalT], normal: NormalT, x: NDArray, mu: float) -> _Trial | _Stop:
    """The first step with μ, 10μ, 100μ, … that does not increase the cost; or why there is none."""
    while True:
        found = _trial(problem, normal, x, mu)
        if found is not None and found.finite and found.cost <= normal.cost:
            return found
        mu *= 10.0
        if mu > MU_MAX:
            predicted = normal.predicted_decrease()
            if predicted <= PREDICTED_DECREASE * normal.cost:
                return _Stop("converged", "no further decrease of the cost is possible")
            return _Stop(
                "diverged",
                f"no damped step reduces the cost although the linear model predicts "
                f"a decrease of {predicted:.3g}; check the Jacobians",
            )


def _plain_step(
    problem: Problem[PointT, NormalT], normal: NormalT, x: NDArray, cost0: float
) -> _Trial | _Stop:
    """The undamped step; diverged when it is not finite or the cost grew without bound."""
    found = _trial(problem, normal, x, 0.0)
    if found is None or not found.finite or found.cost > DIVERGED_GROWTH * max(cost0, 1e-300):
        return _Stop("diverged", "the cost grew without bound (plain Gauss–Newton)")
    return found


def conclusion(
    run: Run,
    rank_defect: int,
    undetermined: tuple[str, ...],
    sigma0: float,
    redundancy: int,
    condition: float | None = None,
) -> tuple[Status, str]:
    """The status and message of an adjustment from its run and the rank analysis at its solution.

    Parameters
    ----------
    run : Run
    rank_defect : int
        d = u − r.
    undetermined : tuple of str
        Names of the undetermined parameters.
    sigma0 : float
    redundancy : int
    condition : float, optional
        Condition of the column-scaled normal matrix, quoted in the message when given.

    Returns
    -------
    status : {"converged", "max_iterations", "rank_defect", "diverged"}
    message : str
    """
    if run.status == "diverged":
        return "diverged", f"diverged after {run.iterations} iterations: {run.note}"
    if rank_defect > 0:
        return "rank_defect", (
            f"rank defect {rank_defect}: the observations do not determine "
            f"{', '.join(undetermined) or 'some parameter combination'} "
            f"(only combinations of them); add observations or constraints"
        )
    if run.status == "max_iterations":
        return "max_iterations", (
            f"not converged after {run.iterations} iterations (last |Δx| = {run.step_norm:.3g})"
        )
    quality = f"redundancy {redundancy}" + ("" if condition is None else f", condition {condition:.3g}")
    message = f"converged after {run.iterations} iterations: σ̂0 = {sigma0:.4g} ({quality})"
    return "converged", message + (f"; {run.note}" if run.note else "")
