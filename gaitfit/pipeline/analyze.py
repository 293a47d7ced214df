"""``gaitfit analyze``: a trial folder (DESIGN §4) → results folder (DESIGN §5), from silhouettes.

Per frame: the camera images are segmented against their background, the cone-and-foot model's
contours are matched to the silhouettes along search rays, and the state is adjusted with one
scalar equation per contour point (6.13) — optionally together with the 2D keypoints — and the
motion model of ch. 8 adjusts all frames together (``--motion-model none``: per frame only).
Starting values come from the images alone (``--init auto``, ch. 9; the default when the trial
has no ``keypoints/``), from the keypoint fit of ``keypoints/`` (or ``--keypoints``), or from an
``angles.csv`` (``--init FILE``).
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

import gaitfit
from gaitfit.body import BodyModel, landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera, read_cameras
from gaitfit.camera.checks import check_cameras_clear_of_path, check_upright
from gaitfit.errors import InputError, MeasurementError
from gaitfit.fit.contour_model import model_contours
from gaitfit.fit.contour_rows import serial_variance_factor
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.correspondences import contour_observations
from gaitfit.fit.shape_fit import contour_fit_shape
from gaitfit.fit.keypoints import frame_subject
from gaitfit.gait.events import not_a_walk
from gaitfit.gait.normative import load_normative
from gaitfit.image import BackgroundModel, ColourSegmenter, IlluminationTracker, open_trial_streams
from gaitfit.image.image_files import read_image
from gaitfit.image.masks import MaskFolder
from gaitfit.init.manual import manual_phase
from gaitfit.io.atomic import RESULTS_FOLDER_ENTRIES
from gaitfit.io.exports import write_exports
from gaitfit.io.images import png_bytes
from gaitfit.io.publish import publish, staging
from gaitfit.io.results import JOINT_NAMES, read_angles_csv, write_angles_csv, write_joints_csv, write_json
from gaitfit.io.trial import read_trial
from gaitfit.pipeline.auto_stage import run_automatic_start, segment_whole
from gaitfit.pipeline.fit_keypoints import (
    FitKeypointsOptions,
    refuse_existing_results,
    run_fit_keypoints,
)
from gaitfit.pipeline.motion_fit import search_range
from gaitfit.pipeline.motion_stage import compare_per_frame, run_motion_model
from gaitfit.pipeline.options import AnalyzeOptions
from gaitfit.pipeline.outcomes import compute_outcomes, write_outcomes
from gaitfit.pipeline.uncertainty import (
    add_frame_disagreement,
    add_model_error,
    add_per_frame_jackknife,
    jackknife_summary,
    reported_lengths,
    uncertainty_warnings,
)
from gaitfit.pipeline.views import view_coverage
from gaitfit.pipeline.workers import (
    CHUNK,
    MAX_JOBS,
    FitContext,
    fit_frames,
    frame_jackknife,
    poor_fits,
    refit_poor_frames,
    unpack_masks,
    worker_pool,
)
from gaitfit.shape import cones_from_model, templates_from_model

__all__ = ["AnalyzeOptions", "run_analyze"]

log = logging.getLogger(__name__)

# cones that share their radii in the shape fit (4.12): left and right are one person
RADIUS_GROUPS = {"thigh": ("thigh_l", "thigh_r"), "shank": ("shank_l", "shank_r")}
TEMPLATE_GROUPS = {"foot": ("foot_l", "foot_r")}  # feet whose upper contour the shape fit estimates
SHAPE_LENGTHS = ("hip_half_width", "thigh", "shank")  # the lengths the shape fit estimates


def subject_boxes(
    model: BodyModel, cameras: Sequence[Camera], x: np.ndarray, lengths: np.ndarray, height_m: float
) -> list[tuple[int, int, int, int] | None]:
    """Image boxes (x0, y0, x1, y1) px that hold the whole subject at state x, one per camera.

    The projection of a body-sized box around the pelvis: ±0.8 m horizontally (arms swinging,
    a foot a step ahead), from 0.1 m below the floor to 1.2 body heights, plus 8 px. None
    for a camera the box reaches behind (segment the whole image there).
    """
    p = landmark_positions(model, x, lengths, ("pelvis",))[0]
    dx = np.array([-0.8, 0.8])
    corners = np.array(
        [[p[0] + a, p[1] + b, z] for a in dx for b in dx for z in (-0.1, 1.2 * height_m)], dtype=float
    )
    out: list[tuple[int, int, int, int] | None] = []
    for cam in cameras:
        if np.any(cam.world_to_camera(corners)[:, 2] <= 0.05):
            out.append(None)
            continue
        q = cam.project(corners)
        x0, y0 = np.floor(q.min(axis=0)).astype(int) - 8
        x1, y1 = np.ceil(q.max(axis=0)).astype(int) + 8
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cam.width), min(y1, cam.height)
        out.append((int(x0), int(y0), int(x1), int(y1)) if x1 > x0 and y1 > y0 else None)
    return out


def subject_keypoints(
    kp_dir: Path,
    cameras: Sequence[Camera],
    n_frames: int,
    model: BodyModel,
    x0: np.ndarray,
    lengths: np.ndarray,
    min_confidence: float,
) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """The subject's 2D keypoints (xy (K, J, 2), confidence (K, J)) per frame, for contours+keypoints.

    In every camera the person nearest the projection of the frame's starting state (the keypoint
    fit) is taken, and a camera whose left/right labels are swapped against it is corrected, as the
    keypoint fit does (:func:`gaitfit.fit.keypoints.frame_subject`).
    """
    from gaitfit.io.keypoints import read_keypoints_dir
    from gaitfit.pipeline.fit_keypoints import candidates_from_sequences

    seqs = read_keypoints_dir(kp_dir)
    missing = [c.name for c in cameras if c.name not in seqs]
    if missing:
        raise InputError(f"{kp_dir}: no keypoint folder for camera {missing[0]!r}")
    cand = candidates_from_sequences([seqs[c.name] for c in cameras])
    out: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n_frames
    for i, f in enumerate(cand.frames):
        if not 0 <= f < n_frames:
            continue
        predicted = None
        if np.all(np.isfinite(x0[f])):
            w = landmark_positions(model, x0[f], lengths, cand.joints)
            predicted = np.stack([cam.project(w) for cam in cameras])
        people = cand.people[i]
        xy, conf, flip = frame_subject(people, predicted, predicted, cameras, cand.joints, min_confidence)
        if flip.any():
            names = [cameras[k].name for k in np.flatnonzero(flip)]
            log.debug("frame %d: left/right labels exchanged in %s", f, names)
        out[f] = xy, conf
    return out


def _shape(
    model: BodyModel,
    cones: list,
    cameras: Sequence[Camera],
    masks: list[list[np.ndarray]],
    frames: list[int],
    xs: np.ndarray,
    lengths: np.ndarray,
    lengths_sd: np.ndarray,
    lengths_source: dict[str, str],
    settings: ContourFitSettings,
    templates: Sequence,
) -> tuple[dict[str, Any], np.ndarray, np.ndarray, list, list, dict[int, np.ndarray]]:
    """The shape fit (4.12) of analyze: fit.json entry, lengths, σ̂, cones, templates, jackknife.

    The last are the lengths' changes without each camera (:attr:`ShapeFit.lengths_jackknife`).

    Lengths the frames leave undetermined (named by the rank check) are dropped from the unknowns
    and kept as given; ``lengths_source`` is updated for those estimated.
    """
    free = list(SHAPE_LENGTHS)
    dropped: list[str] = []
    while True:
        sf = contour_fit_shape(
            model, cones, cameras, masks, xs, lengths, settings,
            templates=templates, free=free, radius_groups=RADIUS_GROUPS, template_groups=TEMPLATE_GROUPS,
        )  # fmt: skip
        drop = [nm for nm in free if nm in sf.result.undetermined]
        if not sf.result.rank_defect or not drop:
            break
        # e.g. a few frames of one pose do not fix the thigh length: keep its start value
        log.warning("shape fit: %s undetermined over frames %s; kept as given", ", ".join(drop), frames)
        dropped += drop
        free = [nm for nm in free if nm not in drop]
    summary: dict[str, Any] = {"frames": frames, "rounds": sf.rounds, "not_determined": dropped}
    if sf.result.rank_defect:
        log.warning(
            "shape fit: rank defect (%s); keeping the starting lengths and radii",
            ", ".join(sf.result.undetermined),
        )
        summary["status"] = f"rank defect ({', '.join(sf.result.undetermined)}); not used"
        return summary, lengths, lengths_sd, cones, list(templates), {}
    summary.update(
        status="estimated",
        sigma0=float(sf.result.sigma0),
        radii_m={g: {"r_o": r[0], "r_u": r[1], "sd": list(sf.radii_sd[g])} for g, r in sf.radii.items()},
        foot_upper_contour_m={
            g: {"control_points": c, "sd": sf.control_points_sd[g]} for g, c in sf.control_points.items()
        },
    )
    lengths_source.update({nm: "shape fit" for nm in sf.free})
    lengths_sd = np.where(sf.lengths_sd > 0, sf.lengths_sd, lengths_sd)
    return summary, sf.lengths, lengths_sd, list(sf.cones), list(sf.templates), sf.lengths_jackknife


def start_mode(init: str | Path | None, kp_dir: Path, kp_given: bool = False) -> str:
    """Where the starting values come from: ``auto``, ``manual``, ``keypoints`` or ``file``.

    ``--init auto`` or no ``--init`` and no keypoint folder: the images alone (ch. 9); a ``.toml``
    file: the images with the heel strikes marked in it (``manual``, 9.4.1); no ``--init`` and a
    keypoint folder: the keypoint fit; otherwise an ``angles.csv`` (``file``).

    Raises
    ------
    InputError
        ``--init`` names a file that does not exist, or ``--keypoints`` (``kp_given``) a folder.
    """
    if kp_given and not kp_dir.is_dir():
        raise InputError(f"{kp_dir}: --keypoints: no such folder")
    if init is not None and str(init) == "auto":
        return "auto"
    if init is None:
        return "keypoints" if kp_dir.is_dir() else "auto"
    if not Path(init).is_file():
        raise InputError(f"{init}: --init expects auto, a heel-strike .toml or an angles.csv; no such file")
    return "manual" if Path(init).suffix.lower() == ".toml" else "file"


def _read_background(path: Path, camera: Camera) -> np.ndarray:
    """A trial's ``background/<cam>.png`` as RGB (H, W, 3), checked against the camera's size."""
    try:
        image = read_image(path, camera.name)
    except InputError:
        what = f"the empty-scene image of camera {camera.name}"
        raise InputError(f"{path}: not a readable image ({what})") from None
    h, w = image.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise InputError(
            f"{path}: {w}×{h} px, but camera {camera.name} is {camera.width}×{camera.height} px "
            "in cameras.toml"
        )
    return image


def _overlay(image: np.ndarray, points: np.ndarray, targets: np.ndarray, min_height: int = 360) -> bytes:
    """Model contour points (green) and matched edge points (red) on the camera image, as PNG.

    The image is cropped to the subject (the box of the points inside the image with a margin of a
    quarter of its size; the whole image when none is) and enlarged by a whole factor to at least
    ``min_height`` px, so the contours stay legible when the subject is small in the picture.
    """
    h, w = image.shape[:2]
    pts = np.concatenate([points.reshape(-1, 2), targets.reshape(-1, 2)])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)]  # out of view
    x0, y0, x1, y1 = 0, 0, w, h
    if len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.25 * (hi - lo) + 20.0
        x0, y0 = (int(max(0, np.floor(v))) for v in lo - pad)
        x1, y1 = int(min(w, np.ceil(hi[0] + pad[0]))), int(min(h, np.ceil(hi[1] + pad[1])))
    crop = image[y0:y1, x0:x1]
    k = max(1, int(np.ceil(min_height / max(1, crop.shape[0]))))
    out = cv2.resize(crop, (crop.shape[1] * k, crop.shape[0] * k), interpolation=cv2.INTER_LINEAR)
    r = max(1, k)
    for colour, p in (((0, 220, 0), points), ((255, 0, 0), targets)):
        for x, y in np.rint((p.reshape(-1, 2) - (x0, y0) + 0.5) * k - 0.5).astype(int):
            cv2.circle(out, (int(x), int(y)), r, colour, -1)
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
    refuse_existing_results(out, options.force)
    meta = read_trial(trial)
    normative = load_normative()  # a bad $GAITFIT_NORMATIVE fails now, not after the fit
    if options.observations == "keypoints":  # the keypoint fit alone is fit-keypoints
        kp = Path(options.keypoints_dir) if options.keypoints_dir else trial / "keypoints"
        kp_options = FitKeypointsOptions(fps=meta.fps, height_m=meta.subject_height_m, force=options.force)
        return run_fit_keypoints(kp, trial / "cameras.toml", out, kp_options)
    cams_by_name = read_cameras(trial / "cameras.toml")
    sizes = {n: (c.width, c.height) for n, c in cams_by_name.items()}
    streams = open_trial_streams(trial, sizes=sizes, sizes_from=f"{trial / 'cameras.toml'} says")
    missing = [c for c in streams.cameras if c not in cams_by_name]
    if missing:
        raise InputError(
            f"{trial / 'cameras.toml'}: no camera {missing[0]!r}, which has a video in {trial / 'video'} "
            f"(the file has {', '.join(cams_by_name) or 'none'})"
        )
    cameras = [cams_by_name[c] for c in streams.cameras]
    check_upright(cameras, str(trial / "cameras.toml"))
    fps = float(streams.fps or meta.fps or 0) or None
    if fps is None:
        raise InputError(f"{trial}: frame rate unknown (trial.toml [trial] fps)")
    if options.motion_model == "fourier":  # fail before the work, not after
        names = load_model("legs").dof_names
        unknown = [c for c in options.motion.cyclic if c not in names] or (
            [] if options.motion.cyclic else [""]
        )
        if unknown:
            raise InputError(f"--cyclic: {unknown[0]!r} is not a DOF of {', '.join(names)}")
        search_range(len(streams), fps, options.motion)
    backgrounds = {}
    for cam in cameras:  # every given background is checked before any is modelled
        png = trial / "background" / f"{cam.name}.png"
        if png.exists():
            backgrounds[cam.name] = _read_background(png, cam)
    for cam in cameras:
        if cam.name in backgrounds:
            backgrounds[cam.name] = BackgroundModel.from_images([backgrounds[cam.name]])
        else:
            backgrounds[cam.name] = BackgroundModel.from_frames(streams[cam.name].iter_frames())
    # silhouettes given instead of segmented (--masks): every file checked now, before the work
    given = MaskFolder(options.masks_dir, cameras, len(streams)) if options.masks_dir is not None else None
    timings["read_s"] = time.perf_counter() - t0

    # starting values: the keypoint fit (with segment lengths), a given angles.csv, or the images
    # alone (--init auto, the default without keypoints: ch. 9)
    t1 = time.perf_counter()
    legs = load_model("legs")
    model = load_model("legs_cones")
    F, K = len(streams), len(cameras)
    kp_dir = Path(options.keypoints_dir) if options.keypoints_dir else trial / "keypoints"
    start = start_mode(options.init, kp_dir, options.keypoints_dir is not None)
    images_only = start in ("auto", "manual")
    manual = manual_phase(options.init, F, fps) if start == "manual" else None  # bad marks fail now
    if images_only and "keypoints" in options.observations and not kp_dir.is_dir():
        raise InputError(f"{trial}: --observations {options.observations} needs keypoints; no {kp_dir}")
    overlay_at = set(np.linspace(0, F - 1, min(options.overlay_frames, F)).astype(int).tolist())
    shapes = [(cam.height, cam.width) for cam in cameras]
    auto = seg = None
    height = float(meta.subject_height_m or 1.75)
    if images_only:
        # nothing is known of the subject: every image is segmented whole, the heads are found
        seg = segment_whole(streams, backgrounds, overlay_at,
                            None if progress is None else (lambda d: progress(d, 2 * F)), given)  # fmt: skip
        timings["segmentation_s"], timings["heads_s"] = seg.seconds, seg.head_seconds
        t1 = time.perf_counter()
        auto = run_automatic_start(str(trial), model, cameras, seg, fps, meta.subject_height_m, manual)
        x0, lengths, height = auto.x, auto.lengths, auto.height_m
        lengths_sd = np.zeros(len(legs.length_names))
        where = auto.summary["body_height_m"]["source"]
        lengths_source = {n: f"body height ({where})" for n in legs.length_names}
    else:
        with tempfile.TemporaryDirectory() as tmp:
            kp_summary = None
            if start == "keypoints" or kp_dir.is_dir():
                kp_summary = run_fit_keypoints(
                    kp_dir, trial / "cameras.toml", tmp, FitKeypointsOptions(fps=fps, height_m=height)
                )
                x0 = read_angles_csv(Path(tmp) / "angles.csv", legs)["x"]
                kp_lengths = kp_summary["segment_lengths_m"]
                lengths = np.array([kp_lengths[n]["value"] for n in legs.length_names])
                lengths_sd = np.array([kp_lengths[n].get("sd") or 0.0 for n in legs.length_names])
                lengths_source = {
                    n: kp_lengths[n].get("estimated_in", "keypoint fit") for n in legs.length_names
                }
            if start == "file":
                x0 = read_angles_csv(options.init, legs)["x"]
                if kp_summary is None:
                    lengths = lengths_from_height(legs, height)
                    lengths_sd = np.zeros(len(legs.length_names))
                    lengths_source = {n: "body height" for n in legs.length_names}
    if x0.shape[0] != F:
        source = options.init or kp_dir
        raise InputError(f"{source}: {x0.shape[0]} frames of starting values, the videos have {F}")
    timings["init_s"] = time.perf_counter() - t1
    # the subject's path is known now: a camera standing on it is a calibration error, not a pose
    pelvis = landmark_positions(legs, x0, lengths, ("pelvis",))[:, 0]  # nan where no start
    check_cameras_clear_of_path(cameras, pelvis, str(trial / "cameras.toml"))

    cones = cones_from_model(model, lengths, height)
    templates = templates_from_model(model, height)
    settings = ContourFitSettings(floor_sd_m=options.floor_sd_m)
    use_keypoints = "keypoints" in options.observations
    kp_all: list[tuple[np.ndarray, np.ndarray] | None] = [None] * F
    if use_keypoints:
        kp_all = subject_keypoints(kp_dir, cameras, F, legs, x0, lengths, settings.keypoints.min_confidence)

    if seg is not None:
        packed, overlay_images = seg.packed, seg.overlay_images
    else:
        # pass 1: segmentation of every camera image inside the subject's box, masks kept bit-packed
        t2 = time.perf_counter()
        overlay_images = {}
        packed = []
        segmenter = ColourSegmenter()
        light = {c: IlluminationTracker(backgrounds[c]) for c in streams.cameras}
        for f, images in streams.frames():
            boxes = (
                subject_boxes(legs, cameras, x0[f], lengths, height)
                if np.all(np.isfinite(x0[f]))
                else [None] * K
            )
            row = []
            for k, c in enumerate(streams.cameras):
                if given is not None:
                    mask = given.mask(f, k)
                else:
                    mask = segmenter.segment(images[c], light[c].model, roi=boxes[k]).mask_
                    light[c].update(images[c], mask, boxes[k])
                row.append(np.packbits(mask))
            packed.append(row)
            if f in overlay_at:
                overlay_images[f] = {c: images[c] for c in streams.cameras}
            if progress is not None:
                progress(f + 1, 2 * F)
        timings["segmentation_s"] = time.perf_counter() - t2

    # segment lengths and cone radii from a few frames spread over the trial (4.12), then the
    # per-frame fits; one pool of workers for both
    n = len(model.dofs)
    jobs = min(options.jobs or (os.cpu_count() or 1), max(1, -(-F // CHUNK)), MAX_JOBS)
    context = FitContext(model, tuple(cameras), settings, shapes, packed, kp_all)
    pool_of = worker_pool(jobs, context, options.start_method)
    with threadpool_limits(limits=1, user_api="blas"), pool_of as pool:
        t3 = time.perf_counter()
        shape_summary = None
        length_shifts: dict[int, np.ndarray] = {}
        starts_ok = np.flatnonzero(np.all(np.isfinite(x0), axis=1))
        if options.estimate_shape and starts_ok.size >= 3:
            pick = np.linspace(0, starts_ok.size - 1, min(options.shape_frames, starts_ok.size)).astype(int)
            sel = starts_ok[np.unique(pick)].tolist()
            # each chosen frame on its own (a failed one does not start from a neighbour)
            fits = fit_frames(pool, cones, templates, lengths, sel, x0, chunk=1)
            used = [f for f in sel if fits[f].failure is None]
            poor = poor_fits({f: fits[f] for f in used})
            if poor:  # a local minimum would take the lengths with it
                log.info("shape fit: frames %s left out, their fits explain the contours poorly", poor)
                used = [f for f in used if f not in poor]
            if len(used) >= 3:
                xs = np.array([fits[f].x for f in used])
                shape_summary, lengths, lengths_sd, cones, templates, length_shifts = _shape(
                    model, cones, cameras, [unpack_masks(packed[f], shapes) for f in used], used, xs,
                    lengths, lengths_sd, lengths_source, settings, templates,
                )  # fmt: skip
        timings["shape_s"] = time.perf_counter() - t3

        t4 = time.perf_counter()
        results = fit_frames(
            pool, cones, templates, lengths, range(F), x0,
            progress=(lambda d: progress(F + d, 2 * F)) if progress is not None else None,
        )  # fmt: skip
        results, refitted = refit_poor_frames(pool, cones, templates, lengths, results)
        if refitted:
            log.info("per-frame fits: frames %s fitted again from their neighbours' fits", list(refitted))
        timings["fit_s"] = time.perf_counter() - t4
        rho, factor = serial_variance_factor(
            [fr.serial for _, fr in sorted(results.items()) if fr.failure is None]
        )
        seq, motion_summary, frame_jk = None, None, None
        if options.motion_model == "none" and K >= 3:  # the per-frame fits' camera jackknife
            t_jk = time.perf_counter()
            frame_jk = frame_jackknife(pool, model, cones, templates, lengths, results, length_shifts)
            timings["jackknife_s"] = time.perf_counter() - t_jk
        if options.motion_model == "fourier":
            t5 = time.perf_counter()
            x_frames = np.full((F, n), np.nan)
            for f, fr in results.items():
                if fr.failure is None:
                    x_frames[f] = fr.x
            seq = run_motion_model(
                pool, model, cones, templates, lengths, x_frames, fps, options.motion, float(np.sqrt(factor)),
                lengths_sd, length_shifts,
            )  # fmt: skip
            motion_summary = seq.summary
            timings["sequence_s"] = time.perf_counter() - t5
    x_all, sd_all = np.full((F, n), np.nan), np.full((F, n), np.nan)
    failed: dict[int, str] = {}
    rms = np.full((F, K), np.nan)
    n_obs = np.zeros((F, K), int)
    sigma0, redundancy, iterations = [], 0, 0
    for f, fr in sorted(results.items()):
        if fr.failure is not None:
            failed[f] = fr.failure
            continue
        x_all[f], sd_all[f] = fr.x, fr.sd
        sigma0.append(fr.sigma0)
        redundancy += fr.redundancy
        iterations = max(iterations, fr.iterations)
        rms[f] = fr.rms
        n_obs[f] = fr.n_found
    sd_all *= np.sqrt(factor)
    uncertainty = {
        "residual_serial_correlation": rho,
        "sd_inflation": float(np.sqrt(factor)),
        "note": "σ̂ from the rows times sqrt((1 + ρ)/(1 − ρ)), ρ the lag-one correlation of the "
        "contour residuals along each line (docs/motion-model.md)",
    }
    if frame_jk:  # per-frame mode: the scatter of the fits with each camera left out, in quadrature
        sd_all = add_per_frame_jackknife(uncertainty, model, sd_all, frame_jk)
    phase = None
    per_frame_failed = failed
    if seq is not None and motion_summary is not None:
        rho_s, factor_s = serial_variance_factor(seq.serial)
        sd_seq = seq.sd * np.sqrt(factor_s)
        uncertainty.update(residual_serial_correlation=rho_s, sd_inflation=float(np.sqrt(factor_s)))
        # the precision of the two (R10.3): the σ̂ of their rows, before the jackknife
        motion_summary["per_frame_vs_sequence"] = compare_per_frame(model, x_all, sd_all, seq.x, sd_seq)
        if seq.sd_jackknife is not None:  # errors shared by the frames but not by the views (docs)
            sd_rows = sd_seq
            sd_seq = np.sqrt(sd_rows**2 + seq.sd_jackknife**2)
            uncertainty.update(
                camera_jackknife=jackknife_summary(model, sd_rows, seq.sd_jackknife),
                note="σ̂ = sqrt(σ̂_rows² + σ̂_jackknife²): σ̂ from the rows times sqrt((1 + ρ)/(1 − ρ)), ρ the "
                "lag-one correlation of the contour residuals along each line, and the scatter of the "
                "solutions with one camera left out in turn (docs/motion-model.md)",
            )
        else:  # no jackknife (fewer than three cameras): the frames' disagreement stands in
            sd_seq = add_frame_disagreement(uncertainty, model, sd_seq, x_all, seq.x)
        x_all, sd_all, phase = seq.x.copy(), sd_seq, seq.phase.copy()
        if seq.lengths_estimated and seq.lengths is not None and seq.lengths_sd is not None:
            lengths = seq.lengths.copy()
            for nm in seq.lengths_estimated:
                i = model.length_index(nm)
                lengths_sd[i] = seq.lengths_sd[i] * np.sqrt(factor_s)
                lengths_source[nm] = "sequence adjustment"
        sigma0, redundancy = [seq.sigma0], seq.redundancy
        iterations = motion_summary["iterations"]
        rms[:], n_obs[:] = np.nan, 0
        failed = {}
        for f, nb in enumerate(seq.frame_blocks):
            if nb is None or not nb.group_ss:
                failed[f] = "no contour observations in any camera"
                continue
            for k, (ss, c) in nb.group_ss.items():
                rms[f, k], n_obs[f, k] = np.sqrt(ss / c), c
        for f in failed:  # a state the model interpolates is not a measurement of that frame
            x_all[f], sd_all[f], phase[f] = np.nan, np.nan, np.nan
    sd_all = add_model_error(uncertainty, model, sd_all)

    def masks_of(f: int) -> list[np.ndarray]:
        return unpack_masks(packed[f], shapes)

    overlays: dict[str, bytes] = {}
    for f, images in overlay_images.items():
        if not np.all(np.isfinite(x_all[f])):
            continue
        obs = contour_observations(model, cones, cameras, masks_of(f), x_all[f], lengths, settings, templates)
        for k, c in enumerate(streams.cameras):
            cp = model_contours(
                model, cones, cameras[k], x_all[f], lengths, settings.n_per_line, templates=templates
            )
            overlays[f"{c}_{f:06d}.png"] = _overlay(images[c], cp.p[cp.valid], obs[k].targets)
    fitted = np.all(np.isfinite(x_all), axis=1)
    if not fitted.any():
        raise MeasurementError(
            f"{trial}: no frame could be fitted ({'; '.join(sorted(set(failed.values()))[:3])})"
        )

    frames = np.arange(F)
    joints = landmark_positions(model, x_all, lengths, JOINT_NAMES)
    views = view_coverage(model, cameras, x_all, lengths, height)
    summary = {
        "software": "gaitfit",
        "software_version": gaitfit.__version__,
        "method": (
            f"sequence adjustment with the Fourier motion model (Calow 2005, 8.14, 8.25) of the "
            f"cone-and-foot model fitted to {options.observations} (6.13)"
            if seq is not None
            else f"per-frame fit of the cone-and-foot model to {options.observations} (Calow 2005, 6.13)"
        ),
        "sigma0": float(np.sqrt(np.mean(np.square(sigma0)))) if sigma0 else None,
        "redundancy": int(redundancy),
        "iterations": int(iterations),
        "rank_defect": (
            len(seq.undetermined)
            if seq is not None
            else int(sum("rank defect" in m for m in failed.values()))
        ),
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
        "motion": motion_summary,
        "per_frame_failed": {str(k): v for k, v in sorted(per_frame_failed.items())},
        "per_frame_refitted": refitted,
        "fps": fps,
        "observations": options.observations,
        "silhouettes": "segmented" if given is None else f"given: {given.root}",
        "motion_model": options.motion_model,
        "starting_values": {
            "auto": "automatic from the images (ch. 9): head track, Gabor phase, mean gait",
            "manual": f"from the images with the heel strikes of {options.init} (ch. 9.4.1), mean gait",
            "keypoints": f"keypoint fit of {kp_dir}",
            "file": str(options.init),
        }[start],
        "initialisation": dict(auto.summary) if auto is not None else None,
        "segment_lengths_m": reported_lengths(model, lengths, lengths_sd, lengths_source),
        "shape_fit": shape_summary,
        "floor_contact_sd_m": options.floor_sd_m,
        "uncertainty": uncertainty,
        "views": views.summary(),
        "warnings": uncertainty_warnings(seq, K, bool(frame_jk)) + views.warnings(model, sd_all),
        "jobs": jobs,
        "timings_s": timings,
    }
    for w in summary["warnings"]:
        log.warning("%s", w)
    t_out = time.perf_counter()
    outcomes = compute_outcomes(model, lengths, frames, fps, x_all, sd_all, phase, joints,
                                normative_path=normative.path if normative else None)  # fmt: skip
    timings["outcomes"] = time.perf_counter() - t_out
    odd = not_a_walk(outcomes.spatiotemporal)
    if odd is not None:  # a seated subject is measured, not passed off as a walk
        summary["warnings"].append(odd)
        log.warning("%s", odd)
    if auto is not None:  # the Gabor cadence against the measured one (ch. 10.4.1)
        summary["initialisation"]["cadence_after_fit_steps_per_min"] = outcomes.spatiotemporal.get(
            "cadence_steps_per_min"
        )
    summary["trial"] = {"path": str(trial.resolve()), "name": meta.name}
    refuse_existing_results(out, options.force)  # again: another run may have written there since
    with staging(out) as staged:
        # the complete set (files and overlays/) first, then swapped in for the earlier one
        write_angles_csv(staged / "angles.csv", model, frames, fps, x_all, sd_all, phase)
        write_joints_csv(staged / "joints.csv", frames, fps, joints)
        write_outcomes(staged, outcomes)
        write_exports(
            staged, model=model, lengths=lengths, fps=fps, frames=frames, x=x_all, joints=joints,
            joint_names=JOINT_NAMES, events=outcomes.events,
        )  # fmt: skip
        shutil.copyfile(trial / "cameras.toml", staged / "cameras.toml")
        write_json(staged / "fit.json", summary)
        if overlays:
            (staged / "overlays").mkdir()
            for name, png in overlays.items():
                (staged / "overlays" / name).write_bytes(png)
        publish(staged, out, RESULTS_FOLDER_ENTRIES)
    return summary
