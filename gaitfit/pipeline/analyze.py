"""``gaitfit analyze``: a trial folder (DESIGN §4) → results folder (DESIGN §5), from silhouettes.

Per frame: the camera images are segmented against their background, the cone-and-foot model's
contours are matched to the silhouettes along search rays, and the state is adjusted with one
scalar equation per contour point (6.13) — optionally together with the 2D keypoints. Starting
values come from the keypoint fit of the trial's ``keypoints/`` (or ``--keypoints``), or from an
``angles.csv`` (``--init``). The motion model of ch. 8 is a later issue (``--motion-model none``).
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import gaitfit
from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.camera import read_cameras
from gaitfit.errors import InputError, MeasurementError
from gaitfit.fit.contours import ContourFitSettings, contour_fit_frame, contour_observations, model_contours
from gaitfit.image import BackgroundModel, ColourSegmenter, open_trial_streams
from gaitfit.io.atomic import atomic_write_bytes
from gaitfit.io.images import png_bytes
from gaitfit.io.results import JOINT_NAMES, read_angles_csv, write_angles_csv, write_joints_csv, write_json
from gaitfit.pipeline.fit_keypoints import (
    RESULT_NAMES,
    FitKeypointsOptions,
    _refuse_existing_results,
    run_fit_keypoints,
)
from gaitfit.shape import cones_from_model, templates_from_model

__all__ = ["AnalyzeOptions", "run_analyze"]

log = logging.getLogger(__name__)

OBSERVATIONS = ("contours", "keypoints", "contours+keypoints")


@dataclass(frozen=True)
class AnalyzeOptions:
    """Options of ``gaitfit analyze`` (DESIGN §1)."""

    motion_model: str = "none"
    observations: str = "contours"
    keypoints_dir: str | Path | None = None
    init: str | Path | None = None
    overlay_frames: int = 3
    force: bool = False

    def __post_init__(self) -> None:
        if self.motion_model not in ("none", "fourier"):
            raise InputError(f"--motion-model: expected none or fourier, got {self.motion_model!r}")
        if self.motion_model == "fourier":
            raise InputError("--motion-model fourier: the motion model of ch. 8 is not built yet; use none")
        if self.observations not in OBSERVATIONS:
            raise InputError(
                f"--observations: expected one of {', '.join(OBSERVATIONS)}, got {self.observations!r}"
            )


def _trial(trial_dir: Path) -> dict[str, Any]:
    path = trial_dir / "trial.toml"
    if not path.exists():
        raise InputError(f"{trial_dir}: not a trial folder (no trial.toml)")
    try:
        return dict(tomllib.loads(path.read_text(encoding="utf-8")).get("trial", {}))
    except (tomllib.TOMLDecodeError, OSError) as exc:
        raise InputError(f"{path}: not a valid trial.toml ({exc})") from None


def _overlay(image: np.ndarray, points: np.ndarray, targets: np.ndarray) -> bytes:
    """Model contour points (green) and matched edge points (red) on the camera image, as PNG."""
    out = image.copy()
    for x, y in np.rint(points).astype(int):
        cv2.circle(out, (int(x), int(y)), 1, (0, 220, 0), -1)
    for x, y in np.rint(targets).astype(int):
        cv2.circle(out, (int(x), int(y)), 1, (255, 0, 0), -1)
    return png_bytes(out)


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
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    trial, out = Path(trial_dir), Path(out_dir)
    _refuse_existing_results(out, options.force)
    meta = _trial(trial)
    if options.observations == "keypoints":  # the keypoint fit alone is fit-keypoints
        kp = Path(options.keypoints_dir) if options.keypoints_dir else trial / "keypoints"
        return run_fit_keypoints(
            kp,
            trial / "cameras.toml",
            out,
            FitKeypointsOptions(
                fps=meta.get("fps"), height_m=meta.get("subject_height_m"), force=options.force
            ),
        )
    streams = open_trial_streams(trial)
    cams_by_name = read_cameras(trial / "cameras.toml")
    cameras = [cams_by_name[c] for c in streams.cameras]
    fps = float(streams.fps or meta.get("fps") or 0) or None
    if fps is None:
        raise InputError(f"{trial}: frame rate unknown (trial.toml [trial] fps)")
    backgrounds = {}
    for c in streams.cameras:
        png = trial / "background" / f"{c}.png"
        if png.exists():
            backgrounds[c] = BackgroundModel.from_images(
                [cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)]
            )
        else:
            backgrounds[c] = BackgroundModel.from_frames(streams[c].iter_frames())
    timings["read_s"] = time.perf_counter() - t0

    # starting values: the keypoint fit (with segment lengths), or a given angles.csv
    t1 = time.perf_counter()
    legs = load_model("legs")
    height = float(meta.get("subject_height_m") or 1.75)
    with tempfile.TemporaryDirectory() as tmp:
        kp_dir = Path(options.keypoints_dir) if options.keypoints_dir else trial / "keypoints"
        if options.init is None and not kp_dir.is_dir():
            raise InputError(
                f"{trial}: no keypoints/ for starting values; give --keypoints DIR or --init FILE"
            )
        kp_summary = None
        if kp_dir.is_dir():
            kp_summary = run_fit_keypoints(
                kp_dir, trial / "cameras.toml", tmp, FitKeypointsOptions(fps=fps, height_m=height)
            )
            x0 = read_angles_csv(Path(tmp) / "angles.csv", legs)["x"]
            lengths = np.array([kp_summary["segment_lengths_m"][n]["value"] for n in legs.length_names])
        if options.init is not None:
            x0 = read_angles_csv(options.init, legs)["x"]
            if kp_summary is None:
                lengths = lengths_from_height(legs, height)
    if x0.shape[0] != len(streams):
        source = options.init or kp_dir
        raise InputError(f"{source}: {x0.shape[0]} frames of starting values, the videos have {len(streams)}")
    timings["init_s"] = time.perf_counter() - t1

    model = load_model("legs_cones")
    cones = cones_from_model(model, lengths, height)
    templates = templates_from_model(model, height)
    settings = ContourFitSettings()
    use_keypoints = "keypoints" in options.observations
    keypoint_xy = None
    if use_keypoints:
        from gaitfit.io.keypoints import read_keypoints_dir
        from gaitfit.pipeline.fit_keypoints import candidates_from_sequences

        seqs = read_keypoints_dir(kp_dir)
        missing = [c for c in streams.cameras if c not in seqs]
        if missing:
            raise InputError(f"{kp_dir}: no keypoint folder for camera {missing[0]!r}")
        keypoint_xy = candidates_from_sequences([seqs[c] for c in streams.cameras])

    F, n = len(streams), len(model.dofs)
    x_all, sd_all = np.full((F, n), np.nan), np.full((F, n), np.nan)
    failed: dict[int, str] = {}
    rms = np.full((F, len(cameras)), np.nan)
    n_obs = np.zeros((F, len(cameras)), int)
    sigma0, redundancy, iterations = [], 0, 0
    overlay_at = set(np.linspace(0, F - 1, min(options.overlay_frames, F)).astype(int).tolist())
    overlays: dict[str, bytes] = {}
    segmenter = ColourSegmenter()
    seg_s = fit_s = 0.0
    for f, images in streams.frames():
        ts = time.perf_counter()
        masks = [segmenter.segment(images[c], backgrounds[c]).mask_.copy() for c in streams.cameras]
        seg_s += time.perf_counter() - ts
        start = (
            x0[f]
            if np.all(np.isfinite(x0[f]))
            else (x_all[f - 1] if f and np.all(np.isfinite(x_all[f - 1])) else None)
        )
        if start is None:
            failed[f] = "no starting values (the keypoint fit failed in this frame)"
            continue
        tf = time.perf_counter()
        kp = None
        if keypoint_xy is not None:
            people = keypoint_xy.people[f]
            kp_xy = np.stack(
                [p[0, :, :2] if len(p) else np.full((len(keypoint_xy.joints), 2), np.nan) for p in people]
            )
            kp_c = np.stack([p[0, :, 2] if len(p) else np.zeros(len(keypoint_xy.joints)) for p in people])
            kp = (kp_xy, kp_c)
        res, violations, info = contour_fit_frame(
            model,
            cones,
            cameras,
            masks,
            start,
            lengths,
            settings,
            templates=templates,
            keypoints=kp,
            return_info=True,
        )
        fit_s += time.perf_counter() - tf
        if res.rank_defect or res.status == "diverged" or not (res.success or info.converged):
            failed[f] = (
                res.message if not res.success else f"not converged after {info.rounds} rounds of edge search"
            )
        elif violations:
            failed[f] = "joint limit at convergence: " + "; ".join(str(v) for v in violations)
        else:
            x_all[f], sd_all[f] = res.x, res.sd
            sigma0.append(res.sigma0)
            redundancy += res.redundancy
            iterations = max(iterations, info.iterations)
            rms[f] = info.residual_rms_px
            n_obs[f] = info.n_found
        if f in overlay_at and np.all(np.isfinite(x_all[f])):
            obs = contour_observations(model, cones, cameras, masks, x_all[f], lengths, settings, templates)
            for k, c in enumerate(streams.cameras):
                cp = model_contours(
                    model, cones, cameras[k], x_all[f], lengths, settings.n_per_line, templates=templates
                )
                overlays[f"{c}_{f:06d}.png"] = _overlay(images[c], cp.p[cp.valid], obs[k].targets)
        if progress is not None:
            progress(f + 1, F)
    timings["segmentation_s"], timings["fit_s"] = seg_s, fit_s
    fitted = np.all(np.isfinite(x_all), axis=1)
    if not fitted.any():
        raise MeasurementError(
            f"{trial}: no frame could be fitted ({'; '.join(sorted(set(failed.values()))[:3])})"
        )

    frames = np.arange(F)
    joints = landmark_positions(model, x_all, lengths, JOINT_NAMES)
    summary = {
        "software": "gaitfit",
        "software_version": gaitfit.__version__,
        "method": f"per-frame fit of the cone-and-foot model to {options.observations} (Calow 2005, 6.13)",
        "sigma0": float(np.sqrt(np.mean(np.square(sigma0)))) if sigma0 else None,
        "redundancy": int(redundancy),
        "iterations": int(iterations),
        "rank_defect": int(sum("rank defect" in m for m in failed.values())),
        "residual_rms_px": {
            c: float(np.sqrt(np.nanmean(rms[:, k] ** 2))) if np.isfinite(rms[:, k]).any() else None
            for k, c in enumerate(streams.cameras)
        },
        "observations_per_camera": {c: int(n_obs[:, k].sum()) for k, c in enumerate(streams.cameras)},
        "frames": {
            "total": F,
            "fitted": int(fitted.sum()),
            "failed": {str(k): v for k, v in sorted(failed.items())},
        },
        "fps": fps,
        "observations": options.observations,
        "motion_model": options.motion_model,
        "starting_values": str(options.init) if options.init else f"keypoint fit of {kp_dir}",
        "segment_lengths_m": {nm: float(lengths[i]) for i, nm in enumerate(model.length_names)},
        "timings_s": timings,
    }
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out, prefix=".gaitfit-") as tmp:
        staged = Path(tmp)
        write_angles_csv(staged / "angles.csv", model, frames, fps, x_all, sd_all)
        write_joints_csv(staged / "joints.csv", frames, fps, joints)
        write_json(staged / "fit.json", summary)
        for name in RESULT_NAMES:
            os.replace(staged / name, out / name)
    (out / "overlays").mkdir(exist_ok=True)
    for name, png in overlays.items():
        atomic_write_bytes(out / "overlays" / name, png)
    return summary
