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
weak, of every sequence-variable DOF — and takes damped Gauss–Newton steps (B.12). The covariance
of v gives σ of every DOF at every frame, σ²_x = M_t·K_v·M_tᵀ (the correct form of 8.15, with the
phase's own uncertainty included).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.estimation.arrow import ArrowSystem, band_inverse_blocks
from gaitfit.estimation.normal import NormalBlock, jackknife_sd
from gaitfit.motion.layout import SequenceLayout

__all__ = ["CameraJackknife", "SequenceResult", "camera_jackknife", "sequence_adjust"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SequenceResult:
    """Outcome of :func:`sequence_adjust`.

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
    sigma0 : float
        σ̂0 = sqrt(Σw·e² / redundancy) over observations and conditions.
    redundancy, n_observations : int
    iterations : int
    status : {"converged", "max_iterations", "rank_defect"}
    undetermined : tuple of str
        Unknowns with a component in the null space (named as in :attr:`SequenceLayout.names`).
    cost : float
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
    sigma0: float
    redundancy: int
    n_observations: int
    iterations: int
    status: str
    undetermined: tuple[str, ...]
    cost: float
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
    and memory grow linearly with the number of frames.
    """
    v = np.array(v0, dtype=float)
    if v.shape != (layout.u,):
        raise InputError(f"v0 must have shape ({layout.u},), got {v.shape}")
    tol = np.broadcast_to(np.asarray(tol_x, dtype=float), (layout.n_dof,))
    conditions = (phase_sd, variable_sd, aperiodic_sd)
    prior = _shared_prior(layout, shared_prior)
    tol_p = np.broadcast_to(np.asarray(tol_shared, dtype=float), (layout.n_shared,))
    frames = list(evaluate(layout.frame_states(v)) if frames0 is None else frames0)
    if len(frames) != layout.n_frames:
        raise InputError(f"evaluate returned {len(frames)} frames, expected {layout.n_frames}")
    mu = mu0
    status = "max_iterations"
    iterations = 0
    system, cost, wss, rows = _system(layout, v, frames, conditions, prior)
    while iterations < max_iterations:
        iterations += 1
        accepted = False
        while mu <= 1e12:
            try:
                dv = _to_v(layout, *system.solve(mu))
            except (np.linalg.LinAlgError, ValueError):  # not positive definite, or not finite
                mu *= 10.0
                continue
            v_try = v + dv
            frames_try = list(evaluate(layout.frame_states(v_try)))
            sys_t, cost_t, wss_t, rows_t = _system(layout, v_try, frames_try, conditions, prior)
            if math.isfinite(cost_t) and cost_t <= cost:
                accepted = True
                mu = max(mu / 10.0, 1e-12)
                break
            mu *= 10.0
        if not accepted:
            status = "converged"  # no damped step lowers the cost: a minimum
            break
        dx = np.abs(layout.states(v_try) - layout.states(v))
        dth = np.abs(layout.theta(v_try) - layout.theta(v))
        dp = np.abs(layout.shared_values(v_try) - layout.shared_values(v))
        v, frames = v_try, frames_try
        system, cost, wss, rows = sys_t, cost_t, wss_t, rows_t
        log.debug(
            "sequence step %d: cost %.6g, largest change beyond tol_x %.3g",
            iterations,
            cost,
            np.max(dx - tol),
        )
        if np.all(dx <= tol) and np.all(dth <= tol_theta) and np.all(dp <= tol_p):
            status = "converged"
            break
    return _analyse(layout, v, system, cost, wss, rows, frames, iterations, status, rank_tol)


def _analyse(
    layout: SequenceLayout, v: NDArray, system: ArrowSystem, cost: float, wss: float, rows: int,
    frames: list, iterations: int, status: str, rank_tol: float,
) -> SequenceResult:  # fmt: skip
    """Rank, σ̂0 and the covariance of every frame's state at the solution (undamped)."""
    F, L = layout.n_frames, layout.frame_size
    As, Bs, Dbs, sg, sl = system.scaled(0.0)
    try:
        c = sla.cholesky_banded(Dbs, lower=True) if sl.size else np.zeros((1, 0))
    except np.linalg.LinAlgError:  # a frame's unknowns are exactly undetermined: regularise to find them
        reg = Dbs.copy()
        reg[0] += 0.01 * rank_tol
        c = sla.cholesky_banded(reg, lower=True)
    names = layout.names
    loc = layout.local_index().reshape(-1)
    small_local = (c[0] ** 2 <= rank_tol) & ~system.dummy
    W = sla.cho_solve_banded((c, True), Bs.T) if sl.size else np.zeros((0, sg.size))
    S = As - Bs @ W
    S = 0.5 * (S + S.T)
    w, V = np.linalg.eigh(S)
    keep = w > rank_tol * max(float(w[-1]) if w.size else 0.0, 1e-300)
    Qgg = (V[:, keep] / w[keep]) @ V[:, keep].T
    null_g = V[:, ~keep]
    gi = layout.global_index()
    undetermined = [names[gi[j]] for j in np.flatnonzero(np.sqrt(np.sum(null_g**2, axis=1)) > 0.1)]
    undetermined += [names[loc[j]] for j in np.flatnonzero(small_local)]
    if undetermined:
        status = "rank_defect"
        log.warning("sequence adjustment: rank defect, undetermined %s", ", ".join(undetermined[:10]))
    rank = int(keep.sum()) + int((~system.dummy).sum() - small_local.sum())
    redundancy = rows - rank
    sigma0 = math.sqrt(wss / redundancy) if redundancy > 0 else math.nan
    s2 = (sigma0 if math.isfinite(sigma0) else 1.0) ** 2
    # covariance blocks (scaled), then unscaled: Q_gg, Q_lg = −W·Q_gg, Q_ll,tt = (D⁻¹)_tt + W_t·Q_gg·W_tᵀ
    Zb = band_inverse_blocks(c, L) if L else np.zeros((F, 0, 0))
    Wt = W.reshape(F, L, sg.size)
    Qlg = -(Wt @ Qgg)  # (F, L, g)
    Qll = Zb - Qlg @ Wt.transpose(0, 2, 1)
    slt = sl.reshape(F, L)
    Qgg_u = Qgg / np.outer(sg, sg)
    Qlg_u = Qlg / (slt[:, :, None] * sg[None, None, :])
    Qll_u = Qll / (slt[:, :, None] * slt[:, None, :])
    Mg, Ml = layout.maps(v)
    var = (
        ((Mg @ Qgg_u) * Mg).sum(axis=-1)
        + 2.0 * ((Mg @ Qlg_u.transpose(0, 2, 1)) * Ml).sum(axis=-1)
        + ((Ml @ Qll_u) * Ml).sum(axis=-1)
    )
    sd = np.sqrt(np.maximum(var[:, : layout.n_dof] * s2, 0.0))
    ns = layout.n_shared
    shared_sd = np.sqrt(np.maximum(np.diag(Qgg_u)[sg.size - ns :] * s2, 0.0)) if ns else np.zeros(0)
    bad_frames = sorted({int(j) // L for j in np.flatnonzero(small_local)})
    sd[bad_frames] = np.nan
    if null_g.shape[1]:
        # an undetermined direction of the coefficients (or T) reaches the frames' own unknowns
        # through −D⁻¹Bᵀ: no σ for a DOF whose state moves along it
        g_null = null_g / sg[:, None]
        l_null = (-(W @ null_g) / sl[:, None]).reshape(F, L, -1)
        moves = np.abs(Mg @ g_null[None] + Ml @ l_null)  # (F, n_state, d)
        scale = np.max(moves) if moves.size else 0.0
        moving = np.any(moves > 1e-6 * scale, axis=-1)
        sd[moving[:, : layout.n_dof]] = np.nan
        shared_sd[np.any(moving[:, layout.n_dof :], axis=0)] = np.nan
    theta_sd = np.zeros(F)
    period_sd = math.nan
    if layout.timing == "phase":
        theta_sd = np.sqrt(np.maximum(Qll_u[:, -1, -1] * s2, 0.0))
        theta_sd[layout.fixed_frame] = 0.0
        # T = 1/slope of the regression line of θ on t: σ by propagation through the slope
        t_s = np.arange(F) / layout.fps
        gvec = np.zeros((F, L))
        gvec[:, -1] = (t_s - t_s.mean()) / np.sum((t_s - t_s.mean()) ** 2)
        h = gvec.reshape(-1) / sl
        h[system.dummy] = 0.0
        Wh = W.T @ h
        slope_var = float(h @ sla.cho_solve_banded((c, True), h) + Wh @ Qgg @ Wh) * s2  # never L = 0 here
        period_s = layout.period_s(v)
        period_sd = period_s**2 * math.sqrt(max(slope_var, 0.0))
    elif layout.timing == "period":
        period_s = float(v[layout._period_col])
        period_sd = math.sqrt(max(float(Qgg_u[layout.n_coef, layout.n_coef]) * s2, 0.0))
        theta_sd = np.abs((np.arange(F) - layout.fixed_frame) / (layout.fps * period_s**2)) * period_sd
    else:
        period_s = layout.period_s(v)
    return SequenceResult(
        v=v, x=layout.states(v), sd=sd, theta=layout.theta(v), theta_sd=theta_sd, period_s=period_s,
        period_sd=period_sd, coefficients=layout.coefficients(v), sigma0=sigma0, redundancy=int(redundancy),
        n_observations=int(rows), iterations=iterations, status=status, undetermined=tuple(undetermined),
        cost=float(cost), frame_blocks=frames, shared=layout.shared_values(v), shared_sd=shared_sd,
    )  # fmt: skip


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
