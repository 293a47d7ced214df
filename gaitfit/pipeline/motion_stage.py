"""The motion-model stage of ``gaitfit analyze``: windows of strides, worker passes, blending.

A trial longer than ``1.5 × window_strides`` strides (a treadmill recording) is processed in
overlapping time windows (ch. 8.2.2, fig. 8.11): each window has its own motion model (Fourier
coefficients, gait phase, period), started from the per-frame fits of its frames, and in the
overlap of two windows the frames are weighted down towards each window's edge, linearly, so the
results blend without a seam. Time and memory per frame do not grow with the trial's length.
Shorter trials are one window. The image work of every window runs in the worker pool
(:mod:`gaitfit.pipeline.workers`). Segment lengths named in ``estimate_lengths`` are global
unknowns of a single window's adjustment; with several windows they are held (a common set of
lengths over windows is not implemented).
"""

from __future__ import annotations

import logging
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel
from gaitfit.errors import InputError
from gaitfit.estimation.engine import EstimationResult
from gaitfit.estimation.normal import NormalBlock
from gaitfit.fit.contour_model import FittingModel
from gaitfit.pipeline.motion_fit import (
    MotionModelOptions,
    fit_motion_model,
    heel_strike_phase,
    initial_motion,
    stride_period,
)
from gaitfit.pipeline.workers import CHUNK, normal_chunk, run_chunks, search_chunk, serial_chunk

__all__ = ["MotionResult", "compare_per_frame", "run_motion_model", "windows"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MotionResult:
    """The motion model's result over the whole trial (blended over windows).

    Attributes
    ----------
    x, sd : ndarray, shape (F, n_dof)
        States and σ̂ (σ̂ before the serial-correlation inflation).
    phase : ndarray, shape (F,)
        Strides since a right heel strike.
    frame_blocks : list of NormalBlock or None
        Each frame's last normal equations (from the window that weighs it most).
    serial : list of (float, float, int)
        Each frame's :func:`gaitfit.fit.contour_rows.contour_serial_sums` at the solution.
    sigma0 : float
    redundancy : int
    undetermined : list of str
        Undetermined unknowns, with the window's first frame when there are several windows.
    summary : dict
        The ``fit.json`` ``motion`` entry.
    lengths, lengths_sd : ndarray, shape (n_lengths,)
        All segment lengths (m) and the σ̂ of those estimated here (before the serial-correlation
        inflation); the others as given, σ̂ 0.
    lengths_estimated : tuple of str
        The lengths estimated in the sequence adjustment (empty: all held).
    sd_jackknife : ndarray, shape (F, n_dof), or None
        The camera jackknife's σ of every DOF (:func:`gaitfit.motion.sequence.camera_jackknife`);
        None with fewer than three cameras.
    """

    x: NDArray
    sd: NDArray
    phase: NDArray
    frame_blocks: list
    serial: list
    sigma0: float
    redundancy: int
    undetermined: list[str]
    summary: dict[str, Any]
    lengths: NDArray | None = None
    lengths_sd: NDArray | None = None
    lengths_estimated: tuple[str, ...] = ()
    sd_jackknife: NDArray | None = None


def windows(n_frames: int, fps: float, stride_s: float, options: MotionModelOptions) -> list[tuple[int, int]]:
    """Frame ranges [a, b) of the overlapping windows (one range when the trial is short enough)."""
    if options.window_strides is None or n_frames / fps < 1.5 * options.window_strides * stride_s:
        return [(0, n_frames)]
    W = min(int(round(options.window_strides * stride_s * fps)), n_frames)
    O = int(round(options.window_overlap_strides * stride_s * fps))  # noqa: E741
    count = max(2, int(np.ceil((n_frames - O) / max(W - O, 1))))  # windows of W overlapping by ≥ O
    starts = np.rint(np.linspace(0, n_frames - W, count)).astype(int)  # evenly spread
    return [(int(a), int(a) + W) for a in starts]


def _weights(ranges: list[tuple[int, int]], n_frames: int) -> NDArray:
    """(n_windows, F) blending weights: 1 inside a window, a linear ramp across each overlap."""
    w = np.zeros((len(ranges), n_frames))
    for k, (a, b) in enumerate(ranges):
        t = np.arange(a, b) + 0.5
        up = np.ones(b - a) if k == 0 else np.clip((t - a) / max(ranges[k - 1][1] - a, 1), 0, 1)
        down = (
            np.ones(b - a) if k == len(ranges) - 1 else np.clip((b - t) / max(b - ranges[k + 1][0], 1), 0, 1)
        )
        w[k, a:b] = np.minimum(up, down)
    return w


def frame_disagreement(x_frames: NDArray, x_seq: NDArray) -> NDArray:
    """RMS over the frames of per-frame fit − motion model per DOF, shape (n_dof,) (rad, m; NaN: none).

    With fewer than three cameras there is no camera jackknife; this is what stands in for it
    (docs/motion-model.md, Uncertainty): the frames disagree with the motion model by about as
    much as the motion model errs where the views leave a DOF weakly determined.
    """
    d = np.asarray(x_frames, dtype=float) - np.asarray(x_seq, dtype=float)
    ok = np.isfinite(d)
    n = ok.sum(axis=0)
    ss = np.where(ok, d, 0.0) ** 2
    return np.where(n > 0, np.sqrt(ss.sum(axis=0) / np.maximum(n, 1)), np.nan)


def compare_per_frame(
    model: BodyModel, x_frames: NDArray, sd_frames: NDArray, x_seq: NDArray, sd_seq: NDArray
) -> dict:
    """Per DOF: mean σ̂ per frame vs with the motion model, and their RMS difference (deg / mm)."""
    out: dict[str, Any] = {}
    rms = frame_disagreement(x_frames, x_seq)
    for i, d in enumerate(model.dofs):
        scale = np.degrees(1.0) if d.kind == "rotation" else 1000.0
        seen = bool(np.isfinite(rms[i]))
        out[d.name] = {
            "mean_sd_per_frame": float(np.nanmean(sd_frames[:, i]) * scale) if seen else None,
            "mean_sd_sequence": float(np.nanmean(sd_seq[:, i]) * scale),
            "rms_difference": float(rms[i] * scale) if seen else None,
        }
    out["units"] = "deg for rotations, mm for translations"
    return out


def _length_responses(
    model: BodyModel,
    gather: Any,
    chunks: list[list[int]],
    cones: tuple,
    templates: tuple,
    lengths: NDArray,
    X: NDArray,
    corr: list,
    frames: range,
    shifts: dict[int, NDArray],
) -> dict[int, NDArray]:
    """What each camera's length shift does to every frame's state: −N_xx⁻¹·N_xL·ΔL_k per frame.

    The frames' normal equations with the shifted lengths as extra columns, at the solution; a
    frame whose states they do not determine gets no shift.
    """
    moved = sorted({model.length_names[i] for d in shifts.values() for i in np.flatnonzero(d)})
    if not moved:
        return {}
    li = np.array([model.length_index(nm) for nm in moved], dtype=int)
    n = len(model.dofs)
    tasks = [
        (cones, templates, lengths, c, X[np.asarray(c) - frames.start],
         [corr[f - frames.start] for f in c], tuple(moved))
        for c in chunks
    ]  # fmt: skip
    blocks = gather(normal_chunk, tasks)
    out = {k: np.zeros((len(frames), n)) for k in shifts}
    for t, nb in enumerate(blocks):
        if nb is None:
            continue
        try:
            R = -np.linalg.solve(nb.N[:n, :n], nb.N[:n, n:])  # (n, n_moved)
        except np.linalg.LinAlgError:
            continue
        for k, d in shifts.items():
            out[k][t] = R @ d[li]
    return out


def window_status(seq: EstimationResult, rounds_converged: bool, rounds: int) -> tuple[str, bool]:
    """A window's ``fit.json`` status and whether it converged, from its last adjustment and rounds.

    A rank defect first; then a diverged adjustment (no damped step lowered the cost though
    Gauss–Newton predicted it would, :mod:`gaitfit.estimation.engine`): its rounds do not move the
    state, which is not convergence; else whether the rounds of correspondence search settled.
    """
    if seq.status == "rank_defect":
        return "rank defect", rounds_converged
    if seq.status == "diverged":
        return f"diverged: {seq.message}", False
    return ("converged" if rounds_converged else f"not converged after {rounds} rounds"), rounds_converged


def _window(
    pool: ProcessPoolExecutor | None,
    fitting: FittingModel,
    frames: range,
    x_frames: NDArray,
    fps: float,
    options: MotionModelOptions,
    sd_scale: float,
    length_names: tuple[str, ...] = (),
    length_prior_sd: NDArray | None = None,
    length_shifts: dict[int, NDArray] | None = None,
) -> tuple[Any, dict[str, Any], NDArray, list, NDArray, Any]:
    """One window's motion model: SequenceResult, summary, phase (strides), serial sums, lengths, jackknife.

    ``length_names`` are estimated with priors at the fitting model's lengths of σ
    ``length_prior_sd`` (one each).
    """
    model, cones, templates, lengths = fitting.model, fitting.cones, fitting.templates, fitting.lengths
    F = len(frames)
    n = len(model.dofs)
    chunks = [list(frames[i : i + CHUNK]) for i in range(0, F, CHUNK)]
    li = np.array([model.length_index(nm) for nm in length_names], dtype=int)
    shared = [(nm, float(lengths[i])) for nm, i in zip(length_names, li, strict=True)]
    layout, v0, summary = initial_motion(
        x_frames[frames.start : frames.stop], fps, model.dof_names, options, shared,
        dof_kinds=[d.kind for d in model.dofs],
    )  # fmt: skip
    prior = (lengths[li].copy(), np.asarray(length_prior_sd, dtype=float)) if li.size else None

    def lengths_at(Z: NDArray) -> NDArray:
        L = np.array(lengths, dtype=float)
        if li.size:
            L[li] = Z[0, n:]
        return L

    def gather(fn: Any, tasks: list[tuple]) -> list:
        out: dict[int, Any] = {}
        for outcome in run_chunks(pool, fn, tasks):
            out.update(outcome)
        return [out[f] for f in frames]

    last: list = [None] * F

    def local(X: NDArray, c: list[int]) -> NDArray:
        return X[np.asarray(c) - frames.start, :n]

    def search(X: NDArray, todo: list[int]) -> dict[int, tuple[Any, NormalBlock | None]]:
        wanted = [frames.start + t for t in todo]
        L = lengths_at(X)
        tasks = [(cones, templates, L, c, local(X, c), length_names) for c in
                 (wanted[i : i + CHUNK] for i in range(0, len(wanted), CHUNK))]  # fmt: skip
        out: dict[int, tuple[Any, NormalBlock | None]] = {}
        for outcome in run_chunks(pool, search_chunk, tasks):
            out.update((f - frames.start, r) for f, r in outcome)
        for t, (c, _) in out.items():
            last[t] = c
        return out

    def normals(X: NDArray, corr: list) -> list[NormalBlock | None]:
        L = lengths_at(X)
        tasks = [
            (cones, templates, L, c, local(X, c), [corr[f - frames.start] for f in c], length_names)
            for c in chunks
        ]
        return gather(normal_chunk, tasks)

    seq, info = fit_motion_model(
        layout, v0, [d.kind for d in model.dofs], search, normals, options, sd_scale=sd_scale,
        shared_prior=prior,
    )  # fmt: skip
    jackknife = info.pop("jackknife")
    if jackknife is not None and length_shifts:
        jackknife = jackknife.with_shifts(_length_responses(
            model, gather, chunks, cones, templates, lengths_at(layout.frame_states(seq.v)),
            local(seq.x, list(frames)), [last[f - frames.start] for f in frames], frames, length_shifts,
        ))  # fmt: skip
    summary.update(info)
    status, converged = window_status(seq, info["converged"], info["rounds"])
    if seq.status == "diverged":
        log.warning("motion model (frames %d–%d): %s", frames.start, frames.stop - 1, seq.message)
    summary["camera_jackknife"] = None if jackknife is None else {
        "cameras": len(jackknife.cameras), "left_out_impossible": list(jackknife.skipped)
    }  # fmt: skip
    fitted = lengths_at(layout.frame_states(seq.v))
    origin = heel_strike_phase(model, fitted, layout, seq.v)
    serial = gather(
        serial_chunk,
        [(cones, templates, fitted, c, local(seq.x, c), [last[f - frames.start] for f in c]) for c in chunks],
    )
    summary.update(
        frames=[frames.start, frames.stop],
        theta_at_right_heel_strike=origin,
        period_s=seq.period_s,
        period_sd_s=seq.period_sd,
        stride_period_s=seq.period_s / options.period_multiple,
        unknowns=layout.u,
        status=status,
        converged=converged,
        undetermined=list(seq.undetermined),
        cyclic=list(layout.cyclic),
        sequence_variable=[model.dof_names[i] for i in layout.variable_index],
        symmetric=[list(p) for p in layout.symmetric],
    )  # fmt: skip
    return seq, summary, (seq.theta - origin) * options.period_multiple, serial, fitted, jackknife


def _check_length_names(model: BodyModel, options: MotionModelOptions) -> None:
    """Raise InputError when a name of ``options.estimate_lengths`` is not one of the model's lengths."""
    unknown = [nm for nm in options.estimate_lengths if nm not in model.length_names]
    if unknown:
        raise InputError(
            f"--estimate-lengths: no length {unknown[0]!r}; the model has {', '.join(model.length_names)}"
        )


def _length_priors(
    model: BodyModel,
    lengths: NDArray,
    lengths_sd: NDArray | None,
    options: MotionModelOptions,
    n_windows: int,
) -> tuple[tuple[str, ...], NDArray, NDArray]:
    """The lengths the sequence estimates (names, indices) and their priors' σ (m).

    Over several windows the lengths are held at the shape fit's (each window would give its own).
    The prior σ is ``options.length_prior_sd_rel`` times the length, else the σ̂ the length came
    with, else 10 % of it.
    """
    names = tuple(options.estimate_lengths)
    if names and n_windows > 1:
        log.info("motion model: %d windows, the segment lengths are held at the shape fit's", n_windows)
        names = ()
    li = np.array([model.length_index(nm) for nm in names], dtype=int)
    given_sd = np.zeros(len(lengths)) if lengths_sd is None else np.asarray(lengths_sd, dtype=float)
    if options.length_prior_sd_rel is not None:
        prior_sd = options.length_prior_sd_rel * np.asarray(lengths, dtype=float)[li]
    else:
        prior_sd = np.where(given_sd[li] > 0, given_sd[li], 0.1 * np.asarray(lengths, dtype=float)[li])
    return names, li, prior_sd


class _Blend:
    """The windows' solutions blended into the trial's.

    States, variances and phase weighted by :func:`_weights`; each frame's normal equations and
    serial sums from the window that weighs it most; σ̂0² pooled over the windows by redundancy.
    """

    def __init__(self, weights: NDArray, n: int, several: bool) -> None:
        F = weights.shape[1]
        self.weights, self.several = weights, several
        self.x, self.var = np.zeros((F, n)), np.zeros((F, n))
        self.var_jk: NDArray | None = np.zeros((F, n))
        self.phase = np.zeros(F)
        self.best = np.argmax(weights, axis=0)
        self.blocks: list = [None] * F
        self.serial: list = [(0.0, 0.0, 0)] * F
        self.undetermined: list[str] = []
        self.s0_num, self.redundancy = 0.0, 0
        self.previous: NDArray | None = None

    def add(self, k: int, a: int, b: int, seq: Any, ph: NDArray, ser: list, jk: Any) -> None:
        """Window ``k`` over frames [a, b): its solution, phase, serial sums and jackknife."""
        weights = self.weights
        if self.previous is not None:  # the same stride count as the window before, in their overlap
            both = np.flatnonzero(weights[k - 1, a:b] > 0)
            if both.size:
                ph = ph + np.round(np.median(self.previous[a + both] - ph[both]))
        full = np.full(weights.shape[1], np.nan)
        full[a:b] = ph
        self.previous = full
        w = weights[k, a:b, None]
        self.x[a:b] += w * seq.x
        self.var[a:b] += w * seq.sd**2
        if jk is None or self.var_jk is None:
            self.var_jk = None  # one window without a jackknife: none for the trial
        else:
            self.var_jk[a:b] += w * jk.sd**2
        self.phase[a:b] += weights[k, a:b] * ph
        for f in range(a, b):
            if self.best[f] == k:
                self.blocks[f], self.serial[f] = seq.frame_blocks[f - a], ser[f - a]
        if math.isfinite(seq.sigma0):
            self.s0_num += seq.sigma0**2 * seq.redundancy
            self.redundancy += seq.redundancy
        self.undetermined += [f"{u} (window from frame {a})" if self.several else u for u in seq.undetermined]

    def result(self) -> tuple[NDArray, NDArray, NDArray, NDArray | None, float]:
        """States, σ̂, phase, the jackknife's σ (or None) and the pooled σ̂0."""
        total = self.weights.sum(axis=0)[:, None]
        x, sd, phase = self.x / total, np.sqrt(self.var / total), self.phase / total[:, 0]
        sd_jk = None if self.var_jk is None else np.sqrt(self.var_jk / total)
        sigma0 = math.sqrt(self.s0_num / self.redundancy) if self.redundancy > 0 else math.nan
        return x, sd, phase, sd_jk, sigma0


def _summary(
    summaries: list[dict[str, Any]],
    n_windows: int,
    stride: float,
    options: MotionModelOptions,
    undetermined: list[str],
    priors: tuple[tuple[str, ...], NDArray, NDArray],
    lengths: NDArray,
) -> dict[str, Any]:
    """The ``fit.json`` ``motion`` entry of the windows' summaries (one window: its own figures)."""
    names, li, prior_sd = priors
    first = summaries[0]
    one = n_windows == 1
    return {
        "harmonics": first["harmonics"],
        "harmonics_bic": first["harmonics_bic"],
        "stride_period_search_s": first["stride_period_search_s"],
        "rounds": max(s["rounds"] for s in summaries),
        "iterations": sum(s["iterations"] for s in summaries),
        "converged": all(s["converged"] for s in summaries),
        "status": (
            "rank defect" if any(s["status"] == "rank defect" for s in summaries)
            else "converged" if all(s["status"] == "converged" for s in summaries)
            else "; ".join(sorted({s["status"] for s in summaries if s["status"] != "converged"}))
        ),
        "undetermined": undetermined,
        "timing": options.timing,
        "cyclic": first["cyclic"],
        "sequence_variable": first["sequence_variable"],
        "symmetric": first["symmetric"],
        "aperiodic_sd": None if options.aperiodic_sd is None else {
            "rotation_deg": math.degrees(options.aperiodic_sd[0]), "translation_m": options.aperiodic_sd[1]
        },
        "period_multiple": options.period_multiple,
        "phase_smoothness_sd_cycles_s2": options.phase_sd,
        "variable_smoothness_sd": None if options.variable_sd is None else {
            "translation_m_s2": options.variable_sd[0], "rotation_rad_s2": options.variable_sd[1]
        },
        "period_s": first["period_s"] if one else stride * options.period_multiple,
        "period_sd_s": first["period_sd_s"] if one else None,
        "stride_period_s": first["stride_period_s"] if one else stride,
        "cadence_steps_per_min": 120.0 / (first["stride_period_s"] if one else stride),
        "unknowns": sum(s["unknowns"] for s in summaries),
        "phase": {
            "origin": "right heel strike: heel furthest ahead of the pelvis, periodic model (Zeni 2008)",
            "unit": "strides since a right heel strike",
        },
        "windows": [
            {key: s[key] for key in ("frames", "stride_period_s", "harmonics", "rounds", "status")}
            for s in summaries
        ],
        "lengths_estimated": list(names),
        "camera_jackknife": first.get("camera_jackknife"),
        "length_priors_m": {
            nm: {"value": float(lengths[i]), "sd": float(sd)}
            for nm, i, sd in zip(names, li, prior_sd, strict=True)
        },
    }  # fmt: skip


def run_motion_model(
    pool: ProcessPoolExecutor | None,
    fitting: FittingModel,
    x_frames: NDArray,
    fps: float,
    options: MotionModelOptions,
    sd_scale: float,
    lengths_sd: NDArray | None = None,
    length_shifts: dict[int, NDArray] | None = None,
) -> MotionResult:
    """The motion model (ch. 8) over the trial, started from the per-frame fits ``x_frames`` (F, n).

    ``fitting`` is the fitting model after the shape fit; ``lengths_sd`` are the σ̂ its lengths
    come with (the shape fit's; 0 where none), the
    priors' σ of the lengths ``options.estimate_lengths`` estimated here (unless
    ``options.length_prior_sd_rel``). ``length_shifts`` are the shape fit's length changes without
    each camera (:attr:`gaitfit.fit.shape_fit.ShapeFit.lengths_jackknife`): the camera jackknife
    adds their effect on the states (when the lengths are held; estimated here, the sequence's own
    jackknife moves them). Long trials are adjusted in overlapping windows of strides
    (:func:`windows`), blended.

    Raises
    ------
    InputError
        A name of ``options.estimate_lengths`` is not one of the model's lengths.
    """
    F, n = x_frames.shape
    model, lengths = fitting.model, fitting.lengths
    _check_length_names(model, options)
    stride_s = stride_period(x_frames, fps, model.dof_names, options)[0]
    ranges = windows(F, fps, stride_s, options)
    names, li, prior_sd = priors = _length_priors(model, lengths, lengths_sd, options, len(ranges))
    fitted_lengths = np.array(lengths, dtype=float)
    fitted_sd = np.zeros(len(lengths))
    blend = _Blend(_weights(ranges, F), n, len(ranges) > 1)
    summaries = []
    for k, (a, b) in enumerate(ranges):
        seq, summ, ph, ser, fitted, jk = _window(
            pool, fitting, range(a, b), x_frames, fps, options, sd_scale, names, prior_sd,
            {} if names else (length_shifts or {}),
        )  # fmt: skip
        if names:  # one window
            fitted_lengths, fitted_sd[li] = fitted, seq.shared_sd
        blend.add(k, a, b, seq, ph, ser, jk)
        summaries.append(summ)
    x, sd, phase, sd_jk, sigma0 = blend.result()
    slope = float(np.polyfit(np.arange(F) / fps, phase, 1)[0])
    stride = 1.0 / slope if slope > 0 else math.nan
    summary = _summary(summaries, len(ranges), stride, options, blend.undetermined, priors, lengths)
    return MotionResult(
        x, sd, phase, blend.blocks, blend.serial, sigma0, blend.redundancy, blend.undetermined, summary,
        fitted_lengths, fitted_sd, names, sd_jk,
    )  # fmt: skip
