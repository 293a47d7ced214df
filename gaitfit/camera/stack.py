"""K cameras as arrays: projection (5.2, 5.3) and its Jacobian (5.12) into every camera at once.

A fit or a triangulation of K views asks :class:`~gaitfit.camera.model.Camera` K times per
evaluation, each time a dozen numpy operations on a few points; the cost is those calls, not the
arithmetic. :class:`CameraStack` holds the same parameters stacked along a leading camera axis
and evaluates the model once for all of them: the pixel coordinates with the expressions of
:meth:`~gaitfit.camera.model.Camera.project` (equal bit for bit), ∂p/∂w = ∂p/∂l·R_cam_world with
the distortion's Jacobian and the rotation folded into two rows (the same terms regrouped, within
1e-15 relative), and :func:`~gaitfit.camera.model.undistort`'s Newton steps. A camera without
distortion has the coefficients 0, which the distortion model maps to the identity exactly
(``tests/camera/test_stack.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera.model import _UNDISTORT_TOL, Camera

__all__ = ["CameraStack", "camera_stack"]


def _readonly(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


@njit(cache=True, error_model="numpy")
def _distort_point(u: float, v: float, k: NDArray) -> tuple[float, float, float, float, float]:
    """(u_d, v_d) and ∂(u_d, v_d)/∂(u, v) = (D00, D01 = D10, D11) of one point.

    The terms of :meth:`CameraStack._distorted` in the same order (its values bit for bit).
    """
    k1, k2, p1, p2, k3 = k[0], k[1], k[2], k[3], k[4]
    uu, vv = u * u, v * v
    r2 = uu + vv
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    uu2, vv2 = uu + uu, vv + vv
    p1u2, p2u2 = (2.0 * p1) * u, (2.0 * p2) * u
    ud = u * radial + p1u2 * v + p2 * (r2 + uu2)
    vd = v * radial + p1 * (r2 + vv2) + p2u2 * v
    dradial = k1 + r2 * ((2.0 * k2) + (3.0 * k3) * r2)
    d00 = radial + uu2 * dradial + (2.0 * p1) * v + (6.0 * p2) * u
    d01 = (u + u) * v * dradial + p1u2 + (2.0 * p2) * v
    d11 = radial + vv2 * dradial + (6.0 * p1) * v + p2u2
    return ud, vd, d00, d01, d11


@njit(cache=True, error_model="numpy")
def _project_kernel(
    l_cam: NDArray, c: NDArray, s_y: NDArray, h: NDArray, dist: NDArray, R: NDArray, jacobian: bool
) -> tuple[NDArray, NDArray, NDArray]:
    """Pixels (K, M, 2), ∂p/∂w (K, M, 2, 3) (M = 0 rows without ``jacobian``) and l_z (K, M).

    The expressions of :meth:`~gaitfit.camera.model.Camera.project` (5.3) per point, and ∂p/∂w
    = ∂p/∂l·R_cam_world in two rows: c/l_z·(D00·a + D01·b) and c·s_y/l_z·(D01·a + D11·b) with
    a = R₀ + u·R₂, b = R₁ + v·R₂ the rows of R_cam_world and D the distortion's Jacobian (the
    identity without ``dist``, shape (K, 0)).
    """
    K, M = l_cam.shape[0], l_cam.shape[1]
    p, lz = np.empty((K, M, 2)), np.empty((K, M))
    J = np.empty((K, M if jacobian else 0, 2, 3))
    for k in range(K):
        ck, cs = c[k], c[k] * s_y[k]
        for m in range(M):
            z = l_cam[k, m, 2]
            u, v = -l_cam[k, m, 0] / z, -l_cam[k, m, 1] / z
            d00, d01, d11 = 1.0, 0.0, 1.0
            ud, vd = u, v
            if dist.shape[1]:
                ud, vd, d00, d01, d11 = _distort_point(u, v, dist[k])
            p[k, m, 0], p[k, m, 1], lz[k, m] = h[k, 0] - ck * ud, h[k, 1] - cs * vd, z
            if not jacobian:
                continue
            iz = 1.0 / z
            for j in range(3):
                a = R[k, 0, j] + u * R[k, 2, j]
                b = R[k, 1, j] + v * R[k, 2, j]
                if dist.shape[1]:
                    J[k, m, 0, j] = (ck * iz) * (d00 * a + d01 * b)
                    J[k, m, 1, j] = (cs * iz) * (d01 * a + d11 * b)
                else:
                    J[k, m, 0, j] = (ck * iz) * a
                    J[k, m, 1, j] = (cs * iz) * b
    return p, J, lz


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
    position : ndarray, shape (K, 3)
        Projection centres (world, m), :attr:`~gaitfit.camera.model.Camera.position`.
    """

    cameras: tuple[Camera, ...]
    R_cam_world: NDArray
    t_cam_world: NDArray
    c: NDArray
    s_y: NDArray
    h: NDArray
    distortion: NDArray | None
    opencv_projection: NDArray
    position: NDArray
    _constants: dict[int, dict[str, NDArray]] = field(default_factory=dict, init=False, repr=False)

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
            position=_readonly(np.stack([np.asarray(cam.position, dtype=float).reshape(3) for cam in cams])),
        )

    def __len__(self) -> int:
        return len(self.cameras)

    def _per_camera(self, a: NDArray, ndim: int) -> NDArray:
        """A per-camera array (K, ...) shaped to broadcast against (K, *batch) of ``ndim`` axes."""
        return a.reshape(a.shape[:1] + (1,) * (ndim - 1) + a.shape[1:])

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

    def _each_to_camera(self, points_world: ArrayLike) -> NDArray:
        """Camera coordinates (K, ..., 3) of each camera's own points (K, ..., 3).

        Raises
        ------
        ValueError
            If ``points_world`` is not of shape (K, ..., 3).
        """
        w = np.asarray(points_world, dtype=float)
        K = len(self)
        if w.ndim < 2 or w.shape[0] != K or w.shape[-1] != 3:
            raise ValueError(
                f"points_world must have shape ({K}, ..., 3) (one set per camera), got {w.shape}"
            )
        flat = w.reshape(K, -1, 3)  # a matrix product per camera, as Camera.world_to_camera
        return (flat @ np.swapaxes(self.R_cam_world, -1, -2) + self.t_cam_world[:, None, :]).reshape(w.shape)

    def in_front(self, points_world: ArrayLike) -> NDArray:
        """Whether points lie in front of each camera (l_z > 0), shape (K, ...) bool."""
        return self.world_to_camera(points_world)[..., 2] > 0.0

    def _repeated(self, M: int) -> dict[str, NDArray]:
        """Per-camera constants repeated to (K, M), kept per M.

        numpy's same-shape operations on a few points cost a third of broadcasting ones, and a fit
        asks for the same M again and again.
        """
        found = self._constants.get(M)
        if found is not None:
            return found
        K = len(self)
        columns = {"c": self.c, "cs": self.c * self.s_y, "h0": self.h[:, 0], "h1": self.h[:, 1]}
        if self.distortion is not None:
            k1, k2, p1, p2, k3 = self.distortion.T
            columns |= {"k1": k1, "k2": k2, "k3": k3, "p1": p1, "p2": p2, "one": np.ones(K)}
            columns |= {"2p1": 2.0 * p1, "2p2": 2.0 * p2, "6p1": 6.0 * p1, "6p2": 6.0 * p2}
            columns |= {"2k2": 2.0 * k2, "3k3": 3.0 * k3}
        found = {name: np.repeat(col[:, None], M, axis=1) for name, col in columns.items()}
        if len(self._constants) >= 8:
            self._constants.clear()
        self._constants[M] = found
        return found

    def _distorted(
        self, u: NDArray, v: NDArray, jacobian: bool
    ) -> tuple[NDArray, NDArray, tuple[NDArray, NDArray, NDArray] | None]:
        """(u_d, v_d) of :func:`~gaitfit.camera.model.distort` (its values) for u, v (K, M).

        With ``jacobian`` also ∂(u_d, v_d)/∂(u, v) as (D00, D01 = D10, D11), each (K, M); None
        without distortion (the identity) or ``jacobian``. The terms are those of
        :func:`~gaitfit.camera.model.distort` in the same order (2·x as x + x, exact).
        """
        if self.distortion is None:
            return u, v, None
        C = self._repeated(u.shape[1])
        uu, vv = u * u, v * v
        r2 = uu + vv
        radial = C["one"] + r2 * (C["k1"] + r2 * (C["k2"] + r2 * C["k3"]))
        uu2, vv2 = uu + uu, vv + vv
        p1u2, p2u2 = C["2p1"] * u, C["2p2"] * u
        ud = u * radial + p1u2 * v + C["p2"] * (r2 + uu2)
        vd = v * radial + C["p1"] * (r2 + vv2) + p2u2 * v
        if not jacobian:
            return ud, vd, None
        dradial = C["k1"] + r2 * (C["2k2"] + C["3k3"] * r2)  # d radial / d r²
        d00 = radial + uu2 * dradial + C["2p1"] * v + C["6p2"] * u
        d01 = (u + u) * v * dradial + p1u2 + C["2p2"] * v
        d11 = radial + vv2 * dradial + C["6p1"] * v + p2u2
        return ud, vd, (d00, d01, d11)

    def _project(
        self, points_world: ArrayLike, jacobian: bool, each: bool = False
    ) -> tuple[NDArray, NDArray | None, NDArray]:
        """Pixel coordinates (K, ..., 2), ∂p/∂w (K, ..., 2, 3) or None, and l_z (K, ...).

        The same points in every camera, or with ``each`` each camera's own (K, ..., 3).
        """
        l_cam = self._each_to_camera(points_world) if each else self.world_to_camera(points_world)
        K, shape = len(self), l_cam.shape[:-1]
        dist = self.distortion
        if dist is None:  # read-only as the coefficients (one compiled signature)
            dist = np.zeros((K, 0))
            dist.setflags(write=False)
        p, J, lz = _project_kernel(
            np.ascontiguousarray(l_cam).reshape(K, -1, 3),
            self.c,
            self.s_y,
            self.h,
            dist,
            self.R_cam_world,
            jacobian,
        )
        if not jacobian:
            return p.reshape(shape + (2,)), None, lz.reshape(shape)
        return p.reshape(shape + (2,)), J.reshape(shape + (2, 3)), lz.reshape(shape)

    def undistort(self, uv_distorted: NDArray, iterations: int = 20) -> NDArray:
        """:func:`~gaitfit.camera.model.undistort` of normalised coordinates (K, ..., 2) in every camera.

        The same Newton steps with the same stopping rule, with each camera's coefficients.
        """
        target = np.asarray(uv_distorted, dtype=float)
        if self.distortion is None:
            return target.copy()
        K, shape = len(self), target.shape
        tu, tv = target[..., 0].reshape(K, -1), target[..., 1].reshape(K, -1)
        u, v = tu.copy(), tv.copy()
        active = np.ones(u.shape, bool)
        for _ in range(iterations):
            ud, vd, D = self._distorted(u, v, jacobian=True)
            assert D is not None  # with distortion
            d00, d01, d11 = D
            ru, rv = ud - tu, vd - tv
            det = d00 * d11 - d01 * d01
            du = (d11 * ru - d01 * rv) / det
            dv = (-d01 * ru + d00 * rv) / det
            u = np.where(active, u - du, u)
            v = np.where(active, v - dv, v)
            active &= (np.abs(du) > _UNDISTORT_TOL * (1.0 + np.abs(u))) | (
                np.abs(dv) > _UNDISTORT_TOL * (1.0 + np.abs(v))
            )  # nan: done
            if not active.any():
                break
        return np.stack([u, v], axis=-1).reshape(shape)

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
        return self._project(points_world, jacobian=False)[0]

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
        p, J, lz = self._project(points_world, jacobian=True)
        assert J is not None  # asked for
        return p, J, lz > 0.0

    def project_jacobian_each(self, points_world: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`project_jacobian` of each camera's own points, and their depths l_z.

        For points that differ from camera to camera (a cone's outline depends on where it is seen
        from), in one evaluation: camera k projects ``points_world[k]``.

        Parameters
        ----------
        points_world : array_like, shape (K, ..., 3)
            World points of every camera, metres.

        Returns
        -------
        p : ndarray, shape (K, ..., 2)
            Pixel coordinates.
        dp_dw : ndarray, shape (K, ..., 2, 3)
            px per metre, as :meth:`project_jacobian`.
        l_z : ndarray, shape (K, ...)
            Depths in the cameras (m), > 0 in front.

        Raises
        ------
        ValueError
            If ``points_world`` is not of shape (K, ..., 3).
        """
        p, J, lz = self._project(points_world, jacobian=True, each=True)
        assert J is not None  # asked for
        return p, J, lz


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
