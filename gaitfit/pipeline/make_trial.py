"""``gaitfit trial``: a trial folder (DESIGN §4) from a lab's own files (docs/trial-import.md).

A lab has videos (one per camera, any container PyAV reads, or image folders), a calibration in
one of the formats :func:`gaitfit.camera.read_cameras` reads, and perhaps empty-scene footage.
:func:`make_trial` checks all of it before anything is written — every camera has a video and
every video a camera, frame counts, rates and image sizes agree — turns the world so that z is up
with every camera above the floor (``--up``), and writes the folder through a staging folder
(nothing earlier is lost without ``--force``):

- ``cameras.toml``: the calibration in gaitfit's format, in the turned world;
- ``video/<cam>.mp4``: an MP4 source copied byte for byte; another container remuxed into MP4
  without re-encoding (the packets as they are, checked to read back frame for frame); where
  MP4 cannot hold the codec, the decoded frames as a lossless PNG folder ``video/<cam>/``;
  image folders are copied;
- ``background/<cam>.png``: the per-pixel median of the camera's empty-scene footage;
- ``trial.toml``: ``[trial]`` (fps, cameras, frames, name, subject height) and ``[source]``
  (the files it came from, and the world's turn).
"""

from __future__ import annotations

import glob
import logging
import re
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera, read_cameras
from gaitfit.camera.checks import TURN_Z_DOWN_TO_UP, check_upright, rotate_world
from gaitfit.camera.formats import write_cameras_toml
from gaitfit.errors import CalibrationError, InputError
from gaitfit.image.camera_stream import open_stream
from gaitfit.image.streams import open_streams, split_cam_pattern
from gaitfit.io.atomic import TRIAL_FOLDER_ENTRIES, check_output_folder
from gaitfit.io.images import png_bytes
from gaitfit.io.publish import publish, staging
from gaitfit.io.trial import Trial, write_trial

__all__ = ["UP_TURNS", "TrialImport", "choose_world_up", "make_trial"]

log = logging.getLogger(__name__)

#: The rotation that makes each possible "up" axis of a calibration the z axis (new = R · old).
UP_TURNS: dict[str, NDArray] = {
    "+z": np.eye(3),
    "-z": TURN_Z_DOWN_TO_UP,  # 180° about x
    "+y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # +90° about x
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),  # −90° about x
}
_TURN_WORDS = {"+z": "none", "-z": "180° about x", "+y": "+90° about x", "-y": "−90° about x"}
_VIDEOS_EXAMPLE = "rig/{cam}/video.avi"
#: A calibration this much (px) or less larger than its video is the codec's padding (16-px blocks).
CODEC_PADDING_PX = 16
#: A camera lower than this above the floor (m) is not a camera of a gait lab looking at a walk.
MIN_CAMERA_HEIGHT_M = 0.2


@dataclass(frozen=True)
class TrialImport:
    """What :func:`make_trial` wrote."""

    folder: Path
    cameras: tuple[str, ...]
    n_frames: int
    fps: float
    up: str  # the calibration's axis that is up now: +z (not turned), -z, +y, -y
    videos: dict[str, str]  # camera → "copied", "remuxed" or "decoded to PNG"
    backgrounds: bool


def _plausible(cameras: Sequence[Camera]) -> str | None:
    """Why ``cameras`` are not an upright rig above a floor at z = 0, or None when they are."""
    low = [f"{c.name} z = {c.position[2]:.2f} m" for c in cameras if c.position[2] < MIN_CAMERA_HEIGHT_M]
    if low:
        return "cameras not above the floor: " + ", ".join(low)
    try:
        check_upright(cameras, "rig")
    except CalibrationError as exc:
        return str(exc).removeprefix("rig: ")
    return None


def choose_world_up(cameras: Sequence[Camera], up: str, source: str) -> str:
    """The calibration axis that points up: ``up`` itself, or for ``auto`` the one that fits.

    A lab's rig has every camera above the floor and upright. ``auto`` tries +z (no turn), then
    −z (a checkerboard's frame: z into the floor), +y and −y (Y-up exports, e.g. Pose2Sim/OpenSim)
    and takes the one axis with which the rig is such a rig.

    Raises
    ------
    InputError
        ``up`` is not one of auto, +z, −z, +y, −y; a given axis does not make the rig upright
        above the floor; or ``auto`` finds none or several, naming the cameras' positions.
    """
    if up != "auto" and up not in UP_TURNS:
        raise InputError(f"--up: expected auto, +z, -z, +y or -y, got {up!r}")
    candidates = list(UP_TURNS) if up == "auto" else [up]
    why = {a: _plausible(rotate_world(cameras, UP_TURNS[a])) for a in candidates}
    fits = [a for a, w in why.items() if w is None]
    if up != "auto":
        if fits:
            return up
        raise InputError(f"{source}: with --up {up}: {why[up]}")
    if fits[:1] == ["+z"] or len(fits) == 1:
        return fits[0]
    where = "; ".join(f"{c.name} at {np.round(c.position, 2).tolist()} m" for c in cameras)
    if not fits:
        raise InputError(
            f"{source}: cannot tell which way is up — no axis puts every camera upright above the "
            f"floor ({where}); give --up"
        )
    raise InputError(
        f"{source}: cannot tell which way is up — {' and '.join(fits)} both put every camera upright "
        f"above the floor ({where}); give --up"
    )


def _videos_without_camera(pattern: str, names: Sequence[str]) -> list[str]:
    """The {cam} of every file or folder the pattern matches that is no camera of the calibration."""
    head, tail = split_cam_pattern(pattern, "--videos", _VIDEOS_EXAMPLE)
    form = re.compile(re.escape(head) + r"(?P<cam>[^/\\]+)" + re.escape(tail))
    found = []
    for path in sorted(glob.glob(glob.escape(head) + "*" + glob.escape(tail))):
        m = form.fullmatch(path)
        if m and m["cam"] not in names:
            found.append(m["cam"])
    return found


def _fit_sizes(
    cameras: dict[str, Camera], sizes: dict[str, tuple[int, int]], sources: dict[str, Path], calibration: str
) -> tuple[dict[str, Camera], dict[str, str]]:
    """The cameras with their videos' frame size, which must be the calibration's.

    Only a codec's padding is let through: a calibration up to :data:`CODEC_PADDING_PX` px wider
    or taller than the video (a 1080-row video of a camera calibrated at 1088 rows: the codec
    stores 16-row blocks) keeps its pixel coordinates, the missing rows or columns being at the
    bottom or right; the camera then takes the video's size, with a log line.
    """
    out, padded = {}, {}
    for c, cam in cameras.items():
        w, h = sizes[c]
        dw, dh = cam.width - w, cam.height - h
        if (dw, dh) != (0, 0) and not (0 <= dw < CODEC_PADDING_PX and 0 <= dh < CODEC_PADDING_PX):
            raise InputError(
                f"{sources[c]} (camera {c}): frames are {w}×{h}, {calibration} has {cam.width}×{cam.height}"
            )
        if (dw, dh) != (0, 0):
            log.info("camera %s: the video is %d×%d, the calibration %d×%d (codec padding); "
                     "the video's size taken", c, w, h, cam.width, cam.height)  # fmt: skip
            padded[c] = f"{cam.width}×{cam.height} → {w}×{h}"
            cam = cam.replace(width=w, height=h)
        out[c] = cam
    return out, padded


def _remux(src: Path, dst: Path) -> bool:
    """Copy the video packets of ``src`` into the MP4 ``dst`` undecoded; False where MP4 cannot hold them."""
    import av

    try:
        with av.open(str(src)) as inp, av.open(str(dst), "w", format="mp4") as out:
            ist = inp.streams.video[0]
            add = getattr(out, "add_stream_from_template", None)
            # PyAV < 14 (pyproject allows ≥ 12) has no add_stream_from_template but add_stream(template=);
            # the installed stubs only know the newer signature
            ost = add(ist) if add is not None else out.add_stream(template=ist)  # type: ignore[call-overload]
            for packet in inp.demux(ist):
                if packet.dts is None:
                    continue
                packet.stream = ost
                out.mux(packet)
    except (av.error.FFmpegError, ValueError) as exc:
        log.info("%s: not remuxable into MP4 (%s); decoding to PNG instead", src, exc)
        dst.unlink(missing_ok=True)
        return False
    return True


def _same_frames(a: Path, b: Path, camera: str) -> bool:
    """The two inputs read back as the same frames (count, first, middle, last)."""
    sa, sb = open_stream(camera, a), open_stream(camera, b)
    if sa.n_frames != sb.n_frames:
        return False
    for f in sorted({0, sa.n_frames // 2, sa.n_frames - 1}):
        fa = next(iter(sa.iter_frames(f, f + 1)))
        fb = next(iter(sb.iter_frames(f, f + 1)))
        if not np.array_equal(fa, fb):
            return False
    return True


def _store_video(src: Path, video_dir: Path, camera: str) -> str:
    """Put camera ``camera``'s input into ``video_dir`` as the trial reads it; say how."""
    from gaitfit.io.video import ImageFolderWriter

    if src.is_dir():
        shutil.copytree(src, video_dir / camera)
        return "copied"
    if src.suffix.lower() == ".mp4":
        shutil.copy2(src, video_dir / f"{camera}.mp4")
        return "copied"
    dst = video_dir / f"{camera}.mp4"
    if _remux(src, dst) and _same_frames(src, dst, camera):
        return "remuxed"
    dst.unlink(missing_ok=True)
    stream = open_stream(camera, src)
    writer = ImageFolderWriter(video_dir / camera, stream.width, stream.height)
    with writer:
        for frame in stream.iter_frames():
            writer.write(frame)
    return "decoded to PNG"


def make_trial(
    out: str | Path,
    videos: str,
    calibration: str | Path,
    *,
    backgrounds: str | None = None,
    fps: float | None = None,
    subject_height_m: float | None = None,
    name: str | None = None,
    up: str = "auto",
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> TrialImport:
    """Make the trial folder ``out`` from a lab's files (see the module docstring).

    Raises
    ------
    InputError
        A bad pattern or option, a camera without a video or a video without a camera, videos that
        disagree in frame count or rate or whose size is not the calibration's, a world frame that
        cannot be decided, or an existing trial in ``out`` without ``force``; nothing is written.
    CalibrationError
        The calibration cannot be read.
    """
    from gaitfit.synth.backgrounds import load_backgrounds

    final = check_output_folder(out)
    if final.exists() and any(final.iterdir()) and not force:
        what = "a trial exists" if (final / "trial.toml").exists() else "the folder is not empty"
        raise InputError(f"{final}: {what}; use --force to overwrite")
    if subject_height_m is not None and not 0.5 <= subject_height_m <= 2.8:
        raise InputError(f"--subject-height: expected a body height in m (0.5–2.8), got {subject_height_m:g}")
    split_cam_pattern(videos, "--videos", _VIDEOS_EXAMPLE)
    if backgrounds is not None:  # checked now, read after the videos
        split_cam_pattern(backgrounds, "--backgrounds", "rig/{cam}/background.avi")
    by_name = read_cameras(calibration)
    names = list(by_name)
    sources = {c: Path(videos.replace("{cam}", c)) for c in names}
    missing = [c for c in names if not sources[c].exists()]
    if missing:
        shown = ", ".join(f"{c} ({sources[c]})" for c in missing)
        raise InputError(f"--videos {videos!r}: no video for camera {shown} of {calibration}")
    extra = _videos_without_camera(videos, names)
    if extra:
        raise InputError(
            f"--videos {videos!r}: {', '.join(extra)} has a video but no camera in {calibration} "
            f"(its cameras: {', '.join(names)})"
        )
    synced = open_streams(sources, fps)
    by_name, padded = _fit_sizes(by_name, synced.sizes, sources, str(calibration))
    if synced.fps is None:
        raise InputError(f"--videos {videos!r}: image folders have no frame rate; give --fps")
    axis = choose_world_up(list(by_name.values()), up, str(calibration))
    cameras = rotate_world(list(by_name.values()), UP_TURNS[axis])
    if axis != "+z":
        log.info(
            "%s: the calibration's %s axis points up; the world turned %s so that z is up "
            "(cameras %s m above the floor)",
            calibration, axis, _TURN_WORDS[axis],
            ", ".join(f"{c.position[2]:.2f}" for c in cameras),
        )  # fmt: skip
    still = load_backgrounds(backgrounds, cameras).still if backgrounds is not None else {}

    source: dict[str, Any] = {
        "videos": videos,
        "calibration": str(calibration),
        "world_up": axis,
        "world_turn": _TURN_WORDS[axis],
        "world_rotation": UP_TURNS[axis].tolist(),
    }
    if backgrounds is not None:
        source["backgrounds"] = backgrounds
    if padded:
        source["calibrated_size_cropped"] = padded
    how: dict[str, str] = {}
    with staging(final) as root:
        (root / "video").mkdir()
        for i, c in enumerate(names):
            how[c] = _store_video(sources[c], root / "video", c)
            source.setdefault("video_storage", {})[c] = how[c]
            if progress is not None:
                progress(i + 1, len(names))
        if still:
            (root / "background").mkdir()
            for c, image in still.items():
                (root / "background" / f"{c}.png").write_bytes(png_bytes(image))
        write_cameras_toml(root / "cameras.toml", {c.name: c for c in cameras})
        height = None if subject_height_m is None else float(subject_height_m)
        rate, n_frames = float(synced.fps), int(synced.n_frames)
        write_trial(Trial(root, name or final.name, rate, tuple(names), n_frames, height, {"source": source}))
        publish(root, final, TRIAL_FOLDER_ENTRIES)
    return TrialImport(final, tuple(names), int(synced.n_frames), float(synced.fps), axis, how, bool(still))
