"""Real empty-scene footage behind the synthetic walker (``gaitfit synth --backgrounds PATTERN``).

A lab's rig films its own room: a grey floor with a coloured mat, furniture, windows, sensor
noise, compression, auto exposure. The synthetic room of :mod:`gaitfit.synth.scene` has none of
it, so accuracy measured on it does not carry over (issue 17). With real backgrounds the walker
and its shadow are composited onto the empty-scene frames a camera of that rig recorded:

- ``PATTERN`` holds ``{cam}``, replaced by each camera's name: a video (anything PyAV decodes),
  a folder of numbered images, or one image (held still);
- a video's frames run forwards and backwards (0, 1, …, n−1, n−2, …, 1, 0, 1, …), so a trial
  longer than the footage has no jump where it would start again;
- the trial's ``background/<cam>.png`` is made as a user would make it: the per-pixel median of
  up to :data:`MEDIAN_FRAMES` frames spread over the footage (the image itself for a still);
- each frame must have the camera's size; the footage's own noise and vignetting are kept, so the
  renderer adds read noise to the walker's pixels only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera.model import Camera
from gaitfit.errors import InputError
from gaitfit.image.camera_stream import open_stream
from gaitfit.image.image_files import IMAGE_SUFFIXES, read_image
from gaitfit.image.streams import split_cam_pattern

__all__ = ["MEDIAN_FRAMES", "RealBackgrounds", "load_backgrounds"]

#: Frames of the footage whose per-pixel median becomes ``background/<cam>.png``.
MEDIAN_FRAMES = 51
#: At most this many frames of a camera's footage are read (held in memory).
MAX_FRAMES = 300


@dataclass(frozen=True)
class RealBackgrounds:
    """Empty-scene frames per camera, and the still background made from them."""

    frames: dict[str, NDArray]  # camera → (n, H, W, 3) uint8 RGB
    still: dict[str, NDArray]  # camera → (H, W, 3) uint8 RGB: the median
    sources: dict[str, str]  # camera → the file or folder

    def frame(self, camera: str, f: int) -> NDArray:
        """The empty scene behind frame ``f`` (forwards and backwards through the footage)."""
        n = len(self.frames[camera])
        if n == 1:
            return self.frames[camera][0]
        k = f % (2 * n - 2)
        return self.frames[camera][k if k < n else 2 * n - 2 - k]


def _source(pattern: str, camera: str) -> Path:
    return Path(pattern.replace("{cam}", camera))


def load_backgrounds(pattern: str, cameras: Sequence[Camera]) -> RealBackgrounds:
    """Read every camera's empty-scene footage named by ``pattern`` (its first :data:`MAX_FRAMES` frames).

    Raises
    ------
    InputError
        ``pattern`` has no ``{cam}`` (or another placeholder), a camera's file is missing or
        unreadable, or its frames are not of the camera's size; the message names camera and file.
    """
    split_cam_pattern(pattern, "--backgrounds", "rig/{cam}/bg.avi")
    frames, still, sources = {}, {}, {}
    for cam in cameras:
        path = _source(pattern, cam.name)
        if not path.exists():
            raise InputError(f"{path}: no such file or folder (the background of camera {cam.name})")
        if path.is_file() and path.suffix.lower() in IMAGE_SUFFIXES:
            stack = read_image(path, cam.name)[None]
        else:
            stream = open_stream(cam.name, path)
            stack = np.stack(list(stream.iter_frames(0, min(stream.n_frames, MAX_FRAMES))))
        h, w = stack.shape[1:3]
        if (w, h) != (cam.width, cam.height):
            raise InputError(
                f"{path}: {w}×{h} px, but camera {cam.name} is {cam.width}×{cam.height} px in the rig"
            )
        pick = np.unique(np.linspace(0, len(stack) - 1, min(MEDIAN_FRAMES, len(stack))).round().astype(int))
        frames[cam.name] = stack
        still[cam.name] = np.median(stack[pick], axis=0).round().astype(np.uint8)
        sources[cam.name] = str(path)
    return RealBackgrounds(frames, still, sources)
