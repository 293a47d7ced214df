"""Bundle adjustment of all cameras together in the world frame (Calow 2005, app. G; R12.1).

The unknowns are, per camera, its position, an increment δ of its orientation and the chosen
interior parameters (``c hx hy s_y k1 k2 p1 p2 k3``); per 3-D point its coordinates; per board
view the board's pose. Orientations are updated multiplicatively, R ← exp([δ]×)·R, so neither a
portrait camera nor a board turned by 90° meets a gimbal lock; the cameras are returned with the
angles ω, φ, κ of (5.1) and σ̂ propagated from δ.

Rows (all through :func:`gaitfit.estimation.adjust`):

* an image measurement of a point: p = h − c·[u_d, s_y·v_d] (5.3 with distortion) of
  l = R_cam_world·(w − position), with ∂p/∂w = ∂p/∂l·R_cam_world (5.12),
  ∂p/∂position = −∂p/∂w and ∂p/∂δ = ∂p/∂w·[w − position]×;
* a board corner: the same projection of w = R_b·X + t_b, with ∂w/∂t_b = I and
  ∂w/∂δ_b = −[R_b·X]×; the pose of the datum view is not an unknown;
* a known coordinate of a control (XYZ), planimetric (XY) or height (Z) point: a direct
  observation with its σ.

The redundancy r = n − u (G.1) is the adjustment's; a rank defect is reported with the names of
the undetermined parameters (``cam2.position_x``, ``P07.z`` …).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from gaitfit.camera.model import INTERIOR_NAMES, Camera, euler_from_rotation
from gaitfit.errors import InputError
from gaitfit.estimation import AdjustmentResult, RowBlock, adjust, prior_rows

__all__ = [
    "POSE_NAMES",
    "BoardObservations",
    "BundleResult",
    "PointObservations",
    "bundle_adjust",
    "camera_rows",
    "expand_interior",
    "skew",
]

#: Names of the six pose unknowns of a camera (position, orientation increment).
POSE_NAMES = ("position_x", "position_y", "position_z", "rot_x", "rot_y", "rot_z")
#: Short names accepted for groups of interior parameters.
_ALIASES = {"h": ("hx", "hy"), "distortion": ("k1", "k2", "p1", "p2", "k3")}


def expand_interior(names: Sequence[str]) -> tuple[str, ...]:
    """Interior parameter names with the short names expanded (``h`` → ``hx hy`` …), in order, unique."""
    return tuple(dict.fromkeys(m for n in names for m in _ALIASES.get(n, (n,))))


def skew(v: ArrayLike) -> NDArray:
    """Cross-product matrices [v]×, shape (..., 3, 3), with [v]×·a = v × a."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


@dataclass(frozen=True, eq=False)
class PointObservations:
    """Image measurements of 3-D points (an LED, marks).

    Attributes
    ----------
    camera : ndarray of int, shape (M,)
        Index of the camera of each measurement.
    point : ndarray of int, shape (M,)
        Index of the point.
    xy_px : ndarray, shape (M, 2)
        Measured pixel coordinates.
    """

    camera: NDArray
    point: NDArray
    xy_px: NDArray


@dataclass(frozen=True, eq=False)
class BoardObservations:
    """Corners of a planar board seen in several views (frames) by several cameras.

    Attributes
    ----------
    object_points : ndarray, shape (C, 3)
        Corner coordinates in the board frame, metres.
    camera, view, corner : ndarray of int, shape (M,)
        Camera index, view index (into ``poses``) and corner index of each measurement.
    xy_px : ndarray, shape (M, 2)
        Measured pixel coordinates.
    poses : ndarray, shape (V, 4, 4)
        Starting board poses T_world_board of the views.
    datum_view : int or None
        The view whose pose is held fixed (it defines the world frame); None when the datum
        comes from elsewhere (known points).
    """

    object_points: NDArray
    camera: NDArray
    view: NDArray
    corner: NDArray
    xy_px: NDArray
    poses: NDArray
    datum_view: int | None


@dataclass(frozen=True, eq=False)
class BundleResult:
    """Outcome of :func:`bundle_adjust`.

    Attributes
    ----------
    cameras : tuple of Camera
        The adjusted cameras (angles ω, φ, κ of (5.1)).
    points : ndarray, shape (P, 3)
        Adjusted 3-D points, metres.
    point_sd : ndarray, shape (P, 3)
        Their σ̂, metres.
    board_poses : ndarray, shape (V, 4, 4)
        Adjusted T_world_board of the board views.
    adjustment : AdjustmentResult
        σ̂0, redundancy, rank, covariance of the camera unknowns, residuals.
    interior : tuple of tuple of str
        The interior parameters adjusted per camera.
    camera_cols : tuple of ndarray
        State columns of each camera (6 pose + its interior).
    camera_covariance : ndarray, shape (Σ, Σ)
        Covariance of all camera columns (concatenated in camera order), state units
        (m, rad of δ, px …).
    parameters : tuple of dict
        Per camera: name → (value, σ̂) in file units: position m, omega/phi/kappa deg, c hx hy px,
        s_y and distortion unitless; σ̂ is None for an interior parameter held fixed.
    point_residuals_px : ndarray, shape (M, 2)
        Model − measured of each point measurement.
    board_residuals_px : ndarray, shape (Mb, 2)
        Model − measured of each board corner.
    """

    cameras: tuple[Camera, ...]
    points: NDArray
    point_sd: NDArray
    board_poses: NDArray
    adjustment: AdjustmentResult
    interior: tuple[tuple[str, ...], ...]
    camera_cols: tuple[NDArray, ...]
    camera_covariance: NDArray
    parameters: tuple[dict[str, tuple[float, float | None]], ...]
    point_residuals_px: NDArray
    board_residuals_px: NDArray


# ---------------------------------------------------------------------------------------------
# the state


@dataclass(frozen=True)
class _Layout:
    cameras: tuple[Camera, ...]  # starting cameras: the fixed interior parameters come from them
    interior: tuple[tuple[int, ...], ...]  # indices into INTERIOR_NAMES per camera
    cam_start: tuple[int, ...]
    n_points: int
    point_start: int
    view_start: NDArray  # (V,) first column of each board view, −1 for the datum view
    u: int
    rot_slots: NDArray  # columns holding rotation vectors, (R, 3)

    def cam_cols(self, k: int) -> NDArray:
        return np.arange(self.cam_start[k], self.cam_start[k] + 6 + len(self.interior[k]))


def _layout(cameras: Sequence[Camera], interior: Sequence[Sequence[str]], n_points: int, n_views: int,
            datum_view: int | None) -> _Layout:  # fmt: skip
    idx = []
    for k, given in enumerate(interior):
        names = expand_interior(given)
        bad = [n for n in names if n not in INTERIOR_NAMES]
        if bad:
            raise InputError(f"interior: unknown parameter {bad[0]!r} of {cameras[k].name} "
                             f"(choose from {' '.join(INTERIOR_NAMES)})")  # fmt: skip
        idx.append(tuple(sorted({INTERIOR_NAMES.index(n) for n in names})))
    starts, col = [], 0
    rot = []
    for k in range(len(cameras)):
        starts.append(col)
        rot.append(np.arange(col + 3, col + 6))
        col += 6 + len(idx[k])
    point_start = col
    col += 3 * n_points
    view_start = np.full(n_views, -1, np.intp)
    for v in range(n_views):
        if v == datum_view:
            continue
        view_start[v] = col
        rot.append(np.arange(col + 3, col + 6))
        col += 6
    return _Layout(tuple(cameras), tuple(idx), tuple(starts), n_points, point_start, view_start, col,
                   np.array(rot, np.intp).reshape(-1, 3))  # fmt: skip


def _camera_state(cam: Camera, interior: tuple[int, ...]) -> NDArray:
    values = _interior_values(cam)
    rotvec = Rotation.from_matrix(cam.R_world_cam).as_rotvec()
    return np.concatenate([cam.position, rotvec, values[list(interior)]])


def _interior_values(cam: Camera) -> NDArray:
    dist = np.zeros(5) if cam.distortion is None else cam.distortion
    return np.concatenate([[cam.c, cam.h[0], cam.h[1], cam.s_y], dist])


def _camera_from_state(lay: _Layout, k: int, x: NDArray) -> Camera:
    start = lay.cam_cols(k)
    s = x[start]
    base = lay.cameras[k]
    values = _interior_values(base)
    values[list(lay.interior[k])] = s[6:]
    has_dist = base.distortion is not None or any(i >= 4 for i in lay.interior[k])
    R_world_cam = Rotation.from_rotvec(s[3:6]).as_matrix()
    return base.replace(
        c=values[0], h=values[1:3], s_y=values[3], position=s[:3],
        rotation=euler_from_rotation(R_world_cam), distortion=values[4:] if has_dist else None,
    )  # fmt: skip


def _view_pose(lay: _Layout, x: NDArray, poses0: NDArray, v: int) -> NDArray:
    if lay.view_start[v] < 0:
        return poses0[v]
    s = np.array(x[lay.view_start[v] : lay.view_start[v] + 6])
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(s[3:]).as_matrix()
    T[:3, 3] = s[:3]
    return T


def _update(lay: _Layout) -> Callable[[NDArray, NDArray], NDArray]:
    def update(x: NDArray, dx: NDArray) -> NDArray:
        out = x + dx
        if lay.rot_slots.size:
            r = Rotation.from_rotvec(dx[lay.rot_slots]) * Rotation.from_rotvec(x[lay.rot_slots])
            out[lay.rot_slots] = r.as_rotvec()
        return out

    return update


# ---------------------------------------------------------------------------------------------
# rows


def camera_rows(
    cam: Camera, interior: Sequence[int], points_world: NDArray
) -> tuple[NDArray, NDArray, NDArray]:
    """Projection of world points and its Jacobians with respect to the camera and the points.

    Parameters
    ----------
    cam : Camera
        The camera at the current state.
    interior : sequence of int
        Indices (into ``INTERIOR_NAMES``) of the adjusted interior parameters.
    points_world : ndarray, shape (n, 3)
        World points, metres.

    Returns
    -------
    p : ndarray, shape (n, 2)
        Pixel coordinates.
    dp_dcam : ndarray, shape (n, 2, 6 + len(interior))
        ∂p/∂(position, δ, interior): position in px/m, δ in px/rad.
    dp_dw : ndarray, shape (n, 2, 3)
        ∂p/∂w, px/m.
    """
    l_cam = cam.world_to_camera(points_world)
    p, J_int = cam.interior_jacobian(l_cam)
    dp_dw = cam.dp_dl(l_cam) @ cam.T_cam_world[:3, :3]
    d = points_world - cam.position
    J = np.concatenate([-dp_dw, dp_dw @ skew(d), J_int[..., list(interior)]], axis=-1)
    return p, J, dp_dw


def _names(lay: _Layout, point_names: Sequence[str]) -> list[str]:
    names = []
    for k, cam in enumerate(lay.cameras):
        names += [f"{cam.name}.{n}" for n in POSE_NAMES]
        names += [f"{cam.name}.{INTERIOR_NAMES[i]}" for i in lay.interior[k]]
    names += [f"{p}.{a}" for p in point_names for a in "xyz"]
    for v, s in enumerate(lay.view_start):
        if s >= 0:
            names += [f"view{v}.{n}" for n in ("tx", "ty", "tz", "rot_x", "rot_y", "rot_z")]
    return names


def _check_observations(n_cams: int, n_points: int, obs: PointObservations | None,
                        boards: BoardObservations | None) -> None:  # fmt: skip
    if obs is not None:
        if obs.xy_px.shape != (obs.camera.size, 2) or obs.point.shape != obs.camera.shape:
            raise InputError("point observations: camera, point and xy_px disagree in length")
        if obs.camera.size and (obs.camera.min() < 0 or obs.camera.max() >= n_cams):
            raise InputError("point observations: a camera index is out of range")
        if obs.point.size and (obs.point.min() < 0 or obs.point.max() >= n_points):
            raise InputError("point observations: a point index is out of range")
    if boards is not None:
        m = boards.camera.size
        if boards.xy_px.shape != (m, 2) or boards.view.shape != (m,) or boards.corner.shape != (m,):
            raise InputError("board observations: camera, view, corner and xy_px disagree in length")
        if m and (boards.camera.max() >= n_cams or boards.view.max() >= len(boards.poses)
                  or boards.corner.max() >= len(boards.object_points)):  # fmt: skip
            raise InputError("board observations: an index is out of range")


@dataclass(frozen=True)
class _Problem:
    lay: _Layout
    x0: NDArray
    names: list[str]
    evaluate: Callable[[NDArray], list[RowBlock]]
    update: Callable[[NDArray, NDArray], NDArray]
    n_points: int
    n_views: int


def _interior_per_camera(
    interior: Sequence[str] | Sequence[Sequence[str]], n_cams: int
) -> list[tuple[str, ...]]:
    """The adjusted interior names of each camera: one list for all, or one list per camera."""
    if isinstance(interior, str) or all(isinstance(n, str) for n in interior):
        return [tuple(n for n in interior if isinstance(n, str))] * n_cams  # (every n is a str)
    per_cam = [tuple(n) for n in interior]
    if len(per_cam) != n_cams:
        raise InputError(f"interior: {len(per_cam)} lists for {n_cams} cameras")
    return per_cam


def _start_state(
    lay: _Layout, cams: tuple[Camera, ...], X0: NDArray, boards: BoardObservations | None
) -> NDArray:
    """The starting parameters: each camera's, the points (0 where not known), the free board views' poses."""
    x0 = np.zeros(lay.u)
    for k, cam in enumerate(cams):
        x0[lay.cam_cols(k)] = _camera_state(cam, lay.interior[k])
    x0[lay.point_start : lay.point_start + 3 * len(X0)] = np.where(np.isfinite(X0), X0, 0.0).ravel()
    if boards is not None:
        for v, T in enumerate(boards.poses):
            start = lay.view_start[v]
            if start >= 0:
                x0[start : start + 3] = T[:3, 3]
                x0[start + 3 : start + 6] = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    return x0


def _point_image_rows(lay: _Layout, cams_x: Sequence[Camera], X: NDArray, obs: PointObservations,
                      sigma_px: float) -> list[RowBlock]:  # fmt: skip
    """The image rows of the points: one block of two rows per measurement, camera by camera."""
    blocks: list[RowBlock] = []
    for k, cam in enumerate(cams_x):
        sel = np.flatnonzero(obs.camera == k)
        if not sel.size:
            continue
        j = obs.point[sel]
        p, Jc, Jw = camera_rows(cam, lay.interior[k], X[j])
        r = obs.xy_px[sel] - p
        cc = lay.cam_cols(k)
        for i in range(sel.size):
            pc = lay.point_start + 3 * j[i] + np.arange(3)
            blocks.append(RowBlock(np.concatenate([cc, pc]), np.hstack([Jc[i], Jw[i]]), r[i],
                                   np.full(2, sigma_px), "image", np.full(2, k)))  # fmt: skip
    return blocks


def _board_image_rows(lay: _Layout, x: NDArray, cams_x: Sequence[Camera], boards: BoardObservations,
                      sigma_px: float) -> list[RowBlock]:  # fmt: skip
    """The image rows of the board corners: one block per camera and view (the datum view's pose held)."""
    blocks: list[RowBlock] = []
    n_views = len(boards.poses)
    order = np.lexsort((boards.view, boards.camera))
    cam_v = boards.camera[order] * (n_views + 1) + boards.view[order]
    cuts = np.flatnonzero(np.diff(cam_v)) + 1
    for sel in np.split(order, cuts):
        k, v = int(boards.camera[sel[0]]), int(boards.view[sel[0]])
        T = _view_pose(lay, x, boards.poses, v)
        RX = boards.object_points[boards.corner[sel]] @ T[:3, :3].T
        p, Jc, Jw = camera_rows(cams_x[k], lay.interior[k], RX + T[:3, 3])
        r = (boards.xy_px[sel] - p).ravel()
        cc = lay.cam_cols(k)
        if lay.view_start[v] >= 0:
            Jv = np.concatenate([Jw, -Jw @ skew(RX)], axis=-1)
            J = np.concatenate([Jc, Jv], axis=-1).reshape(-1, cc.size + 6)
            cols = np.concatenate([cc, lay.view_start[v] + np.arange(6)])
        else:
            J, cols = Jc.reshape(-1, cc.size), cc
        blocks.append(RowBlock(cols, J, r, np.full(r.size, sigma_px), "image",
                               np.full(r.size, k)))  # fmt: skip
    return blocks


def _setup(
    cameras: Sequence[Camera],
    interior: Sequence[str] | Sequence[Sequence[str]],
    points: ArrayLike | None,
    point_names: Sequence[str] | None,
    point_observations: PointObservations | None,
    known_xyz: ArrayLike | None,
    known_sigma_m: ArrayLike | None,
    boards: BoardObservations | None,
    sigma_px: float,
) -> _Problem:
    """The checked inputs as a problem: layout, starting state, names and the rows at a state."""
    cams = tuple(cameras)
    if not cams:
        raise InputError("bundle_adjust: no cameras")
    per_cam = _interior_per_camera(interior, len(cams))
    X0 = np.zeros((0, 3)) if points is None else np.asarray(points, dtype=float).reshape(-1, 3)
    P = len(X0)
    names_p = [f"P{j}" for j in range(P)] if point_names is None else list(point_names)
    known = np.full((P, 3), np.nan) if known_xyz is None else np.asarray(known_xyz, float).reshape(P, 3)
    ksig = np.full((P, 3), 0.001) if known_sigma_m is None else np.asarray(known_sigma_m, float).reshape(P, 3)
    _check_observations(len(cams), P, point_observations, boards)
    n_views = 0 if boards is None else len(boards.poses)
    lay = _layout(cams, per_cam, P, n_views, None if boards is None else boards.datum_view)
    x0 = _start_state(lay, cams, X0, boards)
    known_idx = np.flatnonzero(np.isfinite(known).ravel())

    def evaluate(x: NDArray) -> list[RowBlock]:
        blocks: list[RowBlock] = []
        cams_x = [_camera_from_state(lay, k, x) for k in range(len(cams))]
        X = x[lay.point_start : lay.point_start + 3 * P].reshape(P, 3)
        if point_observations is not None:
            blocks += _point_image_rows(lay, cams_x, X, point_observations, sigma_px)
        if boards is not None:
            blocks += _board_image_rows(lay, x, cams_x, boards, sigma_px)
        if known_idx.size:
            cols = lay.point_start + known_idx
            blocks.append(prior_rows(x, known.ravel()[known_idx], ksig.ravel()[known_idx], cols, "known"))
        return blocks

    return _Problem(lay, x0, _names(lay, names_p), evaluate, _update(lay), P, n_views)


def bundle_adjust(
    cameras: Sequence[Camera],
    *,
    interior: Sequence[str] | Sequence[Sequence[str]] = ("c", "hx", "hy"),
    points: ArrayLike | None = None,
    point_names: Sequence[str] | None = None,
    point_observations: PointObservations | None = None,
    known_xyz: ArrayLike | None = None,
    known_sigma_m: ArrayLike | None = None,
    boards: BoardObservations | None = None,
    sigma_px: float = 0.5,
    robust: Literal["huber", "tukey"] | None = "huber",
    max_iterations: int = 300,
    tol: float = 1e-8,
) -> BundleResult:
    """Adjust all cameras, points and board poses together (app. G, R12.1).

    Parameters
    ----------
    cameras : sequence of Camera
        Starting cameras (rough poses are fine, R12.3); interior parameters not adjusted are
        kept from them.
    interior : sequence of str, or one sequence per camera
        Interior parameters to adjust, from ``c hx hy s_y k1 k2 p1 p2 k3`` (``h`` stands for
        ``hx hy``, ``distortion`` for all five coefficients).
    points : array_like, shape (P, 3), optional
        Starting coordinates of the 3-D points, metres.
    point_names : sequence of str, optional
        Names of the points (for messages); ``P0``, ``P1`` … by default.
    point_observations : PointObservations, optional
        Image measurements of the points.
    known_xyz : array_like, shape (P, 3), optional
        Known coordinates (control XYZ, planimetric XY, height Z), nan where unknown.
    known_sigma_m : array_like, shape (P, 3), optional
        σ of the known coordinates, metres (default 0.001).
    boards : BoardObservations, optional
        Board corners in views.
    sigma_px : float
        σ of an image measurement, px.
    robust : {"huber", "tukey", None}
        Robust re-weighting of the image rows.
    max_iterations : int
        Maximum number of linearisations.
    tol : float
        Relative step / cost-decrease tolerance (see :func:`gaitfit.estimation.adjust`); 1e-8 is
        far below what the cameras' σ̂ can resolve and spares the robust re-weighting's slow tail.

    Returns
    -------
    BundleResult

    Raises
    ------
    InputError
        Inconsistent inputs (lengths, indices, unknown interior names).
    """
    prob = _setup(cameras, interior, points, point_names, point_observations, known_xyz, known_sigma_m,
                  boards, sigma_px)  # fmt: skip
    lay, P, n_views, cams = prob.lay, prob.n_points, prob.n_views, prob.lay.cameras
    cam_cols = tuple(lay.cam_cols(k) for k in range(len(cams)))
    all_cam_cols = np.concatenate(cam_cols)
    res = adjust(
        prob.evaluate, prob.x0, prob.names, max_iterations=max_iterations, tol=tol, update=prob.update,
        robust=robust, robust_kinds=["image"], covariance_cols=all_cam_cols.tolist(),
    )  # fmt: skip
    x = res.x
    cams_out = tuple(_camera_from_state(lay, k, x) for k in range(len(cams)))
    X = x[lay.point_start : lay.point_start + 3 * P].reshape(P, 3).copy()
    X_sd = res.sd[lay.point_start : lay.point_start + 3 * P].reshape(P, 3).copy()
    poses = np.zeros((0, 4, 4))
    if boards is not None:
        poses = np.array([_view_pose(lay, x, boards.poses, v) for v in range(n_views)]).reshape(-1, 4, 4)
    pos = {c: i for i, c in enumerate(res.covariance_cols)}
    sel = [pos[c] for c in all_cam_cols]
    K = np.asarray(res.covariance)[np.ix_(sel, sel)]
    params = []
    offset = 0
    for k, cam in enumerate(cams_out):
        n = cam_cols[k].size
        params.append(_parameters(cam, lay.interior[k], K[offset : offset + n, offset : offset + n]))
        offset += n
    pr = np.zeros((0, 2))
    br = np.zeros((0, 2))
    if point_observations is not None and point_observations.camera.size:
        pr = np.zeros((point_observations.camera.size, 2))
        for k, cam in enumerate(cams_out):
            sel_k = point_observations.camera == k
            pr[sel_k] = cam.project(X[point_observations.point[sel_k]]) - point_observations.xy_px[sel_k]
    if boards is not None and boards.camera.size:
        br = np.zeros((boards.camera.size, 2))
        w = np.einsum("mij,mj->mi", poses[boards.view][:, :3, :3], boards.object_points[boards.corner])
        w += poses[boards.view][:, :3, 3]
        for k, cam in enumerate(cams_out):
            sel_k = boards.camera == k
            br[sel_k] = cam.project(w[sel_k]) - boards.xy_px[sel_k]
    return BundleResult(
        cameras=cams_out, points=X, point_sd=X_sd, board_poses=poses, adjustment=res,
        interior=tuple(tuple(INTERIOR_NAMES[i] for i in ix) for ix in lay.interior),
        camera_cols=cam_cols, camera_covariance=K, parameters=tuple(params),
        point_residuals_px=pr, board_residuals_px=br,
    )  # fmt: skip


def _euler_jacobian(R_world_cam: NDArray, step: float = 1e-7) -> NDArray:
    """∂(ω, φ, κ)/∂δ at R (R ← exp([δ]×)·R), by central differences (F.1), shape (3, 3)."""
    J = np.zeros((3, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = step
        a = euler_from_rotation(Rotation.from_rotvec(e).as_matrix() @ R_world_cam)
        b = euler_from_rotation(Rotation.from_rotvec(-e).as_matrix() @ R_world_cam)
        J[:, i] = (np.angle(np.exp(1j * (a - b)))) / (2 * step)
    return J


def camera_parameter_covariance(cam: Camera, K_state: NDArray, n_interior: int) -> NDArray:
    """Covariance of (position, ω, φ, κ, interior) from that of (position, δ, interior)."""
    T = np.eye(6 + n_interior)
    T[3:6, 3:6] = _euler_jacobian(cam.R_world_cam)
    return T @ K_state @ T.T


def _parameters(
    cam: Camera, interior: tuple[int, ...], K_state: NDArray
) -> dict[str, tuple[float, float | None]]:
    K = camera_parameter_covariance(cam, K_state, len(interior))
    sd = np.sqrt(np.clip(np.diag(K), 0.0, None))
    sd = np.where(np.isfinite(np.diag(K)), sd, np.nan)
    out: dict[str, tuple[float, float | None]] = {}
    for i, a in enumerate("xyz"):
        out[f"position_{a}"] = (float(cam.position[i]), float(sd[i]))
    for i, a in enumerate(("omega", "phi", "kappa")):
        out[a] = (float(np.degrees(cam.rotation[i])), float(np.degrees(sd[3 + i])))
    values = _interior_values(cam)
    sd_int = dict(zip(interior, sd[6:], strict=True))
    for i, n in enumerate(INTERIOR_NAMES):
        if i >= 4 and cam.distortion is None:
            continue
        out[n] = (float(values[i]), float(sd_int[i]) if i in sd_int else None)  # None: held fixed
    return out
