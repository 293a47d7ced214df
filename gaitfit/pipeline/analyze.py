"""``gaitfit analyze``: a trial folder (DESIGN §4) → results folder (DESIGN §5), from silhouettes.

Per frame: the camera images are segmented against their background, the cone-and-foot model's
contours are matched to the silhouettes along search rays, and the state is adjusted with one
scalar equation per contour point (6.13) — optionally together with the 2D keypoints — and the
motion model of ch. 8 adjusts all frames together (``--motion-model none``: per frame only).
Starting values come from the images alone (``--init auto``, ch. 9; the default when the trial
has no ``keypoints/``), from the keypoint fit of ``keypoints/`` (or ``--keypoints``), or from an
``angles.csv`` (``--init FILE``).

The stages, each a function with typed input and output (docs/architecture.md):
inputs checked (:func:`~gaitfit.pipeline.analyze_inputs.read_inputs`) → start values
(:func:`~gaitfit.pipeline.start_values.start_values`) → segmentation pass
(:func:`~gaitfit.pipeline.frame_observations.frame_observations`) → shape fit
(:func:`~gaitfit.pipeline.shape_stage.fit_shape`) → per-frame fits → motion model (both in
:func:`_fit_trial`) → measurement (:func:`~gaitfit.pipeline.measurement.measurement`) →
outcomes → results, published as one unit (:func:`_write_results`).
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from gaitfit.body import BodyModel, landmark_positions, load_model
from gaitfit.errors import MeasurementError
from gaitfit.fit.contour_model import FittingModel
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.gait.events import not_a_walk
from gaitfit.gait.normative import load_normative
from gaitfit.io.atomic import RESULTS_FOLDER_ENTRIES
from gaitfit.io.exports import write_exports
from gaitfit.io.publish import publish, staging
from gaitfit.io.results import JOINT_NAMES, write_angles_csv, write_joints_csv, write_json
from gaitfit.io.trial import read_trial
from gaitfit.pipeline.analyze_inputs import AnalyzeInputs, read_inputs
from gaitfit.pipeline.fit_keypoints import FitKeypointsOptions, refuse_existing_results, run_fit_keypoints
from gaitfit.pipeline.fit_record import AnalysisRecord, input_checksums
from gaitfit.pipeline.forked import frozen_collector, run_here_or_forked
from gaitfit.pipeline.frame_observations import FrameObservations, frame_observations
from gaitfit.pipeline.measurement import Measurement, measurement, per_frame_serial_factor
from gaitfit.pipeline.motion_stage import MotionResult, run_motion_model
from gaitfit.pipeline.options import AnalyzeOptions
from gaitfit.pipeline.outcomes import Outcomes, compute_outcomes, write_outcomes
from gaitfit.pipeline.overlays import contour_overlays
from gaitfit.pipeline.shape_stage import ShapeStage, fit_shape
from gaitfit.pipeline.start_values import StartValues, pending_start
from gaitfit.pipeline.uncertainty import reported_lengths, uncertainty_warnings
from gaitfit.pipeline.views import view_coverage
from gaitfit.pipeline.workers import (
    CHUNK,
    MAX_JOBS,
    FitContext,
    FrameResult,
    fit_frames,
    frame_jackknife,
    refit_poor_frames,
    worker_pool,
)
from gaitfit.shape import cones_from_model, templates_from_model

__all__ = ["AnalyzeOptions", "run_analyze"]

log = logging.getLogger(__name__)

_STARTS = {
    "auto": "automatic from the images (ch. 9): head track, Gabor phase, mean gait",
    "manual": "from the images with the heel strikes of {init} (ch. 9.4.1), mean gait",
    "keypoints": "keypoint fit of {kp_dir}",
    "file": "{init}",
}


@dataclass(frozen=True)
class TrialFits:
    """Stages 4–6: the shape fit, every frame's contour fit and the motion model's solution.

    ``refitted`` the frames fitted again from their neighbours; ``frame_jk`` the per-frame fits'
    camera jackknife (``--motion-model none``, three cameras or more); ``seq`` the motion model's
    result (None without it); ``jobs`` the worker processes used.
    """

    shape: ShapeStage
    results: dict[int, FrameResult]
    refitted: Any
    frame_jk: dict[int, np.ndarray] | None
    seq: MotionResult | None
    jobs: int


def _fit_trial(
    inputs: AnalyzeInputs,
    options: AnalyzeOptions,
    model: BodyModel,
    start: StartValues,
    obs: FrameObservations,
    settings: ContourFitSettings,
    timings: dict[str, float],
    progress: Callable[[int, int], None] | None,
) -> TrialFits:
    """The shape fit, the per-frame fits and the motion model, in one pool of worker processes."""
    F, K = inputs.n_frames, len(inputs.cameras)
    jobs = min(options.jobs or (os.cpu_count() or 1), max(1, -(-F // CHUNK)), MAX_JOBS)
    cones = tuple(cones_from_model(model, start.lengths, start.height_m))
    templates = tuple(templates_from_model(model, start.height_m))
    fitting = FittingModel(model, cones, templates, start.lengths)
    given = ShapeStage(None, fitting, start.lengths_sd, start.lengths_source, {})
    context = FitContext(model, inputs.cameras, settings, inputs.shapes, obs.packed, obs.keypoints)
    pool_of = worker_pool(jobs, context, options.start_method)
    with pool_of as pool:
        t = time.perf_counter()
        shape = given
        if options.estimate_shape:
            n_shape = options.shape_frames
            shape = fit_shape(pool, inputs.cameras, obs.packed, start.x, given, settings, n_shape)
        timings["shape_s"] = time.perf_counter() - t
        fitting = shape.fitting  # the fits from here on: the shape fit's lengths and radii

        t = time.perf_counter()
        second_half = (lambda d: progress(F + d, 2 * F)) if progress is not None else None
        results = fit_frames(pool, fitting, range(F), start.x, progress=second_half)
        results, refitted = refit_poor_frames(pool, fitting, results)
        if refitted:
            log.info("per-frame fits: frames %s fitted again from their neighbours' fits", list(refitted))
        timings["fit_s"] = time.perf_counter() - t
        seq, frame_jk = None, None
        if options.motion_model == "none" and K >= 3:  # the per-frame fits' camera jackknife
            t = time.perf_counter()
            frame_jk = frame_jackknife(pool, fitting, results, shape.length_shifts)
            timings["jackknife_s"] = time.perf_counter() - t
        if options.motion_model == "fourier":
            t = time.perf_counter()
            x_frames = np.full((F, len(model.dofs)), np.nan)
            for f, fr in results.items():
                if fr.failure is None:
                    x_frames[f] = fr.x
            sd_inflation = float(np.sqrt(per_frame_serial_factor(results)[1]))
            seq = run_motion_model(
                pool, fitting, x_frames, inputs.fps, options.motion, sd_inflation, shape.lengths_sd,
                shape.length_shifts,
            )  # fmt: skip
            timings["sequence_s"] = time.perf_counter() - t
    return TrialFits(shape, results, refitted, frame_jk, seq, jobs)


def _record(
    inputs: AnalyzeInputs,
    options: AnalyzeOptions,
    model: BodyModel,
    start: StartValues,
    fits: TrialFits,
    m: Measurement,
    views: dict[str, Any],
    warnings: list[str],
    timings: dict[str, float],
    cadence: float | None,
) -> AnalysisRecord:
    """``fit.json`` of the analysis (``cadence`` the measured one, steps/min)."""
    names = inputs.streams.cameras
    fitted = np.all(np.isfinite(m.x), axis=1)
    fitted_to = options.observations
    if fits.seq is not None:
        method = (
            f"sequence adjustment with the Fourier motion model (Calow 2005, 8.14, 8.25) of the "
            f"cone-and-foot model fitted to {fitted_to} (6.13)"
        )
    else:
        method = f"per-frame fit of the cone-and-foot model to {fitted_to} (Calow 2005, 6.13)"
    initialisation = dict(start.auto.summary) if start.auto is not None else None
    if initialisation is not None:  # the Gabor cadence against the measured one (ch. 10.4.1)
        initialisation["cadence_after_fit_steps_per_min"] = cadence
    return AnalysisRecord(
        method=method,
        sigma0=float(np.sqrt(np.mean(np.square(m.sigma0)))) if m.sigma0 else None,
        redundancy=int(m.redundancy),
        iterations=int(m.iterations),
        rank_defect=m.rank_defect,
        residual_rms_px={
            c: float(np.sqrt(np.nanmean(m.rms[:, k] ** 2))) if np.isfinite(m.rms[:, k]).any() else None
            for k, c in enumerate(names)
        },
        observations_per_camera={c: int(m.n_obs[:, k].sum()) for k, c in enumerate(names)},
        frames={
            "total": inputs.n_frames,
            "fitted": int(fitted.sum()),
            "failed": {str(k): v for k, v in sorted(m.failed.items())},
        },
        motion=fits.seq.summary if fits.seq is not None else None,
        per_frame_failed={str(k): v for k, v in sorted(m.per_frame_failed.items())},
        per_frame_refitted=fits.refitted,
        fps=inputs.fps,
        observations=options.observations,
        silhouettes="segmented" if inputs.given is None else f"given: {inputs.given.root}",
        motion_model=options.motion_model,
        starting_values=_STARTS[inputs.start].format(init=options.init, kp_dir=inputs.keypoints_dir),
        initialisation=initialisation,
        segment_lengths_m=reported_lengths(model, m.lengths, m.lengths_sd, m.lengths_source),
        shape_fit=fits.shape.summary,
        floor_contact_sd_m=options.floor_sd_m,
        uncertainty=m.uncertainty,
        views=views,
        warnings=warnings,
        jobs=fits.jobs,
        timings_s=timings,
        trial={"path": str(inputs.trial.resolve()), "name": inputs.meta.name},
        inputs=input_checksums(inputs, options, model.source),
    )


def _write_results(
    out: Path,
    inputs: AnalyzeInputs,
    model: BodyModel,
    m: Measurement,
    joints: np.ndarray,
    outcomes: Outcomes,
    record: dict[str, Any],
    overlays: Callable[[], dict[str, bytes]],
) -> None:
    """The results folder, written into a staging folder and published as one unit.

    ``overlays()`` gives the overlay images (name → PNG), waiting for them: they are drawn while
    the other files are written.
    """
    frames, fps = np.arange(inputs.n_frames), inputs.fps
    with staging(out) as staged:
        # the complete set (files and overlays/) first, then swapped in for the earlier one
        write_angles_csv(staged / "angles.csv", model, frames, fps, m.x, m.sd, m.phase)
        write_joints_csv(staged / "joints.csv", frames, fps, joints)
        write_outcomes(staged, outcomes)
        write_exports(
            staged, model=model, lengths=m.lengths, fps=fps, frames=frames, x=m.x, joints=joints,
            joint_names=JOINT_NAMES, events=outcomes.events,
        )  # fmt: skip
        shutil.copyfile(inputs.cameras_path, staged / "cameras.toml")
        write_json(staged / "fit.json", record)
        images = overlays()
        if images:
            (staged / "overlays").mkdir()
            for name, png in images.items():
                (staged / "overlays" / name).write_bytes(png)
        publish(staged, out, RESULTS_FOLDER_ENTRIES)


def run_analyze(
    trial_dir: str | Path,
    out_dir: str | Path,
    options: AnalyzeOptions = AnalyzeOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Analyse a trial folder and write the results folder; returns the ``fit.json`` content.

    Raises
    ------
    InputError
        Not a trial folder, mismatched or missing videos, bad options, results exist without force.
    MeasurementError
        No frame could be fitted.
    """
    with frozen_collector():
        # One BLAS thread throughout: the work is parallel over cameras (threads) and frames (worker
        # processes), and BLAS's own threads only spin against them — the illumination tracker's
        # small least-squares fits in two camera threads took the segmentation from 2.0 to 3.4 s.
        with threadpool_limits(limits=1, user_api="blas"):
            return _run_analyze(trial_dir, out_dir, options, progress)


def _run_analyze(
    trial_dir: str | Path,
    out_dir: str | Path,
    options: AnalyzeOptions,
    progress: Callable[[int, int], None] | None,
) -> dict[str, Any]:
    t0 = time.perf_counter()
    trial, out = Path(trial_dir), Path(out_dir)
    refuse_existing_results(out, options.force)
    if options.observations == "keypoints":  # the keypoint fit alone is fit-keypoints
        meta = read_trial(trial)
        load_normative()  # a bad $GAITFIT_NORMATIVE fails now, as in the full analysis
        kp = Path(options.keypoints_dir) if options.keypoints_dir else trial / "keypoints"
        kp_options = FitKeypointsOptions(
            fps=meta.fps, height_m=meta.subject_height_m, force=options.force, jobs=options.jobs
        )
        return run_fit_keypoints(kp, trial / "cameras.toml", out, kp_options)
    inputs = read_inputs(trial, options)
    timings: dict[str, float] = {"read_s": time.perf_counter() - t0}
    F = inputs.n_frames
    overlay_at = set(np.linspace(0, F - 1, min(options.overlay_frames, F)).astype(int).tolist())
    settings = ContourFitSettings(floor_sd_m=options.floor_sd_m)
    kp_confidence = settings.keypoints.min_confidence if "keypoints" in options.observations else None
    threads = min(options.jobs or (os.cpu_count() or 1), MAX_JOBS)
    # the keypoint start in a child process while the images are segmented here (same results)
    fork = threads > 1 and options.start_method == "fork"
    pending = pending_start(inputs, options, overlay_at, progress, fork)
    try:
        obs = frame_observations(inputs, pending, overlay_at, kp_confidence, progress, threads)
        start = pending.result()
    finally:
        pending.close()
    timings.update(start.timings)
    if obs.seconds is not None:
        timings["segmentation_s"] = obs.seconds

    model = load_model("legs_cones")
    fits = _fit_trial(inputs, options, model, start, obs, settings, timings, progress)
    shape = fits.shape
    lengths = (shape.fitting.lengths, shape.lengths_sd, shape.lengths_source)
    m = measurement(model, fits.results, (F, len(inputs.cameras)), lengths, fits.frame_jk, fits.seq)
    fitted_model = shape.fitting.replace(lengths=m.lengths)  # the sequence may have estimated lengths
    # the overlay images drawn in a child while this process computes the outcomes (the same images)
    cams, images = inputs.cameras, obs.overlay_images
    draw = lambda _: contour_overlays(fitted_model, cams, images, obs.packed, m.x, settings)  # noqa: E731
    overlay_job = run_here_or_forked(draw, "the overlay images", fork)
    try:
        record, joints, outcomes = _outcomes_and_record(
            trial, inputs, options, model, start, fits, m, timings
        )
        refuse_existing_results(out, options.force)  # again: another run may have written there since
        _write_results(out, inputs, model, m, joints, outcomes, record, overlay_job.result)
    finally:
        overlay_job.close()
    return record


def _outcomes_and_record(
    trial: Path,
    inputs: AnalyzeInputs,
    options: AnalyzeOptions,
    model: BodyModel,
    start: StartValues,
    fits: TrialFits,
    m: Measurement,
    timings: dict[str, float],
) -> tuple[dict[str, Any], np.ndarray, Outcomes]:
    """``fit.json``, the joint centres and the outcomes of the measurement (warnings logged).

    Raises
    ------
    MeasurementError
        No frame could be fitted.
    """
    F = inputs.n_frames
    if not np.all(np.isfinite(m.x), axis=1).any():
        reasons = "; ".join(sorted(set(m.failed.values()))[:3])
        raise MeasurementError(f"{trial}: no frame could be fitted ({reasons})")
    joints = landmark_positions(model, m.x, m.lengths, JOINT_NAMES)
    views = view_coverage(model, inputs.cameras, m.x, m.lengths, start.height_m)
    warnings = uncertainty_warnings(fits.seq, len(inputs.cameras), bool(fits.frame_jk)) + views.warnings(
        model, m.sd
    )
    for w in warnings:
        log.warning("%s", w)
    t = time.perf_counter()
    normative = inputs.normative
    outcomes = compute_outcomes(model, m.lengths, np.arange(F), inputs.fps, m.x, m.sd, m.phase, joints,
                                normative_path=normative.path if normative else None)  # fmt: skip
    timings["outcomes"] = time.perf_counter() - t
    odd = not_a_walk(outcomes.spatiotemporal)
    if odd is not None:  # a seated subject is measured, not passed off as a walk
        warnings.append(odd)
        log.warning("%s", odd)
    cadence = outcomes.spatiotemporal.get("cadence_steps_per_min")
    record = _record(
        inputs, options, model, start, fits, m, views.summary(), warnings, timings, cadence
    ).as_json()
    return record, joints, outcomes
