"""Adjustment of a whole sequence with the Fourier motion model (Calow 2005, ch. 8.1–8.3).

The unknowns v and their structure are a :class:`~gaitfit.motion.layout.SequenceLayout`: Fourier
coefficients of the cyclic DOFs, per-frame values of the sequence-variable ones, the timing (θ per
frame or a period) and optional parameters shared by all frames.

Frame t's state is x_t = x(v) with the small Jacobian M_t = ∂x_t/∂v[cols_t] (the product
[A_t·B_t] of (8.14) is A_t·M_t, with ∂x/∂θ analytic, the exact form of 8.27; with shared
parameters the frame's state is (x_t, p) and M_t maps p one to one). The caller's
``evaluate`` linearises its observations of every frame at (x_t, p) and returns their normal
equations (:func:`gaitfit.estimation.normal.normal_block`); :func:`sequence_adjust` adds
Σ_t M_tᵀN_tM_t, the conditions — the weighted second difference of θ (8.28–8.30) and, optional and
weak, of every sequence-variable DOF — and takes damped Gauss–Newton steps (B.12) on the one engine
of every adjustment (:func:`gaitfit.estimation.engine.gauss_newton`: damping schedule, convergence,
status and message as for :func:`~gaitfit.estimation.adjust`), solved in the arrowhead structure of
:mod:`gaitfit.estimation.arrow`. Its step tolerance: no frame's state, θ_t or shared parameter
moves by more than its own tolerance. The covariance of v gives σ of every DOF at every frame,
σ²_x = M_t·K_v·M_tᵀ (the correct form of 8.15, with the phase's own uncertainty included).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.estimation.arrow import ArrowCovariance, ArrowNormal, ArrowSystem
from gaitfit.estimation.engine import EstimationResult, Run, conclusion, gauss_newton, undetermined_mask
from gaitfit.estimation.normal import NormalBlock, jackknife_sd
from gaitfit.motion.layout import SequenceLayout

__all__ = ["CameraJackknife", "SequenceResult", "camera_jackknife", "sequence_adjust"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SequenceResult(EstimationResult):
    """Outcome of :func:`sequence_adjust`.

    The fields of :class:`~gaitfit.estimation.engine.EstimationResult` — status, message, σ̂0 =
    sqrt(Σw·e² / redundancy) over observations and conditions, redundancy, n_observations,
    n_unknowns (u), rank, rank_defect, undetermined (unknowns with a component in the null space,
    named as in :attr:`SequenceLayout.names`), iterations, cost — and:

    Attributes
    ----------
    v : ndarray, shape (u,)
        The unknowns.
    x, sd : ndarray, shape (F, n_dof)
        State and σ̂ of every DOF at every frame (σ²_x = M_t·K_v·M_tᵀ).
    theta, theta_sd : ndarray, shape (F,)
        Gait phase (cycles) and its σ̂ (0 for the fixed frame).
    period_s, period_sd : float
        The period (s) — the unknown T or the mean slope of θ — and its σ̂.
    coefficients : ndarray, shape (blocks, 2K+1)
    frame_blocks : list of NormalBlock or None
        The last linearisation of every frame.
    shared, shared_sd : ndarray, shape (n_shared,)
        The shared parameters (:attr:`SequenceLayout.shared`) and their σ̂ (nan if undetermined).
    """

    v: NDArray
    x: NDArray
    sd: NDArray
    theta: NDArray
    theta_sd: NDArray
    period_s: float
    period_sd: float
    coefficients: NDArray
    frame_blocks: list
    shared: NDArray = field(default_factory=lambda: np.zeros(0))
    shared_sd: NDArray = field(default_factory=lambda: np.zeros(0))


SharedPrior = tuple[NDArray, NDArray] | None


def _shared_prior(layout: SequenceLayout, prior: tuple[ArrayLike, ArrayLike] | None) -> SharedPrior:
    """The prior (values, σ) of the shared parameters, checked; None without any."""
    if prior is None or layout.n_shared == 0:
        return None
    mean = np.asarray(prior[0], dtype=float).reshape(-1)
    sd = np.broadcast_to(np.asarray(prior[1], dtype=float), mean.shape)
    if mean.shape != (layout.n_shared,) or not np.all(np.isfinite(mean)):
        raise InputError(f"shared_prior: expected {layout.n_shared} finite values, got {prior[0]!r}")
    if not np.all(sd > 0):
        raise InputError(f"shared_prior: every σ must be > 0, got {prior[1]!r}")
    return mean, np.array(sd)


def _system(
    layout: SequenceLayout,
    v: NDArray,
    frames: Sequence[NormalBlock | None],
    conditions: tuple[float | None, ArrayLike | None, ArrayLike | None],
    prior: SharedPrior = None,
) -> tuple[ArrowSystem, float, float, int]:
    """The structured normal equations at v: Σ_t M_tᵀN_tM_t plus the conditions; cost, Σwe², rows.

    ``prior`` (values, σ) adds the rows p = values of the shared parameters to the global block.
    """
    F, L, n = layout.n_frames, layout.frame_size, layout.n_state
    Mg, Ml = layout.maps(v)
    Nt = np.zeros((F, n, n))
    bt = np.zeros((F, n))
    cost = wss = 0.0
    rows = 0
    for t, nb in enumerate(frames):
        if nb is not None:
            Nt[t], bt[t] = nb.N, nb.b
            cost += nb.cost
            wss += nb.wss
            rows += nb.n_rows
    loc = layout.local_index()
    system = ArrowSystem.zeros(Mg.shape[2], F, L, (loc < 0).reshape(-1))
    NMl = Nt @ Ml
    MgT, MlT = Mg.transpose(0, 2, 1), Ml.transpose(0, 2, 1)
    system.add_frame_blocks(
        (MgT @ (Nt @ Mg)).sum(axis=0),
        MgT @ NMl,
        MlT @ NMl,
        (MgT @ bt[:, :, None]).sum(axis=0)[:, 0],
        (MlT @ bt[:, :, None])[:, :, 0],
    )
    fi, fj, sl, val, rhs, c_cost, c_rows = layout._condition_entries(v, *conditions)
    system.add_band(fi * L + sl, fj * L + sl, val)
    system.bl += rhs.reshape(-1)
    if prior is not None:
        g = Mg.shape[2]
        j = np.arange(g - layout.n_shared, g)
        w = 1.0 / prior[1] ** 2
        r = prior[0] - layout.shared_values(v)
        system.A[j, j] += w
        system.bg[j] += w * r
        c_cost += float(w @ r**2)
        c_rows += layout.n_shared
    system.finish()
    return system, cost + c_cost, wss + c_cost, rows + c_rows


def _to_v(layout: SequenceLayout, dg: NDArray, dl: NDArray) -> NDArray:
    dv = np.zeros(layout.u)
    dv[layout.global_index()] = dg
    loc = layout.local_index().reshape(-1)
    m = loc >= 0
    dv[loc[m]] = dl[m]
    return dv


@dataclass(frozen=True)
class _Point:
    """The sequence linearised at v: every frame's normal equations and the structured system."""

    frames: list
    system: ArrowSystem
    cost: float
    wss: float
    rows: int


class _SequenceProblem:
    """The frames and conditions of :func:`sequence_adjust` as a problem of the engine."""

    def __init__(
        self,
        layout: SequenceLayout,
        evaluate: Callable[[NDArray], Sequence[NormalBlock | None]],
        conditions: tuple[float | None, ArrayLike | None, ArrayLike | None],
        prior: SharedPrior,
        tolerances: tuple[NDArray, float, NDArray],
        rank_tol: float,
    ) -> None:
        self.layout, self.evaluate, self.conditions, self.prior = layout, evaluate, conditions, prior
        self.tol_x, self.tol_theta, self.tol_p = tolerances
        self.rank_tol = rank_tol

    def point(self, v: NDArray, frames: list) -> _Point:
        if len(frames) != self.layout.n_frames:
            raise InputError(f"evaluate returned {len(frames)} frames, expected {self.layout.n_frames}")
        return _Point(frames, *_system(self.layout, v, frames, self.conditions, self.prior))

    def linearise(self, v: NDArray) -> _Point:
        return self.point(v, list(self.evaluate(self.layout.frame_states(v))))

    def normal_equations(self, point: _Point) -> ArrowNormal:
        return ArrowNormal(point.system, point.cost, self.rank_tol, partial(_to_v, self.layout))

    def trial_cost(self, point: _Point, normal: ArrowNormal) -> float:
        return point.cost  # robust weights at a fixed scale: one cost function

    def apply(self, v: NDArray, dv: NDArray) -> NDArray:
        return v + dv

    def small_step(self, v: NDArray, dv: NDArray, v_new: NDArray) -> bool:
        """No frame's state, θ_t or shared parameter moved by more than its tolerance."""
        lay = self.layout
        dx = np.abs(lay.states(v_new) - lay.states(v))
        dth = np.abs(lay.theta(v_new) - lay.theta(v))
        dp = np.abs(lay.shared_values(v_new) - lay.shared_values(v))
        log.debug("sequence step: largest change beyond tol_x %.3g", np.max(dx - self.tol_x))
        return bool(np.all(dx <= self.tol_x) and np.all(dth <= self.tol_theta) and np.all(dp <= self.tol_p))

    def next_phase(self) -> bool:
        return False


def sequence_adjust(
    layout: SequenceLayout,
    v0: ArrayLike,
    evaluate: Callable[[NDArray], Sequence[NormalBlock | None]],
    *,
    phase_sd: float | None = 0.05,
    variable_sd: ArrayLike | None = None,
    aperiodic_sd: ArrayLike | None = None,
    max_iterations: int = 10,
    tol_x: ArrayLike = 1e-4,
    tol_theta: float = 1e-4,
    mu0: float = 1e-3,
    rank_tol: float = 1e-10,
    frames0: Sequence[NormalBlock | None] | None = None,
    shared_prior: tuple[ArrayLike, ArrayLike] | None = None,
    tol_shared: ArrayLike = 1e-4,
) -> SequenceResult:
    """Damped Gauss–Newton adjustment of all frames with the motion model (8.14, B.12).

    Parameters
    ----------
    layout : SequenceLayout
    v0 : array_like, shape (u,)
        Starting unknowns (:meth:`SequenceLayout.pack`).
    evaluate : callable
        ``evaluate(X (F, n_state)) -> [NormalBlock | None per frame]``: each frame's observations
        linearised at its state (x_t, p) (:meth:`SequenceLayout.frame_states`; None: no
        observations), normal equations over the n_state columns. It must be a fixed function of
        X while this runs (fixed correspondences and robust scale).
    phase_sd : float or None
        σ of θ's second difference (cycles/s², 8.28–8.30); None: no condition.
    variable_sd : array_like, optional
        σ of the second difference of each sequence-variable DOF (units/s²); None: none.
    aperiodic_sd : array_like, optional
        σ of the condition δ_t = 0 of each cyclic DOF's correction (its units); required with an
        aperiodic layout.
    max_iterations : int
    tol_x : array_like, shape (n_dof,) or scalar
        Converged when no state moves more than this in a step (units of each DOF) …
    tol_theta : float
        … and no θ_t more than this (cycles).
    mu0 : float
        Initial Marquardt damping (relative to the scaled normal matrix's unit diagonal).
    rank_tol : float
        Relative threshold of the rank test at the solution: a scaled Cholesky pivot² of a frame's
        unknown, or an eigenvalue of the Schur complement of the global ones, below it.
    frames0 : sequence of NormalBlock or None, optional
        ``evaluate(frame_states(v0))`` when the caller already has it.
    shared_prior : (array_like, array_like), optional
        Values and σ of a weak prior on each shared parameter (rows of the global block); without
        it the observations alone must determine them.
    tol_shared : array_like
        Converged only when no shared parameter moves more than this either (its units).

    Returns
    -------
    SequenceResult

    Notes
    -----
    The normal matrix is solved in its arrowhead structure (:mod:`gaitfit.estimation.arrow`): time
    and memory grow linearly with the number of frames. Damping, convergence and status are those
    of every adjustment (:mod:`gaitfit.estimation.engine`): "converged" also when no damped step
    lowers the cost and the Gauss–Newton step predicts a relative decrease ≤ 1e-6 ("diverged" when
    it predicts more); there is no relative cost tolerance (the tolerances above are the states').
    """
    v = np.array(v0, dtype=float)
    if v.shape != (layout.u,):
        raise InputError(f"v0 must have shape ({layout.u},), got {v.shape}")
    tolerances = (
        np.broadcast_to(np.asarray(tol_x, dtype=float), (layout.n_dof,)),
        tol_theta,
        np.broadcast_to(np.asarray(tol_shared, dtype=float), (layout.n_shared,)),
    )
    conditions = (phase_sd, variable_sd, aperiodic_sd)
    problem = _SequenceProblem(
        layout, evaluate, conditions, _shared_prior(layout, shared_prior), tolerances, rank_tol
    )
    point0 = None if frames0 is None else problem.point(v, list(frames0))
    # converged by the states' own tolerances: no relative cost tolerance (only an unchanged cost)
    run = gauss_newton(problem, v, max_iterations=max_iterations, mu0=mu0, tol_cost=0.0, point0=point0)
    return _analyse(layout, run, rank_tol)


def _analyse(layout: SequenceLayout, run: Run, rank_tol: float) -> SequenceResult:
    """Rank, σ̂0, the covariance of every frame's state at the solution (undamped) and the conclusion."""
    v, point = run.x, run.point
    F, L = layout.n_frames, layout.frame_size
    cov = point.system.covariance(rank_tol, F)
    names = layout.names
    gi, loc = layout.global_index(), layout.local_index().reshape(-1)
    undetermined = [names[gi[j]] for j in np.flatnonzero(undetermined_mask(cov.null_g))]
    undetermined += [names[loc[j]] for j in np.flatnonzero(cov.small_local)]
    rank_defect = layout.u - cov.rank
    if rank_defect:
        log.warning("sequence adjustment: rank defect, undetermined %s", ", ".join(undetermined[:10]))
    redundancy = point.rows - cov.rank
    sigma0 = math.sqrt(point.wss / redundancy) if redundancy > 0 else math.nan
    s2 = (sigma0 if math.isfinite(sigma0) else 1.0) ** 2
    Mg, Ml = layout.maps(v)
    var = (
        ((Mg @ cov.Qgg_u) * Mg).sum(axis=-1)
        + 2.0 * ((Mg @ cov.Qlg_u.transpose(0, 2, 1)) * Ml).sum(axis=-1)
        + ((Ml @ cov.Qll_u) * Ml).sum(axis=-1)
    )
    sd = np.sqrt(np.maximum(var[:, : layout.n_dof] * s2, 0.0))
    ns, g = layout.n_shared, cov.sg.size
    shared_sd = np.sqrt(np.maximum(np.diag(cov.Qgg_u)[g - ns :] * s2, 0.0)) if ns else np.zeros(0)
    sd[sorted({int(j) // L for j in np.flatnonzero(cov.small_local)})] = np.nan
    if cov.null_g.shape[1]:
        # an undetermined direction of the coefficients (or T): no σ for a DOF whose state moves along it
        g_null, l_null = cov.null_space()
        moves = np.abs(Mg @ g_null[None] + Ml @ l_null.reshape(F, L, -1))  # (F, n_state, d)
        scale = np.max(moves) if moves.size else 0.0
        moving = np.any(moves > 1e-6 * scale, axis=-1)
        sd[moving[:, : layout.n_dof]] = np.nan
        shared_sd[np.any(moving[:, layout.n_dof :], axis=0)] = np.nan
    theta_sd, period_s, period_sd = _timing_sd(layout, v, cov, s2)
    status, message = conclusion(run, rank_defect, tuple(undetermined), sigma0, redundancy)
    return SequenceResult(
        v=v, x=layout.states(v), sd=sd, theta=layout.theta(v), theta_sd=theta_sd, period_s=period_s,
        period_sd=period_sd, coefficients=layout.coefficients(v), sigma0=sigma0, redundancy=int(redundancy),
        n_observations=int(point.rows), n_unknowns=layout.u, rank=cov.rank, rank_defect=int(rank_defect),
        iterations=run.iterations, status=status, message=message, undetermined=tuple(undetermined),
        cost=float(point.cost), frame_blocks=point.frames, shared=layout.shared_values(v),
        shared_sd=shared_sd,
    )  # fmt: skip


def _timing_sd(
    layout: SequenceLayout, v: NDArray, cov: ArrowCovariance, s2: float
) -> tuple[NDArray, float, float]:
    """σ̂ of every frame's θ (cycles), the period (s) and its σ̂ (s), σ̂0² = s2."""
    F, L = layout.n_frames, layout.frame_size
    theta_sd = np.zeros(F)
    period_sd = math.nan
    if layout.timing == "phase":
        theta_sd = np.sqrt(np.maximum(cov.Qll_u[:, -1, -1] * s2, 0.0))
        theta_sd[layout._fixed] = 0.0
        # T = 1/slope of the regression line of θ on t: σ by propagation through the slope
        t_s = np.arange(F) / layout.fps
        gvec = np.zeros((F, L))
        gvec[:, -1] = (t_s - t_s.mean()) / np.sum((t_s - t_s.mean()) ** 2)
        slope_var = cov.local_variance(gvec.reshape(-1)) * s2  # never L = 0 here
        period_s = layout.period_s(v)
        period_sd = period_s**2 * math.sqrt(max(slope_var, 0.0))
    elif layout.timing == "period":
        period_s = float(v[layout._period_col])
        period_sd = math.sqrt(max(float(cov.Qgg_u[layout.n_coef, layout.n_coef]) * s2, 0.0))
        theta_sd = np.abs((np.arange(F) - layout._fixed) / (layout.fps * period_s**2)) * period_sd
    else:
        period_s = layout.period_s(v)
    return theta_sd, period_s, period_sd


@dataclass(frozen=True)
class CameraJackknife:
    """How much the solution moves when one camera is left out, camera by camera.

    Attributes
    ----------
    sd : ndarray, shape (F, n_dof)
        Jackknife σ of every DOF at every frame: sqrt((K−1)/K · Σ_k (x_(−k) − x̄)²).
    shared_sd : ndarray, shape (n_shared,)
        The same of the shared parameters.
    cameras : tuple of int
        The cameras (row groups) left out in turn.
    skipped : tuple of int
        Cameras without which the equations are singular (the others cannot do without them).
    deltas : dict of int to ndarray, shape (F, n_dof)
        x_(−k) − x of every camera k left out.
    """

    sd: NDArray
    shared_sd: NDArray
    cameras: tuple[int, ...]
    skipped: tuple[int, ...]
    deltas: dict[int, NDArray] = field(default_factory=dict)

    def with_shifts(self, shifts: dict[int, NDArray]) -> CameraJackknife:
        """The jackknife with ``shifts[k]`` (F, n_dof) added to camera k's solution; σ recomputed.

        E.g. what the segment lengths, estimated without camera k in the shape fit, do to the states.
        """
        D = {k: d + shifts.get(k, 0.0) for k, d in self.deltas.items()}
        sd = jackknife_sd(np.stack(list(D.values())))
        return CameraJackknife(sd, self.shared_sd, self.cameras, self.skipped, D)


def camera_jackknife(
    layout: SequenceLayout,
    result: SequenceResult,
    *,
    phase_sd: float | None = 0.05,
    variable_sd: ArrayLike | None = None,
    aperiodic_sd: ArrayLike | None = None,
    shared_prior: tuple[ArrayLike, ArrayLike] | None = None,
    mu: float = 1e-9,
) -> CameraJackknife | None:
    """The jackknife over cameras of a sequence adjustment (an estimate of its systematic error).

    Each camera's rows are left out in turn and the adjustment takes one Gauss–Newton step from the
    solution without them (the normal equations of every frame minus that camera's share,
    :meth:`NormalBlock.without`; the conditions and priors unchanged). Errors common to all frames
    that differ between views — a segment shape the cone does not fit, a shoe lost in one view's
    mask, a camera's calibration — move the solution when their camera goes: the scatter of the K
    solutions estimates them, where the σ̂ of the rows (which assume independent errors) cannot.

    Returns
    -------
    CameraJackknife or None
        None with fewer than three cameras (two solutions do not make a scatter).
    """
    frames = result.frame_blocks
    cameras = sorted({g for nb in frames if nb is not None for g in nb.groups})
    if len(cameras) < 3:
        return None
    conditions = (phase_sd, variable_sd, aperiodic_sd)
    prior = _shared_prior(layout, shared_prior)
    xs, ps, used, skipped = [], [], [], []
    for k in cameras:
        reduced = [None if nb is None else nb.without(k) for nb in frames]
        system = _system(layout, result.v, reduced, conditions, prior)[0]
        try:
            dv = _to_v(layout, *system.solve(mu))
        except (np.linalg.LinAlgError, ValueError):
            skipped.append(k)
            continue
        v = result.v + dv
        xs.append(layout.states(v))
        ps.append(layout.shared_values(v))
        used.append(k)
    if len(used) < 3:
        return None
    X, P = np.stack(xs)[:, :, : layout.n_dof], np.stack(ps)
    sd, shared_sd = jackknife_sd(X), jackknife_sd(P)
    x = result.x[:, : layout.n_dof]
    deltas = {k: X[i] - x for i, k in enumerate(used)}
    return CameraJackknife(sd, shared_sd, tuple(used), tuple(skipped), deltas)
