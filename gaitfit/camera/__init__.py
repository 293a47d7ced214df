"""Camera model, projection and its Jacobians (Calow 2005, ch. 5), format import/export."""

from gaitfit.camera.formats import read_cameras, write_cameras_toml
from gaitfit.camera.model import (
    INTERIOR_NAMES,
    Camera,
    distort,
    distort_jacobian,
    distortion_coefficient_jacobian,
    euler_from_rotation,
    rotation_from_euler,
    undistort,
)
from gaitfit.camera.triangulate import TriangulatedPoints, triangulate

__all__ = [
    "INTERIOR_NAMES",
    "Camera",
    "TriangulatedPoints",
    "distort",
    "distort_jacobian",
    "distortion_coefficient_jacobian",
    "euler_from_rotation",
    "read_cameras",
    "rotation_from_euler",
    "triangulate",
    "undistort",
    "write_cameras_toml",
]
