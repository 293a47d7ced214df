"""``gaitfit detect``: 2D keypoints of every camera of a trial with the built-in detector.

The trial's videos (or image folders) are read camera after camera, every frame goes through
BlazePose (:mod:`gaitfit.image.pose_detector`), and the keypoints are written as OpenPose BODY_25
JSON into ``TRIAL/keypoints/<cam>/`` (or ``--out DIR/<cam>/``), one file per frame, with
``detector.json`` beside the camera folders saying what made them. The folder is written in a
staging folder first and swapped in as one unit (:mod:`gaitfit.io.publish`): an interrupted run
leaves the earlier keypoints, and earlier keypoints are replaced only with ``--force``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitfit.camera import read_cameras
from gaitfit.errors import InputError, MeasurementError
from gaitfit.image.camera_stream import CameraStream
from gaitfit.image.pose_detector import BlazePose, python_stderr_only, require_blazepose
from gaitfit.image.streams import open_trial_streams
from gaitfit.init.auto import frame_ranges
from gaitfit.io.atomic import check_output_folder
from gaitfit.io.keypoints import BODY_25, N_KEYPOINTS, write_openpose_folder
from gaitfit.io.publish import publish, staging
from gaitfit.io.results import write_json

__all__ = ["DetectResult", "run_detect"]

log = logging.getLogger(__name__)

#: The leg keypoints whose confidence is summarised per camera.
_LEG_KEYPOINTS = tuple(f"{j}_{s}" for s in "lr" for j in ("hip", "knee", "ankle", "heel", "toe"))


@dataclass(frozen=True)
class DetectResult:
    """What :func:`run_detect` wrote.

    Attributes
    ----------
    folder : pathlib.Path
        The keypoints folder (one sub-folder per camera).
    n_frames : int
        Frames per camera.
    with_person : dict of str to int
        Per camera, the number of frames in which a person was found.
    seconds : float
        Wall time of the detection.
    """

    folder: Path
    n_frames: int
    with_person: dict[str, int]
    seconds: float


def _runs(frames: np.ndarray) -> list[list[int]]:
    """Consecutive runs of frame numbers as ``[first, last]`` pairs: [3, 4, 5, 9] -> [[3, 5], [9, 9]]."""
    if frames.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(frames) > 1) + 1
    return [[int(r[0]), int(r[-1])] for r in np.split(frames, cuts)]


def _camera_summary(keypoints: np.ndarray) -> dict:
    """Per-camera figures for detector.json and the log: frames with a person, leg confidence."""
    found = (keypoints[..., 2] > 0).any(axis=1)
    legs = keypoints[found][:, [BODY_25[n] for n in _LEG_KEYPOINTS], 2]
    return {
        "frames": int(len(keypoints)),
        "with_person": int(found.sum()),
        "frames_without_person": _runs(np.flatnonzero(~found)),
        "leg_confidence_median": float(np.median(legs)) if legs.size else None,
    }


def _detect_camera(
    stream: CameraStream, cam: str, progress: Callable[[str, int, int], None] | None
) -> np.ndarray:
    """BODY_25 keypoints (F, 25, 3) of one camera's frames."""
    keypoints = np.zeros((stream.n_frames, N_KEYPOINTS, 3))
    with BlazePose() as detector:
        for f, image in enumerate(stream.iter_frames()):
            keypoints[f] = detector(image)
            if progress is not None:
                progress(cam, f + 1, stream.n_frames)
    return keypoints


def _log_camera(cam: str, keypoints: np.ndarray) -> None:
    missing = np.flatnonzero(~(keypoints[..., 2] > 0).any(axis=1))
    none = f" (none in frames {frame_ranges(missing)})" if missing.size else ""
    log.info("%s: a person in %d of %d frames%s", cam, len(keypoints) - missing.size, len(keypoints), none)


def _out_folder(trial: Path, out: str | os.PathLike[str] | None, force: bool) -> Path:
    folder = Path(out) if out is not None else trial / "keypoints"
    if folder.name in ("", ".", ".."):
        raise InputError(f"--out {folder}: give a folder name")
    check_output_folder(folder.parent)
    if os.path.lexists(folder) and not force:
        raise InputError(f"{folder}: keypoints exist; use --force to overwrite")
    return folder


def run_detect(
    trial: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    force: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
) -> DetectResult:
    """Detect 2D keypoints in every camera of a trial and write them as OpenPose BODY_25 JSON.

    Parameters
    ----------
    trial : path-like
        The trial folder (DESIGN §4): ``trial.toml``, ``video/<cam>``.
    out : path-like, optional
        The keypoints folder; default ``TRIAL/keypoints``.
    force : bool, optional
        Replace keypoints that exist.
    progress : callable, optional
        Called as ``progress(camera, frames_done, frames_total)`` after every frame.

    Returns
    -------
    DetectResult

    Raises
    ------
    InputError
        The detector is not installed, the trial cannot be read, or keypoints exist and no
        ``force`` — all before any work.
    MeasurementError
        No person was found in any frame of any camera.
    """
    mp = require_blazepose()
    root = Path(trial)
    calib = root / "cameras.toml"  # keypoints are in the calibrated images' pixels: sizes checked
    sizes = {n: (c.width, c.height) for n, c in read_cameras(calib).items()} if calib.is_file() else None
    streams = open_trial_streams(root, sizes=sizes, sizes_from=f"{calib} says")
    folder = _out_folder(root, out, force)
    t0 = time.perf_counter()
    summary: dict[str, dict] = {}
    quiet = python_stderr_only() if not log.isEnabledFor(logging.DEBUG) else contextlib.nullcontext()
    with quiet, staging(folder.parent) as stage:
        for cam in streams.cameras:
            keypoints = _detect_camera(streams[cam], cam, progress)
            write_openpose_folder(stage / folder.name / cam, cam, range(len(keypoints)), keypoints)
            summary[cam] = _camera_summary(keypoints)
            _log_camera(cam, keypoints)
        if not any(s["with_person"] for s in summary.values()):
            cams = ", ".join(summary)
            raise MeasurementError(f"{root}: no person found in any frame of its cameras ({cams})")
        write_json(
            stage / folder.name / "detector.json",
            {
                "detector": "MediaPipe BlazePose full (model_complexity=1), tracking, no smoothing",
                "mediapipe_version": mp.__version__,
                "layout": "BODY_25",
                "person": "one per frame: the person BlazePose found first and tracked from frame to frame",
                "trial": str(root.resolve()),
                "seconds": round(time.perf_counter() - t0, 2),
                "cameras": summary,
            },
        )
        publish(stage, folder.parent, (folder.name,))
    return DetectResult(
        folder, streams.n_frames, {c: s["with_person"] for c, s in summary.items()}, time.perf_counter() - t0
    )
