"""``gaitfit fit-keypoints``: 2D keypoint folders + calibration → results folder (R6.2, R10.2).

Wires the readers, the per-frame and trial adjustments and the writers together; the
measurement itself lives in :mod:`gaitfit.fit.keypoints` and :mod:`gaitfit.fit.keypoint_trial`.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

import gaitfit
from gaitfit.body import BodyModel, landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera, read_cameras
from gaitfit.camera.checks import check_upright
from gaitfit.camera.triangulate import triangulate_frames
from gaitfit.errors import InputError, MeasurementError
from gaitfit.fit.keypoint_trial import WARM_UP_FRAMES, TrialFit, fit_trial
from gaitfit.fit.keypoints import FIT_JOINTS, KeypointCandidates, KeypointFitSettings
from gaitfit.io.atomic import RESULTS_FOLDER_ENTRIES, refuse_existing_outputs
from gaitfit.io.checksums import files_sha256, folder_sha256
from gaitfit.io.keypoints import KeypointSequence, layout_indices, match_cameras, read_keypoints_dir
from gaitfit.io.publish import publish, staging
from gaitfit.io.results import JOINT_NAMES, write_angles_csv, write_joints_csv, write_json
from gaitfit.io.trial import TRIAL_FILE, read_trial
from gaitfit.pipeline.forked import frozen_collector, run_in_processes

__all__ = [
    "FitKeypointsOptions",
    "KeypointFitRun",
    "candidates_from_sequences",
    "fit_keypoints",
    "refuse_existing_results",
    "run_fit_keypoints",
]

log = logging.getLogger(__name__)

#: Segment lengths estimated by default: thigh, shank, foot, hip width, and the ankle height
#: (heel and toe keypoints lie on the sole; a wrong ankle height would bias the shank).
DEFAULT_ESTIMATED_LENGTHS = ("hip_half_width", "thigh", "shank", "ankle_height", "foot")

#: Frames per chunk of the per-frame chain (:mod:`gaitfit.fit.keypoint_trial`): a trial of a few
#: seconds (100 frames at 60 Hz) still goes to two cores, the warm-up costs 6 % more frames,
#: and a lab's 10 s at 100 Hz is 20 chunks for up to 20 cores.
CHUNK_FRAMES = 50


@dataclass(frozen=True)
class FitKeypointsOptions:
    """Options of :func:`run_fit_keypoints` (the CLI's flags).

    ``static_keypoints_dir``: keypoint folders of a static trial of the same subject and rig;
    the segment lengths are then estimated there (all its frames together) and held fixed in
    the trial, instead of being estimated in the trial itself.

    ``chunk_frames``: the per-frame chain in chunks of that many frames, fitted by ``jobs``
    processes at once (0: one per core; :mod:`gaitfit.fit.keypoint_trial`); None: one chain (the
    analysis's keypoint start, which runs beside the segmentation and streams its frames).
    """

    fps: float | None = None
    height_m: float | None = None
    layout: str = "auto"
    estimate_lengths: bool = True
    robust: Literal["huber", "tukey"] | None = "huber"
    sigma_px: float = 5.0
    min_confidence: float = 0.3
    force: bool = False
    model: str = "legs"
    static_keypoints_dir: str | Path | None = None
    max_condition: float = 1e3
    jobs: int = 0
    chunk_frames: int | None = CHUNK_FRAMES

    def __post_init__(self) -> None:
        def positive(name: str, value: float | None) -> None:
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"--{name}: must be a finite number > 0, got {value}")

        positive("fps", self.fps)
        positive("height", self.height_m)
        positive("sigma-px", self.sigma_px)
        if self.height_m is not None and not 0.5 <= self.height_m <= 2.8:
            raise InputError(f"--height: a body height in metres (0.5–2.8), got {self.height_m}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InputError(f"--min-confidence: must lie in [0, 1], got {self.min_confidence}")
        if not (math.isfinite(self.max_condition) and self.max_condition > 1):
            raise InputError(f"--max-condition: must be a finite number > 1, got {self.max_condition}")
        if self.layout not in ("auto", "BODY_25", "BODY_25B"):
            raise InputError(f"--layout: expected auto, BODY_25 or BODY_25B, got {self.layout!r}")
        if self.jobs < 0:
            raise InputError(f"--jobs: must be 0 (one per core) or more, got {self.jobs}")
        if self.chunk_frames is not None and self.chunk_frames <= WARM_UP_FRAMES:
            raise InputError(f"chunk_frames: must be above {WARM_UP_FRAMES} frames, got {self.chunk_frames}")


def _trial_meta(keypoints_dir: Path) -> dict[str, Any]:
    """``fps`` and ``subject_height_m`` of a ``trial.toml`` in (or next to) the keypoints folder.

    Returns only the keys the file has (checked by :func:`gaitfit.io.trial.read_trial`).
    """
    for folder in (keypoints_dir, keypoints_dir.parent):
        if (folder / TRIAL_FILE).is_file():
            trial = read_trial(folder)
            values = {"fps": trial.fps, "subject_height_m": trial.subject_height_m}
            return {k: v for k, v in values.items() if v is not None}
    return {}


def candidates_from_sequences(
    sequences: Sequence[KeypointSequence], joints: Sequence[str] = FIT_JOINTS
) -> KeypointCandidates:
    """All people per frame and camera, restricted to ``joints``, over the union of frames."""
    frames = sorted(set().union(*(s.frames for s in sequences)))
    people = []
    for frame in frames:
        per_cam = []
        for s in sequences:
            idx = layout_indices(s.layout, joints)
            if frame in s.frames:
                per_cam.append(s.people[s.index_of(frame)][:, idx, :])
            else:
                per_cam.append(np.zeros((0, len(joints), 3)))
        people.append(tuple(per_cam))
    return KeypointCandidates(
        tuple(s.camera for s in sequences), tuple(joints), np.array(frames), tuple(people)
    )


def estimate_height(
    model: BodyModel, cameras: Sequence[Camera], cand: KeypointCandidates, min_confidence: float
) -> float | None:
    """Body height from triangulated thigh and shank lengths (Winter's fractions), or None.

    Every frame in which all cameras see somebody counts, with each camera's most confident
    person; the frames are triangulated together (:func:`gaitfit.camera.triangulate_frames`).
    """
    j = {n: i for i, n in enumerate(cand.joints)}
    xy, wt = [], []
    for people in cand.people:
        if any(p.shape[0] == 0 for p in people):
            continue
        best = [p[np.argmax(p[:, :, 2].sum(axis=1))] for p in people]  # most confident person
        xy.append(np.stack([b[:, :2] for b in best], axis=1))  # (J, K, 2)
        wt.append(
            np.stack(
                [np.where(b[:, 2] >= min_confidence, np.sqrt(np.clip(b[:, 2], 0, None)), 0.0) for b in best],
                axis=1,
            )
        )
    if not xy:
        return None
    pts = triangulate_frames(list(cameras), np.stack(xy), np.stack(wt)).points  # (F, J, 3)
    legs = []
    for s in "lr":
        hip, knee, ankle = pts[:, j[f"hip_{s}"]], pts[:, j[f"knee_{s}"]], pts[:, j[f"ankle_{s}"]]
        legs.append(np.linalg.norm(hip - knee, axis=-1) + np.linalg.norm(knee - ankle, axis=-1))
    leg = np.stack(legs, axis=1).ravel()  # frame by frame, left then right
    leg = leg[np.isfinite(leg)]
    if len(leg) < 3:
        return None
    fractions = model.length_fractions[[model.length_index("thigh"), model.length_index("shank")]].sum()
    return float(np.median(leg) / fractions)


#: Files ``fit-keypoints`` writes into the results folder.
RESULT_NAMES = ("angles.csv", "joints.csv", "fit.json")


def refuse_existing_results(out: Path, force: bool) -> None:
    """Fail before any work when ``out`` holds anything a run would replace and no ``force``.

    Any entry of a results folder counts (:data:`gaitfit.io.atomic.RESULTS_FOLDER_ENTRIES`), not
    only the three files written here: a run replaces the whole set, so that a folder never mixes
    two analyses (an earlier analysis's events.csv beside new angles).
    """
    refuse_existing_outputs(out, RESULTS_FOLDER_ENTRIES, force)


def _leg_model(name: str) -> BodyModel:
    """The body model to fit; every DOF must move one of the fitted joints."""
    model = load_model(name)
    missing = [n for n in JOINT_NAMES if n not in model.landmark_names]
    missing += [n for n in DEFAULT_ESTIMATED_LENGTHS if n not in model.length_names]
    missing += [n for n in ("pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_rz") if n not in model.dof_names]
    if missing:
        raise InputError(f"{model.source}: not a leg model (lacks {missing[0]!r})")
    moved = {op.dof for lm in JOINT_NAMES for op in model.chain(model.landmark(lm).bone) if op.dof}
    idle = [d for d in model.dof_names if d not in moved]
    if idle:
        raise InputError(
            f"{model.source}: DOF {idle[0]!r} moves none of the fitted leg joints; use a leg model"
        )
    return model


def _read_keypoints(
    kp_dir: Path, cameras_by_name: dict[str, Camera], layout: str
) -> tuple[list[Camera], KeypointCandidates, dict[str, str], dict[str, str]]:
    """Keypoint folders matched to cameras (the mapping is logged), as fit candidates."""
    sequences = read_keypoints_dir(kp_dir, layout)
    mapping, how = match_cameras(list(sequences), list(cameras_by_name))
    for folder, cam in mapping.items():
        log.info("%s: keypoints %s -> camera %s (matched by %s)", kp_dir, folder, cam, how[folder])
    cand = candidates_from_sequences([sequences[f] for f in mapping])
    cand = KeypointCandidates(tuple(mapping.values()), cand.joints, cand.frames, cand.people)
    return [cameras_by_name[c] for c in mapping.values()], cand, mapping, how


@dataclass(frozen=True)
class KeypointFitRun:
    """The keypoint fit of a trial in memory: what ``fit-keypoints`` writes, before it is written.

    ``summary`` is the ``fit.json`` content; ``joints`` (F, J, 3) m the joint centres of
    :data:`gaitfit.io.results.JOINT_NAMES` at ``result.x``.
    """

    model: BodyModel
    result: TrialFit
    fps: float
    joints: np.ndarray
    summary: dict[str, Any]

    def lengths_start(self) -> tuple[np.ndarray, np.ndarray, dict[str, str]]:
        """Segment lengths (m), their σ̂ (0 where not estimated) and where each came from."""
        names = self.model.length_names
        values = self.summary["segment_lengths_m"]
        lengths = np.array([values[n]["value"] for n in names])
        sd = np.array([values[n].get("sd") or 0.0 for n in names])
        return lengths, sd, {n: values[n].get("estimated_in", "keypoint fit") for n in names}


def fit_keypoints(
    keypoints_dir: str | Path,
    cameras_path: str | Path,
    options: FitKeypointsOptions = FitKeypointsOptions(),
    progress: Callable[[int, int], None] | None = None,
    on_frame: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
) -> KeypointFitRun:
    """Fit the leg model to a folder of per-camera OpenPose JSON folders; nothing is written.

    ``on_frame`` sees every frame's state as the fit tracks it (:func:`gaitfit.fit.keypoint_trial.fit_trial`).

    Raises
    ------
    InputError
        Bad calibration, keypoint or trial files; no frame rate.
    MeasurementError
        No frame could be fitted, or the trial adjustment failed.
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    kp_dir, cam_path = Path(keypoints_dir), Path(cameras_path)
    model = _leg_model(options.model)
    cameras_by_name = read_cameras(cam_path)
    check_upright(list(cameras_by_name.values()), str(cam_path))
    cams, cand, mapping, how = _read_keypoints(kp_dir, cameras_by_name, options.layout)
    static = None
    if options.static_keypoints_dir is not None:
        static = _read_keypoints(Path(options.static_keypoints_dir), cameras_by_name, options.layout)
    meta = _trial_meta(kp_dir)
    fps = options.fps if options.fps is not None else meta.get("fps")
    if fps is None:
        raise InputError(f"{kp_dir}: frame rate unknown; give --fps (or a trial.toml with [trial] fps)")
    timings["read_s"] = time.perf_counter() - t0

    height = options.height_m if options.height_m is not None else meta.get("subject_height_m")
    height_source = "given" if height else "estimated from triangulated legs"
    if not height:
        height = estimate_height(model, *(static[:2] if static else (cams, cand)), options.min_confidence)
        if height is None or not 1.0 <= height <= 2.3:
            log.warning("could not estimate body height (got %s); using 1.75 m", height)
            height, height_source = 1.75, "default"
    log.info("body height %.3f m (%s)", height, height_source)
    lengths0 = lengths_from_height(model, float(height))
    settings = KeypointFitSettings(
        sigma_px=options.sigma_px,
        min_confidence=options.min_confidence,
        robust=options.robust,
        estimate_lengths=DEFAULT_ESTIMATED_LENGTHS if options.estimate_lengths else (),
        max_condition=options.max_condition,
    )
    static_summary = None
    if static is not None and settings.estimate_lengths:
        t_static = time.perf_counter()
        lengths0, static_summary = _static_fit(model, static, lengths0, settings, options)
        settings = replace(settings, estimate_lengths=())
        timings["static_fit_s"] = time.perf_counter() - t_static
    t1 = time.perf_counter()
    jobs = options.jobs or os.cpu_count() or 1
    result = fit_trial(
        model,
        cams,
        cand,
        lengths0,
        settings,
        progress=(lambda f: progress(f + 1, len(cand.frames))) if progress else None,
        on_frame=on_frame,
        chunk_frames=options.chunk_frames,
        run_chunks=lambda chunks, tick: run_in_processes(chunks, tick, jobs, "the keypoint fit's chunks"),
    )
    timings["fit_s"] = time.perf_counter() - t1
    fitted = np.all(np.isfinite(result.x), axis=1)
    if not fitted.any():
        reasons = sorted(set(result.failed.values()))
        raise MeasurementError(f"{kp_dir}: no frame could be fitted ({'; '.join(reasons[:3])})")

    joints = landmark_positions(model, result.x, result.lengths, JOINT_NAMES)
    summary = _summary(
        model,
        cams,
        result,
        settings,
        fps,
        float(height),
        height_source,
        timings,
        mapping,
        how,
        kp_dir,
        cam_path,
    )
    summary["timings_s"] = timings
    chunks = 1 if options.chunk_frames is None else -(-len(cand.frames) // options.chunk_frames)
    summary["chunk_frames"], summary["jobs"] = options.chunk_frames, min(jobs, chunks)
    if static_summary is not None:
        summary["static_trial"] = static_summary
        for n, v in static_summary["segment_lengths_m"].items():
            summary["segment_lengths_m"][n].update(sd=v["sd"], estimated_in="static trial")
    return KeypointFitRun(model, result, float(fps), joints, summary)


def _static_fit(
    model: BodyModel,
    static: tuple[list[Camera], KeypointCandidates, dict[str, str], dict[str, str]],
    lengths0: np.ndarray,
    settings: KeypointFitSettings,
    options: FitKeypointsOptions,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Segment lengths from a static trial (all its frames together) and its ``fit.json`` entry."""
    st = fit_trial(model, static[0], static[1], lengths0, settings)
    if st.trial_result is None:
        where = options.static_keypoints_dir
        raise MeasurementError(f"{where}: no frame of the static trial could be fitted")
    log.info("segment lengths from the static trial %s", options.static_keypoints_dir)
    return st.lengths, {
        "keypoints_dir": str(options.static_keypoints_dir),
        "frames_fitted": int(np.all(np.isfinite(st.x), axis=1).sum()),
        "reprojection_median_px": float(np.nanmedian(st.reprojection_px)),
        "left_right_swaps": _swaps_summary(st),
        "segment_lengths_m": {
            n: {"value": float(st.lengths[i]), "sd": float(st.lengths_sd[i])}
            for i, n in enumerate(model.length_names)
        },
    }


def run_fit_keypoints(
    keypoints_dir: str | Path,
    cameras_path: str | Path,
    out_dir: str | Path,
    options: FitKeypointsOptions = FitKeypointsOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Fit the leg model to a folder of per-camera OpenPose JSON folders and write the results.

    Writes ``angles.csv``, ``joints.csv`` and ``fit.json`` (DESIGN §5) into ``out_dir``, published
    as one unit (:mod:`gaitfit.io.publish`), and returns the ``fit.json`` content. Existing
    results are kept unless ``options.force``.

    Raises
    ------
    InputError
        Bad calibration, keypoint or trial files; results exist without ``force``; no frame rate.
    MeasurementError
        No frame could be fitted, or the trial adjustment failed.
    """
    out = Path(out_dir)
    refuse_existing_results(out, options.force)
    with frozen_collector():
        run = fit_keypoints(keypoints_dir, cameras_path, options, progress)
    r, timings = run.result, run.summary["timings_s"]
    t2 = time.perf_counter()
    refuse_existing_results(out, options.force)  # again: another run may have written there since
    with staging(out) as staged:
        # all three files are written first, then swapped in for the earlier set (publish)
        write_angles_csv(staged / "angles.csv", run.model, r.frames, run.fps, r.x, r.sd)
        write_joints_csv(staged / "joints.csv", r.frames, run.fps, run.joints)
        timings["write_s"] = time.perf_counter() - t2
        write_json(staged / "fit.json", run.summary)
        publish(staged, out, RESULTS_FOLDER_ENTRIES)
    return run.summary


def _swaps_summary(r: TrialFit) -> dict[str, Any]:
    """``fit.json`` ``left_right_swaps``: the (frame, camera) whose left/right labels were exchanged.

    ``count`` is the number of camera frames, ``frames`` the frame numbers per camera (every
    camera listed, an empty list where none).
    """
    swapped = sorted(r.swapped.items())
    per_camera = {n: [f for f, cams in swapped if n in cams] for n in r.observations.cameras}
    return {"count": sum(len(v) for v in per_camera.values()), "frames": per_camera}


def _summary(
    model: BodyModel,
    cams: Sequence[Camera],
    r: TrialFit,
    settings: KeypointFitSettings,
    fps: float,
    height: float,
    height_source: str,
    timings: dict[str, float],
    mapping: dict[str, str],
    how: dict[str, str],
    kp_dir: Path,
    cam_path: Path,
) -> dict[str, Any]:
    names = [c.name for c in cams]
    reproj = r.reprojection_px
    frame_res = [
        fr
        for fr, ok in zip(r.frame_results, np.all(np.isfinite(r.x), axis=1), strict=True)
        if fr is not None and ok
    ]
    if r.trial_result is not None:
        main = r.trial_result
        sigma0, redundancy, iterations, rank_defect = (
            main.sigma0,
            main.redundancy,
            main.iterations,
            main.rank_defect,
        )
    else:
        sigma0 = float(np.sqrt(np.mean([fr.sigma0**2 for fr in frame_res]))) if frame_res else float("nan")
        redundancy = int(sum(fr.redundancy for fr in frame_res))
        iterations = int(max(fr.iterations for fr in frame_res)) if frame_res else 0
        rank_defect = int(sum(fr.rank_defect for fr in frame_res))
    per_cam_rms = {
        n: float(np.sqrt(np.nanmean(reproj[:, k] ** 2))) if np.isfinite(reproj[:, k]).any() else None
        for k, n in enumerate(names)
    }
    per_cam_median = {
        n: float(np.nanmedian(reproj[:, k])) if np.isfinite(reproj[:, k]).any() else None
        for k, n in enumerate(names)
    }
    n_obs = {n: int(np.isfinite(reproj[:, k]).sum()) for k, n in enumerate(names)}
    return {
        "software": "gaitfit",
        "software_version": gaitfit.__version__,
        "method": "per-frame weighted Gauss-Newton/LM fit of the leg model to 2D keypoints (Calow 2005, 6.7)"
        + (
            ", then one adjustment of all frames with segment lengths as common unknowns"
            if r.trial_result is not None
            else ""
        ),
        "sigma0": sigma0,
        "redundancy": redundancy,
        "iterations": iterations,
        "rank_defect": rank_defect,
        "residual_rms_px": per_cam_rms,
        "observations_per_camera": n_obs,
        "reprojection_px": {"median": float(np.nanmedian(reproj)), "per_camera": per_cam_median},
        "left_right_swaps": _swaps_summary(r),
        "frames": {
            "total": len(r.frames),
            "fitted": int(np.all(np.isfinite(r.x), axis=1).sum()),
            "failed": {str(k): v for k, v in sorted(r.failed.items())},
        },
        "fps": fps,
        "body_height_m": {"value": height, "source": height_source},
        "segment_lengths_m": {
            n: {
                "value": float(r.lengths[i]),
                "sd": float(r.lengths_sd[i]),
                "estimated": n in settings.estimate_lengths,
            }
            for i, n in enumerate(model.length_names)
        },
        "camera_mapping": {f: {"camera": c, "matched_by": how[f]} for f, c in mapping.items()},
        "settings": asdict(settings),
        "inputs": {
            "keypoints_dir": str(kp_dir),
            "keypoints_sha256": folder_sha256(kp_dir, "*.json"),
            "cameras": str(cam_path),
            "cameras_sha256": (
                folder_sha256(cam_path, "*.xml") if cam_path.is_dir() else files_sha256([cam_path])
            ),
            "model": model.source,
        },
    }
