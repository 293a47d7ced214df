"""``gaitfit synth``: a synthetic multi-camera walking trial with known truth (DESIGN §4).

The motion (a normative mean gait, or a recording fitted with the leg model) poses a skinned
whole-body mesh — deliberately not the cone model the analysis fits (ch. 10.2 c) — which is
rendered into every camera of the rig over a ray-cast room, with a soft shadow, sensor noise and
H.264 compression. The trial folder gets the videos, the empty-scene images, ``cameras.toml``,
``trial.toml``, detector-like keypoints and ``ground_truth/`` (angles, joints, events,
spatio-temporal parameters and the true silhouettes).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

import gaitfit
from gaitfit.body import BodyModel, landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera, read_cameras, write_cameras_toml
from gaitfit.camera.checks import check_cameras_clear_of_path, check_upright
from gaitfit.errors import InputError
from gaitfit.io.atomic import TRIAL_FOLDER_ENTRIES, atomic_write_bytes, check_output_folder
from gaitfit.io.images import png_bytes
from gaitfit.io.keypoints import write_openpose_folder
from gaitfit.io.publish import publish, staging
from gaitfit.io.results import JOINT_NAMES, write_angles_csv, write_events_csv, write_joints_csv, write_json
from gaitfit.io.trial import Trial, write_trial
from gaitfit.io.video import ImageFolderWriter, VideoWriter
from gaitfit.synth.detector import DetectorErrors, body25_points, detect, visible_points
from gaitfit.synth.scene import (
    LIGHT_DIR,
    Room,
    SensorSettings,
    apply_sensor,
    background_image,
    check_rig_sees_walkway,
    default_rig,
    paint_belt,
    shadow_vertices,
)

if TYPE_CHECKING:
    from gaitfit.render import Rendering
    from gaitfit.shape import SkinnedMesh
    from gaitfit.synth.backgrounds import RealBackgrounds
    from gaitfit.synth.motion import MotionTrack

__all__ = ["HEAD_CENTRE", "SynthOptions", "SynthResult", "full_body_states", "synthesize"]

HEAD_CENTRE = 0.72
"""The head centre of ``ground_truth/head.csv`` as a fraction of the way from the neck (shoulder
level) to the top of the head: the middle of the skull in the synthetic body mesh."""

log = logging.getLogger(__name__)

#: The mean gait's subject height (m) when none is given.
DEFAULT_HEIGHT_M = 1.75


@dataclass(frozen=True)
class SynthOptions:
    """Options of ``gaitfit synth`` (DESIGN §1)."""

    n_cameras: int = 4
    rig: str | Path | None = None
    backgrounds: str | None = None  # a pattern with {cam}: the rig's real empty-scene footage
    frames: int = 60
    fps: float | None = None
    width: int = 640
    height: int = 480
    motion: str | Path | None = None
    start: int = 0
    direction: float = 1.0
    subject_height_m: float | None = None  # None: 1.75 m for the mean gait, a recording's own height
    seed: int = 0
    noise: float = 1.0
    overground: bool | None = None
    detector: DetectorErrors = field(default_factory=DetectorErrors)
    crf: int = 20
    lossless: bool = False
    force: bool = False
    speed_m_s: float | None = None
    cadence_steps_per_min: float | None = None
    step_width_m: float = 0.1
    motion_blur: bool = False

    def __post_init__(self) -> None:
        if self.frames < 2:
            raise InputError(f"--frames: need at least 2 frames, got {self.frames}")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"--fps: must be a number > 0, got {self.fps}")
        if self.width < 16 or self.height < 16 or self.width % 2 or self.height % 2:
            raise InputError(
                f"--width/--height: even sizes of at least 16 px, got {self.width}×{self.height}"
            )
        if self.direction not in (1.0, -1.0):
            raise InputError(f"--direction: +x or -x, got {self.direction}")
        if self.subject_height_m is not None and not 0.5 <= self.subject_height_m <= 2.8:
            raise InputError(f"--subject-height: a body height in metres, got {self.subject_height_m}")
        if self.start < 0:
            raise InputError(f"--start: must be ≥ 0, got {self.start}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise InputError(f"--noise: must be ≥ 0, got {self.noise}")
        for flag, value in (("--speed", self.speed_m_s), ("--cadence", self.cadence_steps_per_min)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"{flag}: must be a number > 0, got {value}")
        if not (math.isfinite(self.step_width_m) and 0 <= self.step_width_m < 0.5):
            raise InputError(f"--step-width: metres in [0, 0.5), got {self.step_width_m}")
        if self.backgrounds is not None and self.rig is None:
            raise InputError("--backgrounds: needs --rig (the footage belongs to a real rig's cameras)")


@dataclass(frozen=True)
class SynthResult:
    """What :func:`synthesize` wrote: the folder, the cameras, the truth and the timings."""

    folder: Path
    cameras: tuple[Camera, ...]
    fps: float
    x: NDArray  # (F, 12) legs-model states of the truth
    lengths: NDArray  # legs-model lengths (m)
    timings_s: dict[str, float]


def full_body_states(full: BodyModel, x_legs: NDArray, n_leg_dofs: int) -> NDArray:
    """Full-body states (F, n) from leg states: arms swing against the opposite leg, trunk upright."""
    x = np.tile(full.default_state(), (len(x_legs), 1))
    x[:, :n_leg_dofs] = x_legs
    x[:, full.dof_index("trunk_flex")] = math.radians(3.0)
    for side, other in (("l", "r"), ("r", "l")):
        hip = x_legs[:, full.dof_index(f"hip_flex_{other}")]
        x[:, full.dof_index(f"shoulder_flex_{side}")] = 0.55 * (hip - math.radians(8.0))
        x[:, full.dof_index(f"elbow_flex_{side}")] = math.radians(18.0) + 0.3 * np.clip(hip, 0.0, None)
    return np.clip(x, full.lower, full.upper)


def _motion(opts: SynthOptions) -> MotionTrack:
    if opts.motion is None:
        from gaitfit.synth.mean_gait import mean_gait

        fps = opts.fps or 50.0
        return mean_gait(
            opts.frames,
            fps,
            speed_m_s=opts.speed_m_s,
            cadence_steps_per_min=opts.cadence_steps_per_min,
            step_width_m=opts.step_width_m,
            height_m=opts.subject_height_m or DEFAULT_HEIGHT_M,
            direction=1 if opts.direction > 0 else -1,
            seed=opts.seed,
        )
    from gaitfit.synth.motion import load_motion

    track = load_motion(
        opts.motion,
        start=opts.start,
        n_frames=opts.frames,
        fps=opts.fps,
        direction=1 if opts.direction > 0 else -1,
        overground=opts.overground,
        height_m=opts.subject_height_m,
    )
    return track


def _state_at(x: NDArray, t: float) -> NDArray:
    """State at fractional frame ``t`` (clipped to the trial), linear between frames."""
    t = min(max(t, 0.0), len(x) - 1.0)
    i = min(int(t), len(x) - 2) if len(x) > 1 else 0
    a = t - i
    return x[i] if len(x) == 1 else (1 - a) * x[i] + a * x[i + 1]


def _preview(
    frames_by_camera: dict[str, list[NDArray]], names: Sequence[str], labels: Sequence[int]
) -> NDArray:
    """Contact sheet: rows = frames, columns = cameras, at half size, with labels."""
    rows = []
    for r, label in enumerate(labels):
        tiles = []
        for name in names:
            img = cv2.resize(frames_by_camera[name][r], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
            cv2.putText(
                img,
                f"{name} frame {label}",
                (6, 16),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
            tiles.append(img)
        rows.append(np.hstack(tiles))
    return np.vstack(rows)


def synthesize(
    out: str | Path, opts: SynthOptions = SynthOptions(), progress: Callable[[int, int], None] | None = None
) -> SynthResult:
    """Render a synthetic trial into the folder ``out`` (see the module docstring).

    The stages: the motion and its full-body states (:func:`_walker`) → the rig (:func:`_rig`) →
    the room and its empty-scene images (:func:`_scene`) → the frames of every camera
    (:func:`_render_frames`) → detector-like keypoints → the ground truth
    (:func:`_write_ground_truth`) → ``cameras.toml``, ``trial.toml`` and the preview
    (:func:`_write_trial_files`). Everything is written into a staging folder inside ``out`` and
    swapped in at the end: an error or Ctrl-C half way leaves an earlier trial as it was
    (:mod:`gaitfit.io.publish`). One random generator seeded with ``opts.seed`` gives the sensor
    noise of every frame and then the detector errors, in that order.

    Raises
    ------
    InputError
        Bad options, an unreadable or unsuitable motion file, a rig that sees nothing of the
        walkway, or an existing trial in ``out`` without ``force``.
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    final = check_output_folder(out)
    if final.exists() and any(final.iterdir()) and not opts.force:
        what = "a trial exists" if (final / "trial.toml").exists() else "the folder is not empty"
        raise InputError(f"{final}: {what}; use --force to overwrite")
    rng = np.random.default_rng(opts.seed)
    walker = _walker(opts)
    timings["motion_s"] = time.perf_counter() - t0
    scene = _scene(opts, _rig(opts, walker.pelvis), walker, timings)
    cameras = scene.cameras
    with staging(final) as root:
        for sub in ("video", "background", "ground_truth"):
            (root / sub).mkdir(parents=True, exist_ok=True)
        for c in cameras:
            atomic_write_bytes(root / "background" / f"{c.name}.png", png_bytes(scene.backgrounds[c.name]))
            (root / "ground_truth" / "masks" / c.name).mkdir(parents=True, exist_ok=True)
            (root / "keypoints" / c.name).mkdir(parents=True, exist_ok=True)
        frames = _render_frames(root, opts, walker, scene, rng, progress)
        timings["render_s"] = frames.render_s
        for c in cameras:  # detector-like keypoints (BODY_25 JSON, one file per frame and camera)
            det = detect(c, frames.body25, opts.detector, rng, visible=frames.visible[c.name])
            write_openpose_folder(root / "keypoints" / c.name, c.name, range(walker.n_frames), det)
        events_check = _write_ground_truth(root / "ground_truth", walker)
        _write_trial_files(root, final.name, opts, walker, scene, events_check, frames)
        publish(root, final, TRIAL_FOLDER_ENTRIES)
    timings["total_s"] = time.perf_counter() - t0
    log.info(
        "synthesised %d frames × %d cameras in %.1f s (render %.1f s)",
        walker.n_frames,
        len(cameras),
        timings["total_s"],
        frames.render_s,
    )
    track = walker.track
    return SynthResult(final, tuple(cameras), track.fps, track.x, track.lengths, timings)


@dataclass(frozen=True)
class _Walker:
    """The motion as it is rendered: the track, both models, the full-body states and lengths."""

    track: MotionTrack
    legs: BodyModel
    full: BodyModel
    x_full: NDArray  # (F, n_full) full-body states
    lengths_full: NDArray  # full-body segment lengths (m)

    @property
    def n_frames(self) -> int:
        return len(self.track.x)

    @property
    def pelvis(self) -> NDArray:
        """The pelvis path (F, 3), m."""
        return self.x_full[:, :3]


def _walker(opts: SynthOptions) -> _Walker:
    """The motion of ``opts`` on the leg model, with the arms and lengths of the full body added."""
    track = _motion(opts)
    legs = load_model("legs")
    full = load_model("full_body")
    x_full = full_body_states(full, track.x, len(legs.dofs))
    lengths_full = lengths_from_height(full, track.height_m)
    for i, name in enumerate(legs.length_names):
        lengths_full[full.length_index(name)] = track.lengths[i]
    return _Walker(track, legs, full, x_full, lengths_full)


def _rig(opts: SynthOptions, pelvis: NDArray) -> list[Camera]:
    """The cameras of ``--rig`` (checked: upright, clear of the path) or the default rig around it."""
    if opts.rig is not None:
        cameras = list(read_cameras(opts.rig).values())
        check_upright(cameras, str(opts.rig))  # else the walker is rendered upside down
        check_cameras_clear_of_path(cameras, pelvis, str(opts.rig))
    else:
        cameras = default_rig(pelvis[:, :2], opts.n_cameras, width=opts.width, height=opts.height)
    check_rig_sees_walkway(cameras, pelvis, str(opts.rig or "default rig"))
    return cameras


@dataclass(frozen=True)
class _Scene:
    """What the walker is rendered over: the cameras, their empty scenes, the belt, the footage."""

    cameras: list[Camera]
    backgrounds: dict[str, NDArray]  # camera → empty-scene image (H, W, 3) uint8
    belt_u: dict[str, NDArray]  # camera → belt coordinate (H, W) of each pixel, m (nan: no belt)
    belt_m_s: float  # the treadmill belt's speed (0 over ground)
    real: RealBackgrounds | None  # the rig's real empty-scene footage (``--backgrounds``)

    def empty(self, camera: str, f: int, fps: float) -> NDArray:
        """The empty scene of ``camera`` at frame ``f``: the footage's frame, or the room, belt moved."""
        if self.real is not None:
            return self.real.frame(camera, f)
        return paint_belt(self.backgrounds[camera], self.belt_u[camera], self.belt_m_s * f / fps)


def _scene(opts: SynthOptions, cameras: list[Camera], walker: _Walker, timings: dict[str, float]) -> _Scene:
    """The room around the rig and the path, ray cast into every camera (or the real footage).

    Adds ``background_s`` to ``timings``.
    """
    track = walker.track
    room = Room.around(cameras, walker.pelvis[:, :2], treadmill=bool(track.treadmill))
    belt_m_s = 0.0
    if track.treadmill:  # the belt runs backwards at the speed the stance feet move
        from gaitfit.synth.motion import belt_speed

        belt_m_s = belt_speed(walker.legs, track.x, track.lengths, track.fps)
    t1 = time.perf_counter()
    real = None
    if opts.backgrounds is not None:
        from gaitfit.synth.backgrounds import load_backgrounds

        real = load_backgrounds(opts.backgrounds, cameras)
        backgrounds = real.still
        belt_u = {c.name: np.full((c.height, c.width), np.nan) for c in cameras}  # the footage has no belt
        if track.treadmill:
            log.warning("real backgrounds: the treadmill's belt is not painted into the footage")
    else:
        cast = {c.name: background_image(c, room, seed=opts.seed) for c in cameras}
        backgrounds = {name: img for name, (img, _) in cast.items()}
        belt_u = {name: u for name, (_, u) in cast.items()}
    timings["background_s"] = time.perf_counter() - t1
    return _Scene(cameras, backgrounds, belt_u, belt_m_s, real)


@dataclass(frozen=True)
class _Frames:
    """What rendering leaves for the later stages."""

    body25: NDArray  # (F, 25, 3) BODY_25 points of the walker, m
    visible: dict[str, NDArray]  # camera → (F, 25) bool, the point unoccluded in the image
    preview_frames: list[int]
    preview: dict[str, list[NDArray]]  # camera → the final images of the preview frames
    render_s: float


def _render_frames(
    root: Path,
    opts: SynthOptions,
    walker: _Walker,
    scene: _Scene,
    rng: np.random.Generator,
    progress: Callable[[int, int], None] | None,
) -> _Frames:
    """Every frame of every camera: ``video/``, ``ground_truth/masks/`` and what the keypoints need.

    Per frame the mesh is posed (4.30–4.32) at one instant, or at three across half a frame
    interval with motion blur; per camera :func:`_render_view`, then the sensor (``rng``).
    """
    from gaitfit.shape import body_mesh

    full, x_full, lengths_full, F = walker.full, walker.x_full, walker.lengths_full, walker.n_frames
    fps, cameras = walker.track.fps, scene.cameras
    mesh = body_mesh(full, lengths_full, walker.track.height_m, seed=opts.seed)
    sensor = SensorSettings(noise_dn=2.0 * opts.noise)
    writers = {
        c.name: ImageFolderWriter(root / "video" / c.name, c.width, c.height)
        if opts.lossless
        else VideoWriter(root / "video" / f"{c.name}.mp4", fps, c.width, c.height, crf=opts.crf)
        for c in cameras
    }
    preview_frames = sorted({0, F // 3, (2 * F) // 3, F - 1})
    preview: dict[str, list[NDArray]] = {c.name: [] for c in cameras}
    render_s = 0.0
    pts = body25_points(full, x_full, lengths_full, hip_offset_m=opts.detector.hip_offset_m)
    visible = {c.name: np.zeros((F, pts.shape[1]), bool) for c in cameras}
    # motion blur: the exposure (half a frame interval) sampled at three instants
    offsets = (-0.25, 0.0, 0.25) if opts.motion_blur and F > 1 else (0.0,)
    try:
        for f in range(F):
            poses = [mesh.pose(full, _state_at(x_full, f + dt), lengths_full) for dt in offsets]
            for c in cameras:
                tr = time.perf_counter()
                body, color = _render_view(c, mesh, poses, scene.empty(c.name, f, fps), sensor)
                render_s += time.perf_counter() - tr
                visible[c.name][f] = visible_points(c, pts[f], body.depth)
                frame = apply_sensor(color, sensor, rng)
                if scene.real is not None:  # the footage has its own noise and vignetting: the walker only
                    frame = np.where(body.silhouette[..., None], frame, color)
                writers[c.name].write(frame)
                atomic_write_bytes(
                    root / "ground_truth" / "masks" / c.name / f"{f:06d}.png",
                    png_bytes(body.silhouette.astype(np.uint8) * 255),
                )
                if f in preview_frames:
                    preview[c.name].append(frame)
            if progress is not None:
                progress(f + 1, F)
    except BaseException:
        for w in writers.values():
            w.abort()
        raise
    for w in writers.values():
        w.close()
    return _Frames(pts, visible, preview_frames, preview, render_s)


def _render_view(
    camera: Camera, mesh: SkinnedMesh, poses: list[NDArray], empty: NDArray, sensor: SensorSettings
) -> tuple[Rendering, NDArray]:
    """One camera's image of the posed mesh, before the sensor.

    The planar shadow of the middle instant, rendered and blurred, darkens the ``empty`` scene
    (H, W, 3) uint8; the body is rendered over it at every instant of ``poses`` (vertices (V, 3),
    m) and the colours averaged. Returns the middle instant's render and the colour image.
    """
    from gaitfit.render import render

    verts = poses[len(poses) // 2]
    k_blur = int(2 * round(sensor.shadow_blur_px) + 1)
    shadow = render(camera, shadow_vertices(verts), mesh.faces, None).silhouette.astype(np.float32)
    shade = cv2.GaussianBlur(shadow, (k_blur, k_blur), sensor.shadow_blur_px)
    bg = (empty * (1.0 - sensor.shadow_strength * shade)[..., None]).astype(np.uint8)
    body = render(camera, verts, mesh.faces, mesh.colours, background=bg, light_dir=LIGHT_DIR)
    color = body.color
    if len(poses) > 1:  # the middle instant is ``body``; add the others
        acc = color.astype(np.float32)
        for v in poses[: len(poses) // 2] + poses[len(poses) // 2 + 1 :]:
            acc += render(camera, v, mesh.faces, mesh.colours, background=bg, light_dir=LIGHT_DIR).color
        color = (acc / len(poses)).astype(np.uint8)
    return body, color


def _write_ground_truth(gt: Path, walker: _Walker) -> dict[str, float] | None:
    """``angles.csv``, ``joints.csv``, ``head.csv``, ``events.csv`` and ``spatiotemporal.json`` in ``gt``.

    The events come from foot–floor contact (:func:`gaitfit.gait.events.contact_events`); when the
    recording has its own, they are compared (within 10 frames) and the comparison returned.
    """
    from gaitfit.gait.events import contact_events, spatiotemporal

    track, legs, full = walker.track, walker.legs, walker.full
    fps, frames = track.fps, np.arange(walker.n_frames)
    joints = landmark_positions(legs, track.x, track.lengths, JOINT_NAMES)
    write_angles_csv(gt / "angles.csv", legs, frames, fps, track.x)
    write_joints_csv(gt / "joints.csv", frames, fps, joints)
    neck, top = np.moveaxis(
        landmark_positions(full, walker.x_full, walker.lengths_full, ("neck", "head_top")), -2, 0
    )
    head = neck + HEAD_CENTRE * (top - neck)  # the skull's widest section (body_mesh head rows)
    write_joints_csv(gt / "head.csv", frames, fps, np.stack([head, top], axis=1), ("head", "head_top"))
    events = contact_events(legs, track.x, track.lengths, fps)
    events_check = None
    if track.recorded_events:
        from gaitfit.gait.events import compare_events

        cmp = compare_events(events, track.recorded_events, 10.0)
        events_check = {
            "recorded": len(track.recorded_events),
            "matched": len(cmp["pairs"]),
            "max_abs_diff_frames": cmp["max_abs_diff"],
            "mean_diff_frames": cmp["mean_diff"],
        }
        (log.info if cmp["all_matched"] else log.warning)(
            "truth events vs the recording's: %d of %d matched within 10 frames, max |Δ| %.1f frames",
            len(cmp["pairs"]),
            len(track.recorded_events),
            cmp["max_abs_diff"],
        )
    write_events_csv(gt / "events.csv", events)
    write_json(gt / "spatiotemporal.json", spatiotemporal(events, joints, JOINT_NAMES, fps))
    return events_check


def _write_trial_files(
    root: Path,
    name: str,
    opts: SynthOptions,
    walker: _Walker,
    scene: _Scene,
    events_check: dict[str, float] | None,
    frames: _Frames,
) -> None:
    """``cameras.toml``, ``trial.toml`` (with its ``[synth]`` and ``[detector]`` tables), ``preview.png``."""
    track, cameras = walker.track, scene.cameras
    write_cameras_toml(root / "cameras.toml", {c.name: c for c in cameras})
    synth = {
        "software_version": gaitfit.__version__,
        "seed": opts.seed,
        "motion": track.source,
        "treadmill": bool(track.treadmill),
        "belt_speed_m_s": scene.belt_m_s,
        "direction": "+x" if opts.direction > 0 else "-x",
        "noise": opts.noise,
        "video": "png" if opts.lossless else "h264",
        "start": opts.start,
        "motion_blur": opts.motion_blur,
    }
    if not opts.lossless:
        synth["crf"] = opts.crf
    if scene.real is not None:
        synth["backgrounds"] = scene.real.sources
    if events_check is not None:
        synth["events_vs_recorded"] = {k: v for k, v in events_check.items() if v == v}  # drop nan
    names = tuple(c.name for c in cameras)
    tables = {"synth": synth, "detector": opts.detector.to_dict()}
    write_trial(Trial(root, name, track.fps, names, walker.n_frames, track.height_m, tables))
    sheet = _preview(frames.preview, [c.name for c in cameras], frames.preview_frames)
    atomic_write_bytes(root / "preview.png", png_bytes(sheet))
