"""The camera model of Calow (2005), ch. 5.2, with OpenCV's lens distortion.

A camera is the pose (5.1)

    T_world_cam = Etx(x)·Ety(y)·Etz(z)·Erz(kappa)·Ery(phi)·Erx(omega)·Erx(90°)

and the projection (5.3) p = h + c/l_z·[l_x, s_y·l_y] of the camera coordinates
l = T_world_cam⁻¹·w (5.2). A real, unmirrored camera has c < 0 and s_y ≈ +1 (see
``docs/conventions.md``). Lens distortion uses OpenCV's coefficients ``[k1, k2, p1, p2, k3]``
applied to OpenCV's normalised coordinates (u, v) = (−l_x/l_z, −l_y/l_z); the distorted point
(u_d, v_d) gives p = h − c·[u_d, s_y·v_d], which is (5.3) without distortion.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.geometry.transforms import elementary, invert_rigid

__all__ = [
    "Camera",
    "distort",
    "INTERIOR_NAMES",
    "distort_jacobian",
    "distortion_coefficient_jacobian",
    "euler_from_rotation",
    "rotation_from_euler",
    "undistort",
]

# R_world_cam·Erx(90°)⁻¹ is the pure Euler part Rz(kappa)·Ry(phi)·Rx(omega) of (5.1).
_RX90 = elementary("rx", np.pi / 2)[:3, :3]
# OpenCV's camera frame (x right, y down, z forward) is ours turned by 180° about l_z.
_FLIP_CV = np.diag([-1.0, -1.0, 1.0])
_UNDISTORT_TOL = 1e-15  # undistort: a point's Newton steps stop below this relative size
# Below this value of cos(phi) the decomposition treats the rotation as gimbal-locked.
_GIMBAL_COS = 1e-9

#: The interior parameters of a camera in the order of :meth:`Camera.interior_jacobian`.
INTERIOR_NAMES = ("c", "hx", "hy", "s_y", "k1", "k2", "p1", "p2", "k3")


def rotation_from_euler(rotation: ArrayLike) -> NDArray:
    """Rotation part of (5.1): R_world_cam = Rz(kappa)·Ry(phi)·Rx(omega)·Rx(90°).

    Parameters
    ----------
    rotation : array_like, shape (..., 3)
        ``[omega, phi, kappa]`` in radians.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        R_world_cam: its columns are the camera axes l_x, l_y, l_z in world coordinates.
    """
    r = np.asarray(rotation, dtype=float)
    omega, phi, kappa = r[..., 0], r[..., 1], r[..., 2]
    m = elementary("rz", kappa) @ elementary("ry", phi) @ elementary("rx", omega)
    return m[..., :3, :3] @ _RX90


def euler_from_rotation(R_world_cam: ArrayLike) -> NDArray:
    """Angles ``[omega, phi, kappa]`` of (5.1) for a camera rotation (inverse of (5.1)).

    With M = R_world_cam·Rx(90°)⁻¹ = Rz(kappa)·Ry(phi)·Rx(omega):
    phi = atan2(−M20, hypot(M00, M10)), omega = atan2(M21, M22), kappa = atan2(M10, M00).
    At gimbal lock (|cos phi| < 1e-9, the camera looks straight up or down) omega and kappa
    act about the same axis; omega is then set to 0 and kappa = atan2(−M01, M11) carries the
    whole rotation, so the matrix is still reproduced exactly.

    Parameters
    ----------
    R_world_cam : array_like, shape (3, 3)
        A rotation matrix (camera → world).

    Returns
    -------
    ndarray, shape (3,)
        ``[omega, phi, kappa]`` in radians; omega, kappa in (−π, π], phi in [−π/2, π/2].
    """
    M = np.asarray(R_world_cam, dtype=float) @ _RX90.T
    cos_phi = float(np.hypot(M[0, 0], M[1, 0]))
    phi = float(np.arctan2(-M[2, 0], cos_phi))
    if cos_phi > _GIMBAL_COS:
        omega = float(np.arctan2(M[2, 1], M[2, 2]))
        kappa = float(np.arctan2(M[1, 0], M[0, 0]))
    else:
        omega = 0.0
        kappa = float(np.arctan2(-M[0, 1], M[1, 1]))
    return np.array([omega, phi, kappa])


def distort(uv: ArrayLike, distortion: ArrayLike | None) -> NDArray:
    """OpenCV's lens distortion of normalised coordinates.

    r² = u² + v², radial = 1 + k1·r² + k2·r⁴ + k3·r⁶,
    u_d = u·radial + 2·p1·u·v + p2·(r² + 2u²), v_d = v·radial + p1·(r² + 2v²) + 2·p2·u·v.

    Parameters
    ----------
    uv : array_like, shape (..., 2)
        Normalised OpenCV coordinates (x_cv/z_cv, y_cv/z_cv).
    distortion : array_like, shape (5,), or None
        ``[k1, k2, p1, p2, k3]``; None is no distortion.

    Returns
    -------
    ndarray, shape (..., 2)
        Distorted normalised coordinates.
    """
    uv = np.asarray(uv, dtype=float)
    if distortion is None:
        return uv.copy()
    k1, k2, p1, p2, k3 = np.asarray(distortion, dtype=float)
    u, v = uv[..., 0], uv[..., 1]
    r2 = u * u + v * v
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    ud = u * radial + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u)
    vd = v * radial + p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * u * v
    return np.stack([ud, vd], axis=-1)


def distort_jacobian(uv: ArrayLike, distortion: ArrayLike | None) -> NDArray:
    """Jacobian ∂(u_d, v_d)/∂(u, v) of :func:`distort`, shape (..., 2, 2)."""
    uv = np.asarray(uv, dtype=float)
    out = np.zeros(uv.shape[:-1] + (2, 2))
    if distortion is None:
        out[..., 0, 0] = 1.0
        out[..., 1, 1] = 1.0
        return out
    k1, k2, p1, p2, k3 = np.asarray(distortion, dtype=float)
    u, v = uv[..., 0], uv[..., 1]
    r2 = u * u + v * v
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r²
    out[..., 0, 0] = radial + 2.0 * u * u * dradial + 2.0 * p1 * v + 6.0 * p2 * u
    out[..., 0, 1] = 2.0 * u * v * dradial + 2.0 * p1 * u + 2.0 * p2 * v
    out[..., 1, 0] = 2.0 * u * v * dradial + 2.0 * p1 * u + 2.0 * p2 * v
    out[..., 1, 1] = radial + 2.0 * v * v * dradial + 6.0 * p1 * v + 2.0 * p2 * u
    return out


def distortion_coefficient_jacobian(uv: ArrayLike) -> NDArray:
    """Jacobian ∂(u_d, v_d)/∂(k1, k2, p1, p2, k3) of :func:`distort`, shape (..., 2, 5).

    The model is linear in its coefficients, so the Jacobian does not depend on them:
    ∂u_d/∂k = (u·r², u·r⁴, 2uv, r² + 2u², u·r⁶), ∂v_d/∂k = (v·r², v·r⁴, r² + 2v², 2uv, v·r⁶).

    Parameters
    ----------
    uv : array_like, shape (..., 2)
        Undistorted normalised OpenCV coordinates.
    """
    uv = np.asarray(uv, dtype=float)
    u, v = uv[..., 0], uv[..., 1]
    r2 = u * u + v * v
    r4 = r2 * r2
    out = np.empty(uv.shape[:-1] + (2, 5))
    out[..., 0, :] = np.stack([u * r2, u * r4, 2.0 * u * v, r2 + 2.0 * u * u, u * r4 * r2], axis=-1)
    out[..., 1, :] = np.stack([v * r2, v * r4, r2 + 2.0 * v * v, 2.0 * u * v, v * r4 * r2], axis=-1)
    return out


def undistort(uv_distorted: ArrayLike, distortion: ArrayLike | None, iterations: int = 20) -> NDArray:
    """Invert :func:`distort` by Newton's method (vectorised).

    Parameters
    ----------
    uv_distorted : array_like, shape (..., 2)
        Distorted normalised coordinates.
    distortion : array_like, shape (5,) or (5, ...) broadcasting with the points' leading axes
        ``[k1, k2, p1, p2, k3]`` (per camera: :class:`gaitfit.camera.stack.CameraStack`), or None.
    iterations : int
        Most Newton steps; convergence is quadratic inside the monotonic range of the model.
        A point stops after a step below 1e-15·(1 + |uv|), the next would be below rounding (a
        calibrated lens takes 3–4), so its result does not depend on the other points.

    Returns
    -------
    ndarray, shape (..., 2)
        Undistorted normalised coordinates (nan where the input is nan).
    """
    target = np.asarray(uv_distorted, dtype=float)
    if distortion is None:
        return target.copy()
    uv = target.copy()
    active = np.ones(uv.shape[:-1], bool)
    for _ in range(iterations):
        r = distort(uv, distortion) - target
        J = distort_jacobian(uv, distortion)
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
        du = (J[..., 1, 1] * r[..., 0] - J[..., 0, 1] * r[..., 1]) / det
        dv = (-J[..., 1, 0] * r[..., 0] + J[..., 0, 0] * r[..., 1]) / det
        step = np.stack([du, dv], axis=-1)
        uv = np.where(active[..., None], uv - step, uv)
        active &= np.any(np.abs(step) > _UNDISTORT_TOL * (1.0 + np.abs(uv)), axis=-1)  # nan: done
        if not active.any():
            break
    return uv


def _array(name: str, value: Any, shape: tuple[int, ...]) -> NDArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Camera.{name} must be numeric with shape {shape}: {exc}") from None
    if arr.shape != shape:
        raise ValueError(f"Camera.{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"Camera.{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _rotation_matrix(R_or_rvec: ArrayLike) -> NDArray:
    """Return a (3, 3) rotation, given as such or as a Rodrigues vector (3,).

    Raises
    ------
    ValueError
        If the argument has another shape, is not finite, or is not a rotation (matrix not
        orthonormal with det = +1, vector's angle beyond 1000 rad).
    """
    a = np.asarray(R_or_rvec, dtype=float)
    if a.shape in ((3,), (3, 1), (1, 3)):
        rvec = a.reshape(3)
        if not np.all(np.abs(rvec) < 1e3):  # nan, inf, or an angle no calibration writes (|theta| <= pi)
            raise ValueError(f"Rodrigues vector {rvec.tolist()} is not a rotation (angle beyond 1000 rad)")
        theta = float(np.linalg.norm(rvec))
        if theta == 0.0:
            return np.eye(3)
        k = rvec / theta
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)
    if a.shape != (3, 3):
        raise ValueError(f"R_or_rvec must be a (3, 3) rotation or a (3,) Rodrigues vector, got {a.shape}")
    if not np.all(np.abs(a) <= 1.0 + 1e-6):  # nan, inf, or an entry no rotation has
        raise ValueError("R_or_rvec is not a rotation matrix (entries beyond +-1)")
    if np.max(np.abs(a.T @ a - np.eye(3))) > 1e-6 or np.linalg.det(a) <= 0:
        raise ValueError("R_or_rvec is not a rotation matrix (orthonormal, det = +1)")
    return a


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera: pose (5.1), projection (5.3) and OpenCV distortion.

    Parameters
    ----------
    name : str
        Camera id (the table name in ``cameras.toml``).
    width, height : int
        Image size in pixels.
    c : float
        Camera constant in px; negative for a real, unmirrored camera (``docs/conventions.md``).
    h : ndarray, shape (2,)
        Principal point ``[hx, hy]`` in px (origin at the centre of the top-left pixel).
    s_y : float
        Scale of the y axis (+f_y/f_x ≈ +1 for a real camera with c < 0).
    position : ndarray, shape (3,)
        Camera centre ``[x, y, z]`` in world coordinates, metres.
    rotation : ndarray, shape (3,)
        ``[omega, phi, kappa]`` in radians, the angles of (5.1).
    distortion : ndarray, shape (5,), or None
        OpenCV's ``[k1, k2, p1, p2, k3]``; None means no distortion.

    Raises
    ------
    ValueError
        If a field has the wrong type, shape or sign, or is not finite (the calibration readers
        re-raise it as :class:`gaitfit.errors.CalibrationError` naming the file and camera).

    Notes
    -----
    Instances are immutable with read-only arrays; use :meth:`replace` to change a field.
    Two cameras compare equal when every field is exactly equal.
    """

    name: str
    width: int
    height: int
    c: float
    h: NDArray
    s_y: float
    position: NDArray
    rotation: NDArray
    distortion: NDArray | None = None
    # (5.1) and its inverse, derived from the fields above in __post_init__
    _T_world_cam: NDArray = dataclasses.field(init=False, repr=False)
    _T_cam_world: NDArray = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Camera.name must be a non-empty string, got {self.name!r}")
        for key in ("width", "height"):
            value = getattr(self, key)
            if isinstance(value, bool) or int(value) != value or value <= 0:
                raise ValueError(f"Camera.{key} must be a positive integer, got {value!r}")
            object.__setattr__(self, key, int(value))
        for key in ("c", "s_y"):
            value = float(getattr(self, key))
            if not np.isfinite(value) or value == 0.0:
                raise ValueError(f"Camera.{key} must be finite and non-zero, got {value!r}")
            object.__setattr__(self, key, value)
        object.__setattr__(self, "h", _array("h", self.h, (2,)))
        object.__setattr__(self, "position", _array("position", self.position, (3,)))
        object.__setattr__(self, "rotation", _array("rotation", self.rotation, (3,)))
        if self.distortion is not None:
            object.__setattr__(self, "distortion", _array("distortion", self.distortion, (5,)))
        T = elementary("tx", self.position[0]) @ elementary("ty", self.position[1])
        T = T @ elementary("tz", self.position[2]) @ elementary("rz", self.rotation[2])
        T = T @ elementary("ry", self.rotation[1]) @ elementary("rx", self.rotation[0])
        T = T @ elementary("rx", np.pi / 2)
        T_inv = invert_rigid(T)
        T.setflags(write=False)
        T_inv.setflags(write=False)
        object.__setattr__(self, "_T_world_cam", T)
        object.__setattr__(self, "_T_cam_world", T_inv)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        if (self.distortion is None) != (other.distortion is None):
            return False
        return (
            self.name == other.name
            and self.width == other.width
            and self.height == other.height
            and self.c == other.c
            and self.s_y == other.s_y
            and np.array_equal(self.h, other.h)
            and np.array_equal(self.position, other.position)
            and np.array_equal(self.rotation, other.rotation)
            and (
                self.distortion is None  # then other's is None too (checked above)
                or (other.distortion is not None and np.array_equal(self.distortion, other.distortion))
            )
        )

    def __hash__(self) -> int:
        dist = None if self.distortion is None else self.distortion.tobytes()
        return hash(
            (self.name, self.width, self.height, self.c, self.s_y, self.h.tobytes(),
             self.position.tobytes(), self.rotation.tobytes(), dist)
        )  # fmt: skip

    def replace(self, **changes: Any) -> Camera:
        """Return a copy with the given fields changed (``camera.replace(position=...)``)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ pose
    @property
    def T_world_cam(self) -> NDArray:
        """Pose (5.1), shape (4, 4): camera coordinates → world coordinates (read-only)."""
        return self._T_world_cam

    @property
    def T_cam_world(self) -> NDArray:
        """Inverse of (5.1), shape (4, 4): world coordinates → camera coordinates (read-only)."""
        return self._T_cam_world

    @property
    def R_world_cam(self) -> NDArray:
        """Rotation part of :attr:`T_world_cam`, shape (3, 3)."""
        return self.T_world_cam[:3, :3]

    def world_to_camera(self, points_world: ArrayLike) -> NDArray:
        """Camera coordinates l = T_world_cam⁻¹·w (5.2).

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points, metres.

        Returns
        -------
        ndarray, shape (..., 3)
            Camera coordinates, metres; the camera looks along +l_z.

        Raises
        ------
        ValueError
            If the last axis of ``points_world`` is not of length 3 (also in the projections).
        """
        w = np.asarray(points_world, dtype=float)
        if w.shape[-1:] != (3,):
            raise ValueError(f"points_world must have shape (..., 3), got {w.shape}")
        T = self.T_cam_world
        return w @ T[:3, :3].T + T[:3, 3]

    def in_front(self, points_world: ArrayLike) -> NDArray:
        """Whether points lie in front of the camera (l_z > 0), shape (...) bool."""
        return self.world_to_camera(points_world)[..., 2] > 0.0

    # ------------------------------------------------------------ projection
    def _project_cam(self, l_cam: NDArray) -> tuple[NDArray, NDArray]:
        """Pixel coordinates and normalised OpenCV coordinates of camera points."""
        uv = np.stack([-l_cam[..., 0] / l_cam[..., 2], -l_cam[..., 1] / l_cam[..., 2]], axis=-1)
        uvd = distort(uv, self.distortion)
        p = np.empty_like(uvd)
        p[..., 0] = self.h[0] - self.c * uvd[..., 0]
        p[..., 1] = self.h[1] - self.c * self.s_y * uvd[..., 1]
        return p, uv

    def project(self, points_world: ArrayLike) -> NDArray:
        """Project world points into the image, (5.2) then (5.3) with distortion.

        u = −l_x/l_z, v = −l_y/l_z, (u_d, v_d) = distort(u, v), p = h − c·[u_d, s_y·v_d];
        without distortion this is exactly (5.3) p = h + c/l_z·[l_x, s_y·l_y].

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points, metres.

        Returns
        -------
        ndarray, shape (..., 2)
            Pixel coordinates (x right, y down for a real camera). Points behind the camera
            are projected too (check :meth:`in_front`).
        """
        return self._project_cam(self.world_to_camera(points_world))[0]

    def dp_dl(self, points_cam: ArrayLike) -> NDArray:
        """Jacobian ∂p/∂l of the projection of camera points, (5.10) with distortion.

        ∂p/∂l = −c·diag(1, s_y)·∂(u_d, v_d)/∂(u, v)·∂(u, v)/∂l with
        ∂u/∂l = [−1/l_z, 0, l_x/l_z²], ∂v/∂l = [0, −1/l_z, l_y/l_z²]; without distortion
        this is (5.10) [[c/l_z, 0, −c·l_x/l_z²], [0, c·s_y/l_z, −c·s_y·l_y/l_z²]].

        Parameters
        ----------
        points_cam : array_like, shape (..., 3)
            Camera coordinates l, metres.

        Returns
        -------
        ndarray, shape (..., 2, 3)
            px per metre.

        Raises
        ------
        ValueError
            If the last axis of ``points_cam`` is not of length 3.
        """
        l_cam = np.asarray(points_cam, dtype=float)
        if l_cam.shape[-1:] != (3,):
            raise ValueError(f"points_cam must have shape (..., 3), got {l_cam.shape}")
        return self._dp_dl(l_cam)

    def _dp_dl(self, l_cam: NDArray) -> NDArray:
        inv_z = 1.0 / l_cam[..., 2]
        uv = np.stack([-l_cam[..., 0] * inv_z, -l_cam[..., 1] * inv_z], axis=-1)
        duv_dl = np.zeros(l_cam.shape[:-1] + (2, 3))
        duv_dl[..., 0, 0] = -inv_z
        duv_dl[..., 0, 2] = l_cam[..., 0] * inv_z**2
        duv_dl[..., 1, 1] = -inv_z
        duv_dl[..., 1, 2] = l_cam[..., 1] * inv_z**2
        J = distort_jacobian(uv, self.distortion) @ duv_dl
        J[..., 0, :] *= -self.c
        J[..., 1, :] *= -self.c * self.s_y
        return J

    def project_jacobian(self, points_world: ArrayLike) -> tuple[NDArray, NDArray]:
        """Projection and its Jacobian with respect to the world point (5.12).

        ∂p/∂w = ∂p/∂l·R_cam_world: (5.10) (with distortion) times the rotation of
        T_world_cam⁻¹ (5.11).

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points, metres.

        Returns
        -------
        p : ndarray, shape (..., 2)
            Pixel coordinates.
        dp_dw : ndarray, shape (..., 2, 3)
            px per metre.
        """
        l_cam = self.world_to_camera(points_world)
        p, _ = self._project_cam(l_cam)
        return p, self._dp_dl(l_cam) @ self.T_cam_world[:3, :3]

    def interior_jacobian(self, points_cam: ArrayLike) -> tuple[NDArray, NDArray]:
        """Projection of camera points and its Jacobian with respect to the interior parameters.

        With p = h − c·[u_d, s_y·v_d]: ∂p/∂c = −(u_d, s_y·v_d), ∂p/∂h = I,
        ∂p/∂s_y = (0, −c·v_d), ∂p/∂k = −c·diag(1, s_y)·∂(u_d, v_d)/∂k. The derivatives with
        respect to the distortion coefficients are given also for a camera without distortion
        (they are then taken at k = 0).

        Parameters
        ----------
        points_cam : array_like, shape (..., 3)
            Camera coordinates l, metres.

        Returns
        -------
        p : ndarray, shape (..., 2)
            Pixel coordinates.
        dp_dinterior : ndarray, shape (..., 2, 9)
            Columns in the order of :data:`INTERIOR_NAMES` (c, hx, hy, s_y, k1, k2, p1, p2, k3).

        Raises
        ------
        ValueError
            If the last axis of ``points_cam`` is not of length 3.
        """
        l_cam = np.asarray(points_cam, dtype=float)
        if l_cam.shape[-1:] != (3,):
            raise ValueError(f"points_cam must have shape (..., 3), got {l_cam.shape}")
        p, uv = self._project_cam(l_cam)
        uvd = distort(uv, self.distortion)
        J = np.zeros(l_cam.shape[:-1] + (2, 9))
        J[..., 0, 0] = -uvd[..., 0]
        J[..., 1, 0] = -self.s_y * uvd[..., 1]
        J[..., 0, 1] = 1.0
        J[..., 1, 2] = 1.0
        J[..., 1, 3] = -self.c * uvd[..., 1]
        dk = distortion_coefficient_jacobian(uv)
        J[..., 0, 4:] = -self.c * dk[..., 0, :]
        J[..., 1, 4:] = -self.c * self.s_y * dk[..., 1, :]
        return p, J

    # ---------------------------------------------------------------- OpenCV
    def to_opencv(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """OpenCV's parameters, x_cv = R·w + t, pixels = K·distort(x_cv/z_cv).

        Returns
        -------
        K : ndarray, shape (3, 3)
            [[−c, 0, hx], [0, −c·s_y, hy], [0, 0, 1]].
        dist : ndarray, shape (5,)
            ``[k1, k2, p1, p2, k3]`` (zeros without distortion).
        R : ndarray, shape (3, 3)
            diag(−1, −1, 1)·R_cam_world.
        t : ndarray, shape (3,)
            diag(−1, −1, 1)·t_cam_world, metres.
        """
        K = np.array([[-self.c, 0.0, self.h[0]], [0.0, -self.c * self.s_y, self.h[1]], [0.0, 0.0, 1.0]])
        dist = np.zeros(5) if self.distortion is None else self.distortion.copy()
        R = _FLIP_CV @ self.T_cam_world[:3, :3]
        t = _FLIP_CV @ self.T_cam_world[:3, 3]
        return K, dist, R, t

    @classmethod
    def from_opencv(
        cls,
        name: str,
        width: int,
        height: int,
        K: ArrayLike,
        dist: ArrayLike | None,
        R_or_rvec: ArrayLike,
        t: ArrayLike,
    ) -> Camera:
        """Camera from OpenCV's parameters (inverse of :meth:`to_opencv`).

        Parameters
        ----------
        name : str
            Camera id.
        width, height : int
            Image size, px.
        K : array_like, shape (3, 3)
            Camera matrix without skew.
        dist : array_like, shape (4,), (5,), (8,), (12,) or (14,), or None
            OpenCV distortion coefficients; only ``k1 k2 p1 p2 [k3]`` may be non-zero. All
            zeros (or None) gives ``distortion=None``.
        R_or_rvec : array_like, shape (3, 3) or (3,)
            World → OpenCV camera rotation or its Rodrigues vector.
        t : array_like, shape (3,)
            World → OpenCV camera translation, metres.

        Returns
        -------
        Camera

        Raises
        ------
        ValueError
            Skew ≠ 0, a non-rotation, or distortion terms beyond k3.
        """
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must be a finite (3, 3) matrix, got shape {K.shape}")
        fx, fy = K[0, 0], K[1, 1]
        if abs(K[0, 1]) > 1e-9 * abs(fx):
            raise ValueError(f"K has skew {K[0, 1]!r}; the camera model has no skew")
        if np.any(K[1:, 0] != 0) or K[2, 1] != 0 or K[2, 2] != 1:
            raise ValueError(f"K must have the form [[fx,0,cx],[0,fy,cy],[0,0,1]], got {K.tolist()}")
        distortion: NDArray | None = None
        if dist is not None:
            d = np.asarray(dist, dtype=float).reshape(-1)
            if d.size not in (4, 5, 8, 12, 14):
                raise ValueError(f"dist must have 4, 5, 8, 12 or 14 coefficients, got {d.size}")
            extra = int(np.count_nonzero(d[5:]))
            if extra:
                raise ValueError(
                    f"dist has {np.count_nonzero(d)} non-zero coefficients ({extra} beyond "
                    f"k1 k2 p1 p2 k3); only the first 5 are supported"
                )
            d5 = np.zeros(5)
            d5[: min(5, d.size)] = d[:5]
            if np.any(d5 != 0):
                distortion = d5
        if not (1e-6 < abs(fx) < 1e12 and 1e-6 < abs(fy) < 1e12):
            raise ValueError(f"K: focal lengths fx = {fx:g}, fy = {fy:g} px are no camera's")
        R_cv = _rotation_matrix(R_or_rvec)
        t_cv = np.asarray(t, dtype=float).reshape(-1)
        if t_cv.shape != (3,):
            raise ValueError(f"t must have 3 elements, got {t_cv.size}")
        R_cam_world = _FLIP_CV @ R_cv
        t_cam_world = _FLIP_CV @ t_cv
        R_world_cam = R_cam_world.T
        position = -R_world_cam @ t_cam_world
        return cls(
            name=name,
            width=width,
            height=height,
            c=-fx,
            h=np.array([K[0, 2], K[1, 2]]),
            s_y=fy / fx,
            position=position,
            rotation=euler_from_rotation(R_world_cam),
            distortion=distortion,
        )

    @classmethod
    def looking_at(
        cls,
        name: str,
        position: ArrayLike,
        target: ArrayLike,
        focal_px: float,
        width: int,
        height: int,
        distortion: ArrayLike | None = None,
    ) -> Camera:
        """Make a real (unmirrored) camera at ``position`` aimed at ``target``, world z up.

        The camera axes are l_z = forward, l_x = up × forward (image left), l_y = l_z × l_x
        (image up), with up = world +z; c = −focal_px, s_y = +1 and h at the image centre
        ((width − 1)/2, (height − 1)/2).

        Parameters
        ----------
        name : str
            Camera id.
        position, target : array_like, shape (3,)
            Camera centre and aim point, metres.
        focal_px : float
            Focal length in px (> 0).
        width, height : int
            Image size, px.
        distortion : array_like, shape (5,), or None
            OpenCV's ``[k1, k2, p1, p2, k3]``.

        Returns
        -------
        Camera

        Raises
        ------
        ValueError
            If the camera looks straight up or down (heading undefined) or focal_px ≤ 0.
        """
        pos = np.asarray(position, dtype=float)
        forward = np.asarray(target, dtype=float) - pos
        norm = np.linalg.norm(forward)
        if norm == 0:
            raise ValueError("target must differ from position")
        if not focal_px > 0:
            raise ValueError(f"focal_px must be positive, got {focal_px!r}")
        forward = forward / norm
        left = np.cross([0.0, 0.0, 1.0], forward)
        if np.linalg.norm(left) < 1e-9:
            raise ValueError("looking_at: the viewing direction is vertical; image up undefined")
        left /= np.linalg.norm(left)
        up = np.cross(forward, left)
        R_world_cam = np.column_stack([left, up, forward])
        return cls(
            name=name,
            width=width,
            height=height,
            c=-float(focal_px),
            h=np.array([(width - 1) / 2.0, (height - 1) / 2.0]),
            s_y=1.0,
            position=pos,
            rotation=euler_from_rotation(R_world_cam),
            distortion=None if distortion is None else _array("distortion", distortion, (5,)),
        )
