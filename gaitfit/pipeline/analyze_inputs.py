"""Stage 1 of ``gaitfit analyze``: every input read and checked before any work.

A trial that cannot be analysed fails here, in seconds, with the file and the problem named
(exit 2): the trial and camera files, the videos against the calibration, the frame rate, the
motion-model options, the empty-scene images, given silhouettes, the start values' source and
the normative data.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitfit.body import load_model
from gaitfit.camera import Camera, read_cameras
from gaitfit.camera.checks import check_upright
from gaitfit.errors import InputError
from gaitfit.gait.normative import Normative, load_normative
from gaitfit.image import BackgroundModel, SyncedStreams, open_trial_streams
from gaitfit.image.image_files import read_image
from gaitfit.image.masks import MaskFolder
from gaitfit.init.manual import manual_phase
from gaitfit.io.trial import Trial, read_trial
from gaitfit.pipeline.motion_fit import search_range
from gaitfit.pipeline.options import AnalyzeOptions

__all__ = ["AnalyzeInputs", "read_inputs", "start_mode"]


@dataclass(frozen=True)
class AnalyzeInputs:
    """A trial's inputs, checked: what every later stage of the analysis reads.

    ``cameras`` are in the order of the videos (``streams.cameras``); ``start`` is where the
    starting values come from (:func:`start_mode`), ``keypoints_dir`` the keypoint folder (which
    need not exist), ``manual`` the phase of heel strikes marked by hand (``start == "manual"``).
    """

    trial: Path
    meta: Trial
    cameras: tuple[Camera, ...]
    streams: SyncedStreams
    fps: float
    backgrounds: dict[str, BackgroundModel]
    given: MaskFolder | None
    normative: Normative | None
    start: str
    keypoints_dir: Path
    manual: np.ndarray | None

    @property
    def cameras_path(self) -> Path:
        """The trial's ``cameras.toml``."""
        return self.trial / "cameras.toml"

    @property
    def n_frames(self) -> int:
        """Frames of the synchronised videos."""
        return len(self.streams)

    @property
    def images_only(self) -> bool:
        """Starting values from the images alone (ch. 9), with or without marked heel strikes."""
        return self.start in ("auto", "manual")

    @property
    def shapes(self) -> list[tuple[int, int]]:
        """(height, width) px of every camera's images."""
        return [(cam.height, cam.width) for cam in self.cameras]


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


def _check_motion_options(options: AnalyzeOptions, n_frames: int, fps: float) -> None:
    """The motion model's DOF names and period range against the trial: fail before the work."""
    if options.motion_model != "fourier":
        return
    names = load_model("legs").dof_names
    unknown = [c for c in options.motion.cyclic if c not in names] or ([] if options.motion.cyclic else [""])
    if unknown:
        raise InputError(f"--cyclic: {unknown[0]!r} is not a DOF of {', '.join(names)}")
    search_range(n_frames, fps, options.motion)


def _backgrounds(
    trial: Path, cameras: tuple[Camera, ...], streams: SyncedStreams
) -> dict[str, BackgroundModel]:
    """Every camera's background model: from ``background/<cam>.png``, else from its frames.

    Every given background is checked before any is modelled.
    """
    images = {}
    for cam in cameras:
        png = trial / "background" / f"{cam.name}.png"
        if png.exists():
            images[cam.name] = _read_background(png, cam)
    return {
        cam.name: BackgroundModel.from_images([images[cam.name]])
        if cam.name in images
        else BackgroundModel.from_frames(streams[cam.name].iter_frames())
        for cam in cameras
    }


def read_inputs(trial: Path, options: AnalyzeOptions) -> AnalyzeInputs:
    """Read and check a trial folder for ``gaitfit analyze`` (not for ``--observations keypoints``).

    Raises
    ------
    InputError
        Not a trial folder, mismatched or missing videos, a camera not upright, unknown frame
        rate, bad options, unreadable backgrounds, masks, heel-strike marks or normative data.
    """
    meta = read_trial(trial)
    normative = load_normative()  # a bad $GAITFIT_NORMATIVE fails now, not after the fit
    cams_path = trial / "cameras.toml"
    cams_by_name = read_cameras(cams_path)
    sizes = {n: (c.width, c.height) for n, c in cams_by_name.items()}
    streams = open_trial_streams(trial, sizes=sizes, sizes_from=f"{cams_path} says")
    missing = [c for c in streams.cameras if c not in cams_by_name]
    if missing:
        raise InputError(
            f"{cams_path}: no camera {missing[0]!r}, which has a video in {trial / 'video'} "
            f"(the file has {', '.join(cams_by_name) or 'none'})"
        )
    cameras = tuple(cams_by_name[c] for c in streams.cameras)
    check_upright(list(cameras), str(cams_path))
    fps = float(streams.fps or meta.fps or 0) or None
    if fps is None:
        raise InputError(f"{trial}: frame rate unknown (trial.toml [trial] fps)")
    _check_motion_options(options, len(streams), fps)
    backgrounds = _backgrounds(trial, cameras, streams)
    # silhouettes given instead of segmented (--masks): every file checked now, before the work
    given = (
        MaskFolder(options.masks_dir, list(cameras), len(streams)) if options.masks_dir is not None else None
    )
    kp_dir = Path(options.keypoints_dir) if options.keypoints_dir else trial / "keypoints"
    start = start_mode(options.init, kp_dir, options.keypoints_dir is not None)
    manual = None
    if start == "manual":  # bad marks fail now
        assert options.init is not None  # start_mode says "manual" only for an --init .toml file
        manual = manual_phase(options.init, len(streams), fps)
    if start in ("auto", "manual") and "keypoints" in options.observations and not kp_dir.is_dir():
        raise InputError(f"{trial}: --observations {options.observations} needs keypoints; no {kp_dir}")
    return AnalyzeInputs(
        trial, meta, cameras, streams, fps, backgrounds, given, normative, start, kp_dir, manual
    )
