"""Silhouettes given instead of segmented: ``gaitfit analyze --masks DIR``.

A lab may have better silhouettes than the background segmentation gives (a matting network, a
green screen, hand-corrected masks), and the error budget of docs/rigs.md needs the true ones.
The folder holds one image per camera and frame, ``DIR/<camera>/<frame:06d>.png`` — the layout
``gaitfit synth`` writes as ``ground_truth/masks`` —, any non-zero pixel being the subject. Every
file is checked before the analysis starts: a missing camera folder or frame, or an image of
another size than the camera's, is an error naming the file.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera
from gaitfit.errors import InputError
from gaitfit.image.image_files import read_image

__all__ = ["MaskFolder"]


class MaskFolder:
    """The silhouettes of a trial, one PNG per camera and frame.

    Parameters
    ----------
    root : path-like
        The folder with one subfolder per camera.
    cameras : sequence of Camera
        The trial's cameras, in the trial's order.
    n_frames : int
        The trial's frame count: frames ``000000.png`` … must all be there.

    Raises
    ------
    InputError
        No such folder, a camera without its subfolder, a frame missing.
    """

    def __init__(self, root: str | os.PathLike[str], cameras: Sequence[Camera], n_frames: int) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError(f"{self.root}: --masks: no such folder")
        self.cameras = list(cameras)
        self.n_frames = int(n_frames)
        for cam in self.cameras:
            folder = self.root / cam.name
            if not folder.is_dir():
                raise InputError(f"{folder}: --masks: no folder for camera {cam.name}")
            have = {p.name for p in folder.glob("*.png")}
            missing = [f for f in range(self.n_frames) if f"{f:06d}.png" not in have]
            if missing:
                raise InputError(
                    f"{folder / f'{missing[0]:06d}.png'}: --masks: missing ({len(missing)} of "
                    f"{self.n_frames} frames of camera {cam.name} have no mask)"
                )

    def mask(self, frame: int, k: int) -> NDArray[np.bool_]:
        """The silhouette of camera ``k`` at ``frame``, shape (height, width) bool.

        Raises
        ------
        InputError
            An unreadable file, or an image of another size than the camera's.
        """
        cam = self.cameras[k]
        path = self.root / cam.name / f"{frame:06d}.png"
        image = read_image(path, cam.name, frame)
        if image.shape[:2] != (cam.height, cam.width):
            raise InputError(
                f"{path}: --masks: {image.shape[1]}×{image.shape[0]} px, but camera {cam.name} is "
                f"{cam.width}×{cam.height} px"
            )
        # numpy's stubs give any(axis=...) as a bool scalar or array; an (H, W, 3) image gives (H, W)
        return cast("NDArray[np.bool_]", image.any(axis=2))
