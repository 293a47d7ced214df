"""Lenses and the starting rig from board detections (docs/calibration.md, app. G).

1. :func:`calibrate_intrinsics` calibrates each camera's lens (``cv2.calibrateCamera``);
2. :func:`board_poses` and :func:`initial_rig` give every camera's pose and every board pose in the
   world frame of the board at ``origin_frame``: the starting values of the bundle;
3. :func:`corner_rms` states a lens's reprojection RMS on the corners (ours beside another tool's).

The conventions are those of :mod:`gaitfit.calibration.boards`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.calibration.boards import MIN_CHARUCO_CORNERS, Board, BoardDetections
from gaitfit.camera.model import Camera
from gaitfit.errors import InputError, MeasurementError
from gaitfit.geometry.transforms import invert_rigid

__all__ = ["Intrinsics", "board_poses", "calibrate_intrinsics", "corner_rms", "initial_rig"]

#: Intrinsics need the board in at least this many distinct positions.
MIN_VIEWS = 4
#: Two views are the same position when their shared corners move less than this fraction of the
#: image diagonal on average (a board lying still, a video paused).
_DISTINCT_FRACTION = 0.002
#: T_world_board at the origin frame: x along the columns, y against the rows, z out of the face.
_WORLD_FROM_BOARD = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True, eq=False)
class Intrinsics:
    """One camera's lens from ``cv2.calibrateCamera``.

    Parameters
    ----------
    K : ndarray, shape (3, 3)
        Camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], px.
    dist : ndarray, shape (5,)
        ``[k1, k2, p1, p2, k3]``.
    rms_px : float
        Reprojection RMS over the views used, px.
    n_views : int
        Number of views used.
    per_view_rms : ndarray, shape (n_views,)
        RMS of each view, px.
    frames : ndarray of int, shape (n_views,)
        The frames used.

    Raises
    ------
    InputError
        K is not (3, 3), or ``dist`` has fewer than 4 or non-zero terms beyond k3 (a shorter
        ``dist`` is padded with zeros; arrays are stored read-only).
    """

    K: NDArray
    dist: NDArray
    rms_px: float
    n_views: int
    per_view_rms: NDArray
    frames: NDArray

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(f"Intrinsics.K must be a finite (3, 3) matrix, got shape {K.shape}")
        d = np.array(self.dist, dtype=float).reshape(-1)
        if d.size < 4 or np.any(d[5:] != 0) or not np.all(np.isfinite(d)):
            raise InputError(f"Intrinsics.dist must be k1 k2 p1 p2 [k3] (finite), got {d.tolist()}")
        d5 = np.zeros(5)
        d5[: min(5, d.size)] = d[:5]
        per_view = np.array(self.per_view_rms, dtype=float).reshape(-1)
        frames = np.array(self.frames, dtype=int).reshape(-1)
        for name, arr in (("K", K), ("dist", d5), ("per_view_rms", per_view), ("frames", frames)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "rms_px", float(self.rms_px))
        object.__setattr__(self, "n_views", int(self.n_views))

    @classmethod
    def from_opencv(cls, K: ArrayLike, dist: ArrayLike | None) -> Intrinsics:
        """A lens from elsewhere (another tool's K and distortion), with no views of its own."""
        no_views = np.zeros(0), np.zeros(0, dtype=int)  # per_view_rms, frames
        return cls(np.asarray(K), np.zeros(5) if dist is None else np.asarray(dist), math.nan, 0, *no_views)


def _usable_views(board: Board, detections: BoardDetections) -> list[tuple[int, NDArray, NDArray]]:
    """Views with enough corners, not all on one line."""
    obj = board.object_points()
    minimum = MIN_CHARUCO_CORNERS if board.type == "charuco" else board.n_corners
    out = []
    for frame, ids, xy in detections.views():
        if ids.size < minimum or np.any(ids < 0) or np.any(ids >= board.n_corners):
            continue
        pts = obj[ids, :2] - obj[ids, :2].mean(axis=0)
        s = np.linalg.svd(pts, compute_uv=False)
        if s[1] > 0.05 * s[0]:
            out.append((frame, ids, xy))
    return out


def _distinct(board: Board, views: list, image_size: tuple[int, int]) -> list:
    """Drop views whose corners lie where an earlier kept view's do (the board did not move)."""
    limit = _DISTINCT_FRACTION * math.hypot(*image_size)
    kept: list = []
    dense = np.full((0, board.n_corners, 2), np.nan)
    for view in views:
        d = np.full((board.n_corners, 2), np.nan)
        d[view[1]] = view[2]
        if kept:
            moved = np.linalg.norm(dense - d, axis=2)
            shared = np.isfinite(moved)
            counts = shared.sum(axis=1)
            mean = np.where(
                counts > 0, np.where(shared, moved, 0.0).sum(axis=1) / np.maximum(counts, 1), np.inf
            )
            if np.any((counts >= 4) & (mean < limit)):
                continue
        kept.append(view)
        dense = np.concatenate([dense, d[None]])
    return kept


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def calibrate_intrinsics(
    board: Board, detections: BoardDetections, max_views: int = 60, flags: int = 0
) -> Intrinsics:
    """Calibrate one camera's lens from its board views (``cv2.calibrateCamera``).

    Views need ≥ 6 corners (ChArUco; the object points of the detected ids) or the full pattern
    (checkerboard), not all on a line; views where the board stands where it stood in an earlier
    view (mean corner motion below 0.2 % of the image diagonal) are dropped. Up to ``max_views``
    views evenly spread over the rest are calibrated; views whose RMS exceeds max(1 px, 3 × the
    median) are dropped once and the calibration repeated.

    Parameters
    ----------
    board : Board
        The board.
    detections : BoardDetections
        The camera's detections.
    max_views : int
        Most views used (calibrateCamera's cost grows with them).
    flags : int
        OpenCV calibration flags that keep the 5-coefficient model (e.g. ``cv2.CALIB_FIX_K3`` for a
        board too small to determine k3).

    Returns
    -------
    Intrinsics

    Raises
    ------
    MeasurementError
        Fewer than 4 usable or distinct views, naming the camera.
    """
    import cv2

    views = _usable_views(board, detections)
    name = detections.camera
    if len(views) < MIN_VIEWS:
        found = "in no frame" if not views else f"in only {_count(len(views), 'frame')}"
        raise MeasurementError(f"{name}: the board was found {found}; need at least {MIN_VIEWS}")
    distinct = _distinct(board, views, detections.image_size)
    if len(distinct) < MIN_VIEWS:
        raise MeasurementError(
            f"{name}: the board was found in {len(views)} frames but at only "
            f"{_count(len(distinct), 'distinct position')}; need at least {MIN_VIEWS} (move or turn "
            "the board between views)"
        )
    if len(distinct) > max_views:
        pick = np.unique(np.round(np.linspace(0, len(distinct) - 1, max_views)).astype(int))
        distinct = [distinct[i] for i in pick]
    obj = board.object_points()

    def run(vs: list) -> tuple[float, NDArray, NDArray, NDArray]:
        op = [obj[ids].astype(np.float32).reshape(-1, 1, 3) for _, ids, _ in vs]
        ip = [xy.astype(np.float32).reshape(-1, 1, 2) for _, _, xy in vs]
        out = cv2.calibrateCameraExtended(op, ip, detections.image_size, None, None, flags=flags)  # type: ignore[call-overload]  # cv2 stubs: K and dist may be None (OpenCV allocates them)
        rms, K, dist, per_view = out[0], out[1], out[2], out[7]
        return (
            float(rms),
            np.asarray(K, float),
            np.asarray(dist, float).reshape(-1),
            np.asarray(per_view).reshape(-1),
        )

    try:
        rms, K, dist, per_view = run(distinct)
        bad = per_view > max(1.0, 3.0 * float(np.median(per_view)))
        if bad.any() and (~bad).sum() >= MIN_VIEWS:
            distinct = [v for v, b in zip(distinct, bad, strict=True) if not b]
            rms, K, dist, per_view = run(distinct)
    except cv2.error as exc:
        raise MeasurementError(f"{name}: calibrateCamera failed ({' '.join(str(exc).split())})") from None
    frames = np.array([f for f, _, _ in distinct], dtype=int)
    return Intrinsics(K, dist, rms, len(distinct), per_view, frames)


# ---------------------------------------------------------------------------------- poses
def _pnp(obj: NDArray, xy: NDArray, K: NDArray, dist: NDArray) -> NDArray | None:
    """T_cam_board (4, 4) of one planar view: IPPE, refined by Levenberg–Marquardt."""
    import cv2

    o = obj.astype(np.float64).reshape(-1, 1, 3)
    p = xy.astype(np.float64).reshape(-1, 1, 2)
    try:
        ok, rvec, tvec = cv2.solvePnP(o, p, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(o, p, K, dist, rvec, tvec)
    except cv2.error:
        return None
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.reshape(3)
    return T


def board_poses(board: Board, detections: BoardDetections, intrinsics: Intrinsics) -> dict[int, NDArray]:
    """The board's pose in each usable view of one camera (``cv2.solvePnP``, IPPE + LM refinement).

    Parameters
    ----------
    board : Board
        The board.
    detections : BoardDetections
        The camera's detections.
    intrinsics : Intrinsics
        The camera's lens.

    Returns
    -------
    dict of int to ndarray, shape (4, 4)
        frame → T_cam_board: board coordinates (m) → OpenCV camera coordinates (m).
    """
    obj = board.object_points()
    poses = {}
    for frame, ids, xy in _usable_views(board, detections):
        T = _pnp(obj[ids], xy, intrinsics.K, intrinsics.dist)
        if T is not None and T[2, 3] > 0:
            poses[frame] = T
    return poses


def corner_rms(board: Board, detections: BoardDetections, K: NDArray, dist: NDArray | None) -> float:
    """Reprojection RMS (px) of a lens on the detections, each view's pose fitted by solvePnP.

    Used to state our RMS beside another tool's on the same corners.

    Parameters
    ----------
    board : Board
        The board.
    detections : BoardDetections
        The detections (usable views only are counted).
    K : array_like, shape (3, 3)
        Camera matrix, px.
    dist : array_like, shape (4,), (5,) …, or None
        OpenCV distortion coefficients.

    Returns
    -------
    float
        sqrt(mean squared 2D distance) over all corners of the usable views, px (nan if none).
    """
    import cv2

    K = np.asarray(K, dtype=float)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=float).reshape(-1)
    obj = board.object_points()
    sq = []
    for _, ids, xy in _usable_views(board, detections):
        T = _pnp(obj[ids], xy, K, d)
        if T is None:
            continue
        proj, _ = cv2.projectPoints(obj[ids], cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, d)
        sq.append(np.sum((proj.reshape(-1, 2) - xy) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(sq)))) if sq else math.nan


# ------------------------------------------------------------------------------- the rig
def _angle_deg(Ra: NDArray, Rb: NDArray) -> NDArray:
    """Rotation angle(s) between rotations, degrees (broadcasts over leading axes)."""
    c = (np.trace(np.swapaxes(Ra, -1, -2) @ Rb, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _robust_mean_pose(Ts: NDArray, weights: NDArray) -> NDArray:
    """A robust mean of rigid transforms (n, 4, 4): medoid start, inliers, chordal mean.

    Inliers lie within max(1°, 3 × median) in rotation and max(1 cm, 3 × median) in translation
    of the medoid; the mean rotation is the projection of their weighted sum onto SO(3).
    """
    R, t = Ts[:, :3, :3], Ts[:, :3, 3]
    if len(Ts) > 1:
        ang = _angle_deg(R[:, None], R[None, :])
        dist = np.linalg.norm(t[:, None] - t[None, :], axis=2)
        i0 = int(np.argmin(np.median(ang / 1.0 + dist / 0.01, axis=1)))
        a, d = ang[i0], dist[i0]
        keep = (a <= max(1.0, 3.0 * np.median(a))) & (d <= max(0.01, 3.0 * np.median(d)))
    else:
        keep = np.ones(1, bool)
    w = weights[keep] / weights[keep].sum()
    U, _, Vt = np.linalg.svd(np.einsum("n,nij->ij", w, R[keep]))
    out = np.eye(4)
    out[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    out[:3, 3] = w @ t[keep]
    return out


def initial_rig(
    board: Board,
    detections_by_camera: Mapping[str, BoardDetections],
    intrinsics_by_camera: Mapping[str, Intrinsics],
    origin_frame: int | None = None,
) -> tuple[dict[str, Camera], dict[int, NDArray], int]:
    """Starting cameras and board poses from views shared by several cameras.

    Each camera's board poses come from :func:`board_poses`. For each pair of cameras the relative
    pose is the robust mean of T_a_board·T_b_board⁻¹ over their shared frames (each weighted by
    the fewer of its two corner counts); the poses are chained along a maximum spanning tree of
    the camera graph weighted by the number of shared frames, rooted at the camera that sees the
    origin frame in the most frames. The world frame is the board at ``origin_frame`` with x along
    its columns, y against its rows, z out of its face: T_world_board(origin) = diag(1, −1, −1).
    Every other frame's board pose is the robust mean over the cameras that see it.

    Parameters
    ----------
    board : Board
        The board.
    detections_by_camera : mapping of str to BoardDetections
        Each camera's detections; frame indices must be synchronised across cameras.
    intrinsics_by_camera : mapping of str to Intrinsics
        Each camera's lens (same keys).
    origin_frame : int, optional
        The datum frame; default ``board.origin_frame``, else the frame seen by the most cameras
        (ties: the lowest frame).

    Returns
    -------
    cameras : dict of str to Camera
        Built with ``Camera.from_opencv`` (K, dist, world → OpenCV camera R, t), in input order.
    T_world_board : dict of int to ndarray, shape (4, 4)
        Board → world for every frame seen by at least one camera.
    origin_frame : int
        The datum frame used.

    Raises
    ------
    InputError
        The two mappings have different cameras.
    MeasurementError
        A camera with no usable view, a camera sharing no frame with the others (directly or
        through others), or an ``origin_frame`` no camera sees; the message names it.
    """
    names = list(detections_by_camera)
    if not names or set(names) != set(intrinsics_by_camera):
        raise InputError(
            f"detections ({', '.join(names)}) and intrinsics ({', '.join(intrinsics_by_camera)}) "
            "must name the same cameras"
        )
    poses = {c: board_poses(board, detections_by_camera[c], intrinsics_by_camera[c]) for c in names}
    counts = {c: {f: int(n) for f, n in zip(*np.unique(detections_by_camera[c].frames, return_counts=True),
                                              strict=True)} for c in names}  # fmt: skip
    for c in names:
        if not poses[c]:
            raise MeasurementError(f"{c}: the board was found in no usable frame")
    seen: dict[int, list[str]] = {}
    for c in names:
        for f in poses[c]:
            seen.setdefault(f, []).append(c)
    if origin_frame is None:
        origin_frame = board.origin_frame
    if origin_frame is None:
        origin_frame = min(seen, key=lambda f: (-len(seen[f]), f))
    elif origin_frame not in seen:
        raise MeasurementError(f"origin_frame {origin_frame}: no camera sees the board there")
    shared = {(a, b): sorted(set(poses[a]) & set(poses[b])) for a in names for b in names if a != b}
    root = max(seen[origin_frame], key=lambda c: (len(poses[c]), -names.index(c)))
    # Prim's algorithm on the number of shared frames
    T_world_cam = {root: _WORLD_FROM_BOARD @ invert_rigid(poses[root][origin_frame])}
    while len(T_world_cam) < len(names):
        edges = [(len(shared[a, b]), a, b) for a in T_world_cam for b in names
                 if b not in T_world_cam and shared[a, b]]  # fmt: skip
        if not edges:
            lost = [c for c in names if c not in T_world_cam]
            raise MeasurementError(
                f"{lost[0]}: shares no board frame with {', '.join(T_world_cam)} (directly or through "
                f"other cameras); the relative pose cannot be found"
            )
        _, a, b = max(edges, key=lambda e: (e[0], -names.index(e[2])))
        frames = shared[a, b]
        rel = np.array([poses[a][f] @ invert_rigid(poses[b][f]) for f in frames])
        weights = np.array([min(counts[a][f], counts[b][f]) for f in frames], dtype=float)
        T_world_cam[b] = T_world_cam[a] @ _robust_mean_pose(rel, weights)
    T_world_board: dict[int, NDArray] = {}
    for f in sorted(seen):
        cams = seen[f]
        est = np.array([T_world_cam[c] @ poses[c][f] for c in cams])
        T_world_board[f] = _robust_mean_pose(est, np.array([counts[c][f] for c in cams], dtype=float))
    T_world_board[origin_frame] = _WORLD_FROM_BOARD.copy()
    cameras = {}
    for c in names:
        T_cam_world = invert_rigid(T_world_cam[c])
        w, h = detections_by_camera[c].image_size
        intr = intrinsics_by_camera[c]
        cameras[c] = Camera.from_opencv(c, w, h, intr.K, intr.dist, T_cam_world[:3, :3], T_cam_world[:3, 3])
    return cameras, T_world_board, int(origin_frame)
