"""The motion-model stage of ``gaitfit analyze --motion-model fourier`` (Calow 2005, ch. 8).

From the per-frame fits: a full search over the period (fig. 8.6) on the flexion angles, the number
of harmonics by BIC (fig. 8.7), θ_t = t/T (8.23) and the Fourier coefficients of the cyclic DOFs by
linear least squares (8.8) as starting values; then rounds of correspondence search at every
frame's model state x_t = x(v) and a sequence adjustment of all frames together (8.14) with a gait
phase per frame (8.25–8.30). The image work is done by the caller's ``search`` and ``normals``
(in worker processes), so this module only wires the motion model to them.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, landmark_positions
from gaitfit.errors import MeasurementError
from gaitfit.estimation.normal import NormalBlock
from gaitfit.estimation.robust import median
from gaitfit.motion import SequenceLayout, SequenceResult, basis, choose_harmonics, fit_series, period_search
from gaitfit.motion.sequence import camera_jackknife, sequence_adjust
from gaitfit.pipeline.options import CYCLIC, SYMMETRIC_PAIRS, MotionModelOptions

__all__ = [
    "CYCLIC",
    "MotionModelOptions",
    "fit_motion_model",
    "heel_strike_phase",
    "initial_motion",
    "search_range",
    "stride_period",
]

log = logging.getLogger(__name__)

#: Share of the state values that may still move (by < 3 bounds) when the rounds count as converged.
FLIP_FRACTION = 0.01
#: A frame's edges are searched again once its state moved by more than this share of its bound.
RESEARCH = 0.5
#: A per-frame fit further than this many robust σ from the periodic motion is not a starting value.
OUTLIER_SD = 6.0
#: Series of the period search: the large, clean flexion curves.
PERIOD_SERIES = ("hip_flex_l", "knee_flex_l", "hip_flex_r", "knee_flex_r")


def _fill(x: NDArray) -> NDArray:
    """Per-frame values with nan frames interpolated linearly (held constant beyond the ends)."""
    out = x.copy()
    t = np.arange(x.shape[0])
    for j in range(x.shape[1]):
        ok = np.isfinite(x[:, j])
        out[:, j] = np.interp(t, t[ok], x[ok, j])
    return out


def search_range(n_frames: int, fps: float, options: MotionModelOptions) -> tuple[float, float]:
    """The stride periods the search may find (s): ``options.period_range_s`` up to the trial's length.

    Raises
    ------
    MeasurementError
        The trial is shorter than the shortest stride searched.
    """
    lo, hi = options.period_range_s
    hi = min(hi, n_frames / fps)  # a period longer than the trial cannot be found
    if hi <= lo + 0.02:
        raise MeasurementError(
            f"motion model: the trial lasts {n_frames / fps:.2f} s, shorter than the shortest stride "
            f"searched ({lo:.2f} s); use --motion-model none"
        )
    return lo, hi


def stride_period(
    x: NDArray, fps: float, dof_names: Sequence[str], options: MotionModelOptions
) -> tuple[float, NDArray, NDArray]:
    """The stride period (s) of per-frame states x (F, n_dof) by the full search of fig. 8.6.

    Searched on the flexion curves (``PERIOD_SERIES`` that are cyclic; else all cyclic DOFs) over
    :func:`search_range` in steps of 10 ms. Returns the period, the periods searched and their cost.

    Raises
    ------
    MeasurementError
        Fewer than 8 fitted frames, the trial shorter than a stride, or no minimum of the cost
        inside the range.
    """
    names = tuple(dof_names)
    F = x.shape[0]
    lo, hi = search_range(F, fps, options)
    ok = np.all(np.isfinite(x), axis=1)
    if ok.sum() < 8:
        raise MeasurementError(
            f"motion model: only {int(ok.sum())} frames could be fitted one by one to start it "
            "(8 or more needed); use --motion-model none"
        )
    series = [names.index(n) for n in PERIOD_SERIES if n in names and n in options.cyclic]
    if not series:
        series = [names.index(n) for n in options.cyclic]
    periods = np.arange(lo, hi + 1e-9, 0.01)
    if periods.size < 3:
        periods = np.linspace(lo, hi, 3)
    stride_s, cost = period_search(np.arange(F) / fps, x[:, series], 2, periods)
    i_best = int(np.argmin(cost))
    if i_best in (0, periods.size - 1):
        raise MeasurementError(
            f"motion model: the period search over {lo:.2f}–{hi:.2f} s has its least cost at the "
            f"{'shortest' if i_best == 0 else 'longest'} period, no minimum inside"
            + (" (the trial may be shorter than a stride)" if i_best else "")
            + "; use --motion-model none"
        )
    return stride_s, periods, cost


def initial_motion(
    x: NDArray,
    fps: float,
    dof_names: Sequence[str],
    options: MotionModelOptions,
    shared: Sequence[tuple[str, float]] = (),
    dof_kinds: Sequence[str] | None = None,
) -> tuple[SequenceLayout, NDArray, dict[str, Any]]:
    """Starting values of the motion model from per-frame states x (F, n_dof), nan where not fitted.

    ``shared`` (name, starting value) are parameters common to all frames (segment lengths) that
    become global unknowns (:attr:`SequenceLayout.shared`). With ``dof_kinds`` (``rotation`` or
    ``translation`` per DOF) the frames whose fits are gross outliers of the periodic motion
    (:func:`outlier_frames`, σ at least the aperiodic part's) are started from the periodic model
    instead (their coefficients' share left out, aperiodic correction 0, sequence-variable DOFs
    interpolated). Returns the layout, v0 and a summary (period search, K, BIC, the outlier frames)
    for ``fit.json``.

    Raises
    ------
    MeasurementError
        Too few fitted frames, or the trial is shorter than one stride of the period found.
    """
    names = tuple(dof_names)
    F = x.shape[0]
    t = np.arange(F) / fps
    stride_s, periods, _ = stride_period(x, fps, names, options)
    T = stride_s * options.period_multiple
    if T > F / fps:
        raise MeasurementError(
            f"motion model: a series over {options.period_multiple} strides needs {T:.2f} s of walking, "
            f"the trial lasts {F / fps:.2f} s; use a smaller --period-multiple"
        )
    theta0 = t / T
    cyc = [names.index(c) for c in options.cyclic]
    if options.harmonics is None:
        K, bic = choose_harmonics(theta0, x[:, cyc], options.max_harmonics * options.period_multiple)
        K = max(K, 2 * options.period_multiple)
    else:
        K, bic = options.harmonics * options.period_multiple, None
    outliers = np.zeros(0, int)
    if dof_kinds is not None:
        # a per-frame fit caught in a local minimum (a swinging leg pulled onto the standing one)
        # would bias the coefficients and, as its aperiodic correction, hold the sequence there
        r_sd, t_sd = options.aperiodic_sd or (float(np.radians(2.0)), 0.01)
        floor = np.array([r_sd if dof_kinds[i] == "rotation" else t_sd for i in cyc])
        outliers = outlier_frames(theta0, x[:, cyc], K, floor)
        if outliers.size:
            log.info(
                "motion model: the per-frame fits of frames %s are more than %g robust σ off the "
                "periodic motion; those frames start from the periodic model",
                outliers.tolist(), OUTLIER_SD,
            )  # fmt: skip
            x = x.copy()
            x[outliers] = np.nan
    sym = SYMMETRIC_PAIRS if options.symmetric else ()
    layout = SequenceLayout(
        names, options.cyclic, K, theta0, timing=options.timing, fps=fps, symmetric=sym,
        aperiodic=options.aperiodic_sd is not None, shared=tuple(nm for nm, _ in shared),
    )  # fmt: skip
    blocks = layout.blocks
    C = np.zeros((len(blocks), layout.n_basis))
    for b, d in enumerate(blocks):
        pair = next((p for p in sym if p[0] == d), None)
        if pair is None:
            C[b] = fit_series(theta0, x[:, names.index(d)], K).coefficients[0]
        else:  # both sides at their phase: right(θ) = left(θ + ½)
            th = np.concatenate([theta0, theta0 + 0.5])
            xs = np.concatenate([x[:, names.index(pair[0])], x[:, names.index(pair[1])]])
            C[b] = fit_series(th, xs, K).coefficients[0]
    variable = _fill(x[:, layout.variable_index])
    timing: Any = {"phase": theta0, "period": T, "fixed": None}[options.timing]
    corrections = None
    p0 = np.array([float(val) for _, val in shared]) if shared else None
    if layout.aperiodic:  # what the periodic part leaves of the per-frame fits
        periodic = layout.states(layout.pack(C, variable, timing, shared=p0))[:, layout.cyclic_index]
        corrections = np.nan_to_num(x[:, layout.cyclic_index] - periodic, nan=0.0)
    v0 = layout.pack(C, variable, timing, corrections, p0)
    summary = {
        "stride_period_search_s": {"best": stride_s, "grid": [float(periods[0]), float(periods[-1]), 0.01]},
        "harmonics": K,
        "start_outliers": outliers.tolist(),
        "harmonics_bic": None if bic is None else [float(b) if math.isfinite(b) else None for b in bic],
    }
    return layout, v0, summary


def outlier_frames(theta: NDArray, x: NDArray, K: int, floor: NDArray, max_rounds: int = 10) -> NDArray:
    """Frames whose per-frame values lie far off the periodic motion: a robust Fourier fit (8.8).

    Per series, the Fourier series of K harmonics is fitted to the frames kept, the residuals'
    robust σ is taken (1.4826 MAD, at least ``floor``), frames beyond ``OUTLIER_SD`` of it are
    left out and the fit is repeated until the set no longer changes. A frame is an outlier if any
    of its series is.

    Parameters
    ----------
    theta : ndarray, shape (F,)
        Gait phase of every frame (cycles).
    x : ndarray, shape (F, n)
        Per-frame values of n cyclic series; nan where a frame was not fitted (never an outlier).
    K : int
        Harmonics.
    floor : ndarray, shape (n,)
        Smallest σ of each series (its units): variation below this is not an outlier's.

    Returns
    -------
    ndarray of int
        The outlier frames, increasing.
    """
    F, n = x.shape
    fitted = np.all(np.isfinite(x), axis=1)
    out = np.zeros(F, bool)
    B = basis(theta, K)
    for j in range(n):
        keep = fitted.copy()
        for _ in range(max_rounds):
            if keep.sum() < 2 * K + 2:  # too few left to tell: no verdict on this series
                keep = fitted
                break
            r = x[:, j] - B @ fit_series(theta[keep], x[keep, j], K).coefficients[0]
            s = max(1.4826 * median(np.abs(r[keep])), float(floor[j]))
            new = fitted & (np.abs(r) <= OUTLIER_SD * s)
            if np.array_equal(new, keep):
                break
            keep = new
        out |= fitted & ~keep
    return np.flatnonzero(out)


def _variable_sd(layout: SequenceLayout, kinds: Sequence[str], options: MotionModelOptions) -> NDArray | None:
    if options.variable_sd is None:
        return None
    trans, rot = options.variable_sd
    return np.array([rot if kinds[i] == "rotation" else trans for i in layout.variable_index])


def fit_motion_model(
    layout: SequenceLayout,
    v0: NDArray,
    dof_kinds: Sequence[str],
    search: Callable[[NDArray, list[int]], dict[int, tuple[Any, NormalBlock | None]]],
    normals: Callable[[NDArray, list[Any]], list[NormalBlock | None]],
    options: MotionModelOptions,
    *,
    tol_rad: float = 3e-3,
    tol_m: float = 1e-3,
    sd_scale: float = 1.0,
    progress: Callable[[int], None] | None = None,
    shared_prior: tuple[NDArray, NDArray] | None = None,
) -> tuple[SequenceResult, dict[str, Any]]:
    """Rounds of correspondence search and sequence adjustment until the states settle.

    Parameters
    ----------
    layout, v0
        From :func:`initial_motion`.
    dof_kinds : sequence of {"rotation", "translation"}
    search : callable
        ``search(X (F, n_state), frames) -> {frame: (correspondences, normal equations at X)}``: the
        edge search at the states of the given frames (it also fixes each frame's robust scale).
        After the first round only the frames whose state moved by more than half its bound since
        their last search are searched again; the others keep their correspondences.
    normals : callable
        ``normals(X, correspondences) -> [NormalBlock | None]`` per frame.
    options : MotionModelOptions
    tol_rad, tol_m : float
        Rounds end when no state changes by more than these …
    sd_scale : float
        … or ``options.converge_sd`` σ̂, the adjustment's σ̂ times this (the serial-correlation
        inflation of the residuals, :func:`gaitfit.fit.contour_rows.serial_variance_factor`); the
        shared parameters (lengths, metres) by no more than ``tol_m`` or that many σ̂ either.
    shared_prior : (ndarray, ndarray), optional
        Values and σ of the priors of the layout's shared parameters (:func:`sequence_adjust`).

    Returns
    -------
    result : SequenceResult
        The last adjustment.
    info : dict
        Rounds, iterations, converged; ``jackknife``: the :class:`CameraJackknife` of the last
        adjustment (None with fewer than three cameras).
    """
    rot = np.array([k == "rotation" for k in dof_kinds])
    tol = np.where(rot, tol_rad, tol_m)
    var_sd = _variable_sd(layout, dof_kinds, options)
    ap_sd = None
    if options.aperiodic_sd is not None:
        r_sd, t_sd = options.aperiodic_sd
        ap_sd = np.array([r_sd if dof_kinds[i] == "rotation" else t_sd for i in layout.cyclic_index])
    v = np.asarray(v0, dtype=float)
    result: SequenceResult | None = None
    converged = False
    iterations = 0
    rounds = 0
    F = layout.n_frames
    corr: list[Any] = [None] * F
    searched = np.full((F, layout.n_dof), np.nan)
    bound = np.full((F, layout.n_dof), np.inf)
    p_searched = layout.shared_values(v)
    for rounds in range(1, options.max_rounds + 1):
        X = layout.states(v)
        moved = np.abs(X - searched) / bound
        todo = [t for t in range(F) if not np.all(moved[t] <= RESEARCH)]  # nan (never searched) too
        if np.any(np.abs(layout.shared_values(v) - p_searched) > tol_m):
            todo = list(range(F))  # the lengths moved: every frame's contours did
        found = search(layout.frame_states(v), todo)
        if len(todo) == F:
            p_searched = layout.shared_values(v)
        for t, (c, _) in found.items():
            corr[t] = c
            searched[t] = X[t]
        at_x = [found[t][1] for t in range(F)] if len(todo) == F else None

        def evaluate(Z: NDArray, corr: list[Any] = corr) -> list[NormalBlock | None]:
            return normals(Z, corr)

        result = sequence_adjust(
            layout, v, evaluate, phase_sd=options.phase_sd, variable_sd=var_sd, aperiodic_sd=ap_sd,
            max_iterations=options.max_iterations, tol_x=0.1 * tol, frames0=at_x,
            shared_prior=shared_prior, tol_shared=0.1 * tol_m,
        )  # fmt: skip
        iterations += result.iterations
        step = np.abs(result.x - X)
        p_step = np.abs(result.shared - layout.shared_values(v))
        v = result.v
        if progress is not None:
            progress(rounds)
        sd = np.nan_to_num(result.sd, nan=0.0) * sd_scale
        bound = np.maximum(tol, options.converge_sd * sd)
        ratio = step / bound
        worst = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        log.info(
            "motion model round %d: %d frames searched, %d steps, largest change %.3g of its bound "
            "(%s at frame %d), σ̂0 %.3g; %d values beyond",
            rounds, len(todo), result.iterations, float(ratio[worst]), layout.dof_names[worst[1]], worst[0],
            result.sigma0, int(np.sum(ratio > 1)),
        )  # fmt: skip
        # converged: nothing moved beyond its bound, or only a few values (≤ 1 %) by less than
        # three bounds — single frames whose edges flip between rounds (long trials always have some)
        p_ok = np.all(
            p_step <= np.maximum(tol_m, options.converge_sd * sd_scale * np.nan_to_num(result.shared_sd))
        )
        if not p_ok:
            log.info("motion model round %d: lengths moved by %s mm", rounds, np.round(1000 * p_step, 2))
        if p_ok and (
            np.all(ratio <= 1.0) or (np.mean(ratio > 1.0) <= FLIP_FRACTION and float(ratio[worst]) <= 3.0)
        ):
            converged = True
            break
    assert result is not None
    jackknife = camera_jackknife(layout, result, phase_sd=options.phase_sd, variable_sd=var_sd,
                                 aperiodic_sd=ap_sd, shared_prior=shared_prior)  # fmt: skip
    info = {"rounds": rounds, "iterations": iterations, "converged": converged, "jackknife": jackknife}
    return result, info


def heel_strike_phase(
    model: BodyModel,
    lengths: NDArray,
    layout: SequenceLayout,
    v: NDArray,
    side: str = "r",
    samples: int = 400,
) -> float:
    """The phase θ* of a heel strike on the periodic part of the motion model (cycles, in [0, 1)).

    The heel strikes about where it is furthest ahead of the pelvis (Zeni, Richards & Higginson
    2008, *Gait & Posture* 27: the heel's anterior-most position relative to the sacrum; on the
    synthetic trials' truth this comes about one frame at 25 Hz, 0.04 cycles, before contact).
    The model is evaluated over one cycle with the sequence-variable DOFs at their means and the
    heading 0, and θ* is the maximum of the heel's forward coordinate, refined by a parabola.
    With a period of several strides (8.22) the largest of their maxima is returned (any right heel
    strike will do as the origin).
    """
    th = np.arange(samples) / samples
    C = layout.coefficients(v)
    X = np.tile(layout.states(v).mean(axis=0), (samples, 1))
    for i, d in zip(layout.cyclic_index, layout.cyclic, strict=True):
        blk, shift = layout.block_of(d)
        X[:, i] = basis(th + shift, layout.K) @ C[blk]
    names = layout.dof_names
    for dof in ("pelvis_tx", "pelvis_ty", "pelvis_rz"):
        if dof in names:
            X[:, names.index(dof)] = 0.0
    forward = landmark_positions(model, X, lengths, (f"heel_{side}",))[:, 0, 0]
    i = int(np.argmax(forward))
    c0, c1, c2 = forward[i - 1], forward[i], forward[(i + 1) % samples]
    den = c0 - 2.0 * c1 + c2
    frac = 0.5 * (c0 - c2) / den if den < 0 else 0.0
    return float(((i + frac) / samples) % 1.0)
