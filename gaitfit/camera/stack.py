"""K cameras as arrays: projection (5.2, 5.3) and its Jacobian (5.12) into every camera at once.

A fit or a triangulation of K views asks :class:`~gaitfit.camera.model.Camera` K times per
evaluation, each time a dozen numpy operations on a few points; the cost is those calls, not the
arithmetic. :class:`CameraStack` holds the same parameters stacked along a leading camera axis
and evaluates the same expressions (:func:`~gaitfit.camera.model.distort`,
:func:`~gaitfit.camera.model.distort_jacobian` with the coefficients broadcast over the cameras)
once for all of them. A camera without distortion has the coefficients 0, which the distortion
model maps to the identity exactly, so every camera's result is that of its own
:meth:`~gaitfit.camera.model.Camera.project_jacobian` (``tests/camera/test_stack.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera.model import Camera, distort, distort_jacobian

__all__ = ["CameraStack", "camera_stack"]


def _readonly(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class CameraStack:
    """The exterior and interior parameters of K cameras, stacked along axis 0 (read-only).

    Attributes
    ----------
    cameras : tuple of Camera, length K
    R_cam_world : ndarray, shape (K, 3, 3)
        Rotation of T_cam_world (5.2) of every camera.
    t_cam_world : ndarray, shape (K, 3)
        Translation of T_cam_world, metres.
    c, s_y : ndarray, shape (K,)
        Camera constant (px) and aspect of (5.3).
    h : ndarray, shape (K, 2)
        Principal point (px).
    distortion : ndarray, shape (K, 5), or None
        OpenCV's ``[k1, k2, p1, p2, k3]`` per camera (0 for a camera without); None when no camera
        has distortion.
    opencv_projection : ndarray, shape (K, 3, 4)
        OpenCV's [R | t] of every camera (:meth:`~gaitfit.camera.model.Camera.to_opencv`).
    """

    cameras: tuple[Camera, ...]
    R_cam_world: NDArray
    t_cam_world: NDArray
    c: NDArray
    s_y: NDArray
    h: NDArray
    distortion: NDArray | None
    opencv_projection: NDArray

    @classmethod
    def from_cameras(cls, cameras: Sequence[Camera]) -> CameraStack:
        """Stack the parameters of ``cameras`` (at least one).

        Raises
        ------
        ValueError
            If ``cameras`` is empty.
        """
        cams = tuple(cameras)
        if not cams:
            raise ValueError("CameraStack needs at least one camera")
        dist = None
        if any(cam.distortion is not None for cam in cams):
            dist = _readonly(np.stack([np.zeros(5) if c.distortion is None else c.distortion for c in cams]))
        return cls(
            cameras=cams,
            R_cam_world=_readonly(np.stack([cam.T_cam_world[:3, :3] for cam in cams])),
            t_cam_world=_readonly(np.stack([cam.T_cam_world[:3, 3] for cam in cams])),
            c=_readonly(np.array([cam.c for cam in cams])),
            s_y=_readonly(np.array([cam.s_y for cam in cams])),
            h=_readonly(np.stack([cam.h for cam in cams])),
            distortion=dist,
            opencv_projection=_readonly(np.stack([np.column_stack(cam.to_opencv()[2:]) for cam in cams])),
        )

    def __len__(self) -> int:
        return len(self.cameras)

    def _per_camera(self, a: NDArray, ndim: int) -> NDArray:
        """A per-camera array (K, ...) shaped to broadcast against (K, *batch) of ``ndim`` axes."""
        return a.reshape(a.shape[:1] + (1,) * (ndim - 1) + a.shape[1:])

    def _coefficients(self, ndim: int) -> NDArray | None:
        """The distortion coefficients as (5, K, 1, …): unpacked by ``distort`` into (K, 1, …) each."""
        if self.distortion is None:
            return None
        return self.distortion.T.reshape((5, len(self)) + (1,) * (ndim - 1))

    def world_to_camera(self, points_world: ArrayLike) -> NDArray:
        """Camera coordinates l = T_world_cam⁻¹·w (5.2) in every camera.

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points, metres; the same points for every camera.

        Returns
        -------
        ndarray, shape (K, ..., 3)
            Camera coordinates, metres.

        Raises
        ------
        ValueError
            If the last axis of ``points_world`` is not of length 3 (also in the projections).
        """
        w = np.asarray(points_world, dtype=float)
        if w.shape[-1:] != (3,):
            raise ValueError(f"points_world must have shape (..., 3), got {w.shape}")
        ndim = w.ndim
        R = self._per_camera(np.swapaxes(self.R_cam_world, -1, -2), max(ndim - 1, 1))
        t = self._per_camera(self.t_cam_world, ndim)
        return w @ R + t  # the matrix products of Camera.world_to_camera, one per camera

    def in_front(self, points_world: ArrayLike) -> NDArray:
        """Whether points lie in front of each camera (l_z > 0), shape (K, ...) bool."""
        return self.world_to_camera(points_world)[..., 2] > 0.0

    def _project_cam(self, l_cam: NDArray) -> NDArray:
        """Pixel coordinates (K, ..., 2) of camera points (K, ..., 3), as ``Camera._project_cam``."""
        ndim = l_cam.ndim - 1
        uv = np.stack([-l_cam[..., 0] / l_cam[..., 2], -l_cam[..., 1] / l_cam[..., 2]], axis=-1)
        uvd = distort(uv, self._coefficients(ndim)) if self.distortion is not None else uv
        c = self._per_camera(self.c, ndim)
        cs = self._per_camera(self.c * self.s_y, ndim)
        h = self._per_camera(self.h, ndim)
        p = np.empty_like(uvd)
        p[..., 0] = h[..., 0] - c * uvd[..., 0]
        p[..., 1] = h[..., 1] - cs * uvd[..., 1]
        return p

    def _dp_dl(self, l_cam: NDArray) -> NDArray:
        """∂p/∂l (K, ..., 2, 3) of camera points (K, ..., 3), as ``Camera._dp_dl``."""
        ndim = l_cam.ndim - 1
        inv_z = 1.0 / l_cam[..., 2]
        uv = np.stack([-l_cam[..., 0] * inv_z, -l_cam[..., 1] * inv_z], axis=-1)
        duv_dl = np.zeros(l_cam.shape[:-1] + (2, 3))
        duv_dl[..., 0, 0] = -inv_z
        duv_dl[..., 0, 2] = l_cam[..., 0] * inv_z**2
        duv_dl[..., 1, 1] = -inv_z
        duv_dl[..., 1, 2] = l_cam[..., 1] * inv_z**2
        if self.distortion is None:
            J = distort_jacobian(uv, None) @ duv_dl
        else:
            J = distort_jacobian(uv, self._coefficients(ndim)) @ duv_dl
        J[..., 0, :] *= self._per_camera(-self.c, ndim + 1)
        J[..., 1, :] *= self._per_camera(-self.c * self.s_y, ndim + 1)
        return J

    def project(self, points_world: ArrayLike) -> NDArray:
        """Project world points into every camera, (5.2) then (5.3) with distortion.

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points, metres.

        Returns
        -------
        ndarray, shape (K, ..., 2)
            Pixel coordinates; points behind a camera are projected too (see :meth:`in_front`).
        """
        return self._project_cam(self.world_to_camera(points_world))

    def project_jacobian(self, points_world: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """Projection into every camera, its Jacobian ∂p/∂w (5.12) and whether in front.

        Parameters
        ----------
        points_world : array_like, shape (..., 3)
            World points, metres.

        Returns
        -------
        p : ndarray, shape (K, ..., 2)
            Pixel coordinates.
        dp_dw : ndarray, shape (K, ..., 2, 3)
            px per metre: ∂p/∂l (5.10, with distortion) · R_cam_world (5.11).
        in_front : ndarray of bool, shape (K, ...)
            l_z > 0.
        """
        l_cam = self.world_to_camera(points_world)
        ndim = l_cam.ndim - 1
        J = self._dp_dl(l_cam) @ self._per_camera(self.R_cam_world, ndim)
        return self._project_cam(l_cam), J, l_cam[..., 2] > 0.0


_STACKS: dict[tuple[int, ...], CameraStack] = {}


def camera_stack(cameras: Sequence[Camera]) -> CameraStack:
    """The :class:`CameraStack` of these camera objects, built once and reused.

    An adjustment evaluates its rows hundreds of times with the same cameras; the stack is kept
    for the identical objects (cameras are immutable), a few rigs at a time.
    """
    cams = tuple(cameras)
    key = tuple(id(c) for c in cams)
    found = _STACKS.get(key)
    if found is not None and all(a is b for a, b in zip(found.cameras, cams, strict=True)):
        return found
    if len(_STACKS) >= 8:
        _STACKS.clear()
    stack = _STACKS[key] = CameraStack.from_cameras(cams)
    return stack
