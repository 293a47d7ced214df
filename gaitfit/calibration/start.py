"""Starting cameras from control points, when no rough poses are given (R12.3).

With at least 6 control points that are not coplanar, the direct linear transform (DLT) gives
the 3×4 projection matrix, decomposed into K·[R | t] (RQ decomposition); with coplanar points
(the floor grid alone), OpenCV's single-view calibration of the plane (principal point at the
image centre, square pixels, no distortion) gives the focal length and the pose. Either is only a
start: the bundle adjustment refines all cameras together.
"""

from __future__ import annotations

import cv2
import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from gaitfit.camera.model import Camera

__all__ = ["MIN_DLT_POINTS", "MIN_PLANAR_POINTS", "is_coplanar", "starting_camera"]

MIN_DLT_POINTS = 6
MIN_PLANAR_POINTS = 4
_COPLANAR = 0.02  # third singular value / first of the centred points


def is_coplanar(xyz: NDArray) -> bool:
    """Whether points (n, 3) lie (nearly) in one plane: σ3 < 2 % of σ1 of the centred points."""
    if len(xyz) < 4:
        return True
    s = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False)
    return bool(s[2] < _COPLANAR * s[0])


def _normaliser(p: NDArray) -> NDArray:
    """Hartley's similarity: centroid to 0, mean distance sqrt(dim)."""
    d = p.shape[1]
    c = p.mean(axis=0)
    s = np.sqrt(d) / max(float(np.mean(np.linalg.norm(p - c, axis=1))), 1e-12)
    T = np.eye(d + 1)
    T[:d, :d] *= s
    T[:d, d] = -s * c
    return T


def _dlt(name: str, size: tuple[int, int], xyz: NDArray, xy: NDArray) -> Camera | None:
    T3, T2 = _normaliser(xyz), _normaliser(xy)
    X = np.c_[xyz, np.ones(len(xyz))] @ T3.T
    x = np.c_[xy, np.ones(len(xy))] @ T2.T
    A = np.zeros((2 * len(X), 12))
    A[0::2, 0:4] = X
    A[0::2, 8:12] = -x[:, :1] * X
    A[1::2, 4:8] = X
    A[1::2, 8:12] = -x[:, 1:2] * X
    P = np.linalg.inv(T2) @ np.linalg.svd(A)[2][-1].reshape(3, 4) @ T3
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    K, R = sla.rq(P[:, :3])
    D = np.diag(np.sign(np.diag(K)))
    K, R = K @ D, D @ R
    t = np.linalg.solve(K, P[:, 3])
    K = K / K[2, 2]
    if np.linalg.det(R) < 0 or np.mean(xyz @ R[2] + t[2] > 0) < 0.5:
        return None
    K[0, 1] = 0.0  # skew is not part of the camera model
    K[0, 0] = K[1, 1] = 0.5 * (K[0, 0] + K[1, 1])  # square pixels: s_y is adjusted only if asked
    return Camera.from_opencv(name, size[0], size[1], K, None, R, t)


def _planar(name: str, size: tuple[int, int], xyz: NDArray, xy: NDArray) -> Camera | None:
    w, h = size
    K0 = np.array([[float(w), 0.0, (w - 1) / 2], [0.0, float(w), (h - 1) / 2], [0.0, 0.0, 1.0]])
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT | cv2.CALIB_FIX_ASPECT_RATIO
    flags |= cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3
    # OpenCV wants the plane as z = 0 of the object frame: express the points in their plane's axes
    c = xyz.mean(axis=0)
    _, _, Vt = np.linalg.svd(xyz - c)
    B = Vt.copy()
    if np.linalg.det(B) < 0:
        B[2] = -B[2]
    obj = ((xyz - c) @ B.T).astype(np.float32)
    obj[:, 2] = 0.0
    try:
        _, K, _, rvecs, tvecs = cv2.calibrateCamera(
            [obj], [xy.astype(np.float32)], (w, h), K0, np.zeros(5), flags=flags
        )
    except cv2.error:
        return None
    R_po = cv2.Rodrigues(rvecs[0])[0]  # plane frame → OpenCV camera
    R = R_po @ B
    t = tvecs[0].ravel() - R @ c
    if np.mean(xyz @ R[2] + t[2] > 0) < 0.5:
        return None
    return Camera.from_opencv(name, w, h, K, None, R, t)


def starting_camera(name: str, size: tuple[int, int], xyz: NDArray, xy: NDArray) -> Camera | None:
    """A starting camera from control points it sees, or None when they are too few.

    Parameters
    ----------
    name : str
        Camera id.
    size : (int, int)
        Image width and height, px.
    xyz : ndarray, shape (n, 3)
        Known world coordinates of the points, metres.
    xy : ndarray, shape (n, 2)
        Their measured pixel coordinates.

    Returns
    -------
    Camera or None
        By DLT for ≥ 6 non-coplanar points, by planar calibration for ≥ 4 coplanar ones.
    """
    if len(xyz) >= MIN_DLT_POINTS and not is_coplanar(xyz):
        cam = _dlt(name, size, xyz, xy)
        if cam is not None:
            return cam
    if len(xyz) >= MIN_PLANAR_POINTS:
        return _planar(name, size, xyz, xy)
    return None
