"""Checks that a rig is one a lab can have, before any work is done with it.

A calibration can be well-formed and still impossible: a camera constant of 1e300, a camera
that sees the world upside down (``c > 0`` where gaitfit's convention has ``c < 0``, DESIGN §4,
or a world whose z axis points into the floor), or a camera standing in the walkway. Each would
otherwise surface much later as a misleading message ("hips not seen by two cameras") or as
nonsense numbers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera.model import Camera
from gaitfit.errors import CalibrationError

__all__ = [
    "TURN_Z_DOWN_TO_UP",
    "check_cameras_clear_of_path",
    "check_plausible",
    "check_upright",
    "rotate_world",
]

#: Camera constants (focal lengths) outside this range (px) belong to no real camera.
C_RANGE_PX = (1.0, 1e6)
#: A camera looking within this angle (deg) of straight up or down has no upright to check.
NEAR_VERTICAL_DEG = 30.0


def check_plausible(cameras: Sequence[Camera], source: str) -> None:
    """Camera constant within :data:`C_RANGE_PX`, position within 10 km of the origin.

    Raises
    ------
    CalibrationError
        Naming ``source`` and the camera.
    """
    lo, hi = C_RANGE_PX
    for cam in cameras:
        if not lo <= abs(cam.c) <= hi:
            raise CalibrationError(
                f"{source}: camera {cam.name}: camera constant c = {cam.c:g} px is no camera's "
                f"(|c| between {lo:g} and {hi:g} px)"
            )
        if not np.all(np.abs(cam.position) < 1e4):
            where = ", ".join(f"{v:.4g}" for v in cam.position)
            raise CalibrationError(f"{source}: camera {cam.name}: position [{where}] m is not in a lab")


def check_upright(cameras: Sequence[Camera], source: str) -> None:
    """Every camera that looks roughly horizontally sees up as up (a higher point higher in the image).

    Raises
    ------
    CalibrationError
        A camera sees the world upside down: its ``c`` has the wrong sign for gaitfit's convention,
        or the calibration's z axis points into the floor (all cameras then fail).
    """
    below = [cam.name for cam in cameras if cam.position[2] < 0]
    if cameras and len(below) == len(cameras):
        raise CalibrationError(
            f"{source}: every camera sits below the floor (z = "
            f"{', '.join(f'{c.position[2]:.2f}' for c in cameras)} m): the calibration's z axis points "
            "into the floor (a checkerboard's frame); gaitfit needs z up — turn the world 180° about x "
            "(docs/conventions.md)"
        )
    upside_down = []
    for cam in cameras:
        axis = cam.R_world_cam @ np.array([0.0, 0.0, 1.0])  # the optical axis in the world
        horizontal = np.hypot(axis[0], axis[1])
        if horizontal < np.sin(np.radians(NEAR_VERTICAL_DEG)):
            continue
        ahead = cam.position + 4.0 * np.array([axis[0], axis[1], 0.0]) / horizontal
        pts: NDArray = np.array([ahead, ahead + [0.0, 0.0, 0.5]])
        if not np.all(cam.in_front(pts)):
            continue
        low, high = cam.project(pts)
        if high[1] > low[1]:
            upside_down.append(cam)
    if upside_down:
        cam = upside_down[0]
        others = f" (and {', '.join(c.name for c in upside_down[1:])})" if len(upside_down) > 1 else ""
        raise CalibrationError(
            f"{source}: camera {cam.name}{others} sees the world upside down: with gaitfit's convention a "
            f"real camera has c < 0 (it has c = {cam.c:g}, s_y = {cam.s_y:g}), or the calibration's z axis "
            "points into the floor; see docs/conventions.md"
        )


def check_cameras_clear_of_path(
    cameras: Sequence[Camera], path_xyz: NDArray, source: str, clearance_m: float = 0.4
) -> None:
    """No camera below head height stands within ``clearance_m`` of the subject's path (horizontally).

    Parameters
    ----------
    path_xyz : ndarray, shape (F, 3)
        The subject's pelvis path (m); nan frames are ignored.

    Raises
    ------
    CalibrationError
        Naming the camera, its distance and the frame.
    """
    path = np.asarray(path_xyz, dtype=float)
    path = path[np.all(np.isfinite(path), axis=1)]
    if path.size == 0:
        return
    for cam in cameras:
        if cam.position[2] > 2.2:  # above the subject's head: a ceiling camera may look down on the path
            continue
        d = np.hypot(path[:, 0] - cam.position[0], path[:, 1] - cam.position[1])
        f = int(np.argmin(d))
        if d[f] < clearance_m:
            raise CalibrationError(
                f"{source}: camera {cam.name} stands in the walkway, {d[f]:.2f} m from the subject's path "
                f"(pelvis at {np.round(path[f, :2], 2).tolist()} m); check its position"
            )


#: The world turned 180° about x: what a calibration whose z axis points into the floor needs.
TURN_Z_DOWN_TO_UP = np.diag([1.0, -1.0, -1.0])


def rotate_world(cameras: Sequence[Camera], R: NDArray) -> list[Camera]:
    """The same cameras in a world turned by the rotation ``R`` (new = R · old coordinates).

    The images do not change: every world point X of the old frame projects where R·X does now.

    Raises
    ------
    ValueError
        If ``R`` is not a proper (3, 3) rotation.
    """
    from gaitfit.camera.model import euler_from_rotation

    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or np.max(np.abs(R.T @ R - np.eye(3))) > 1e-9 or np.linalg.det(R) < 0:
        raise ValueError("R must be a proper rotation (3, 3)")
    return [
        cam.replace(position=R @ cam.position, rotation=euler_from_rotation(R @ cam.R_world_cam))
        for cam in cameras
    ]
