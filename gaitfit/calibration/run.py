"""``gaitfit calibrate DIR``: a calibration folder → ``cameras.toml`` and its report (app. G).

The input kind is detected from the folder (docs/calibration.md): LED positions
(``points.csv`` with ``led/`` videos or ``observations.csv``), a board (``board.toml`` with
``board/`` videos, a caliscope project, per-camera ``checkerboard.avi``), or both (the board
views then join the LED adjustment and give the lens distortion). Nothing is written unless the
calibration succeeds; an existing ``cameras.toml`` is replaced only with ``force``.
"""

from __future__ import annotations

import logging
import math
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

import gaitfit
from gaitfit.calibration.bundle import (
    BoardObservations,
    BundleResult,
    PointObservations,
    bundle_adjust,
    expand_interior,
)
from gaitfit.calibration.led import LedDetections, SyncReport, detect_led, sync_check
from gaitfit.calibration.points import LedPoints, read_observations_csv, read_points_csv
from gaitfit.calibration.quality import image_coverage, preflight, volume_error
from gaitfit.calibration.start import starting_camera
from gaitfit.camera import INTERIOR_NAMES, Camera, read_cameras, triangulate, write_cameras_toml
from gaitfit.errors import InputError, MeasurementError
from gaitfit.image.streams import open_stream
from gaitfit.io.atomic import atomic_write_text
from gaitfit.io.results import write_json

__all__ = ["CalibrateOptions", "REPORT_JSON", "REPORT_HTML", "run_calibrate"]

log = logging.getLogger(__name__)

REPORT_JSON = "calibration_report.json"
REPORT_HTML = "calibration_report.html"
_VIDEO_EXT = (".mp4", ".avi", ".mov", ".mkv")
LED_INTERIOR = ("c", "hx", "hy")
BOARD_INTERIOR = INTERIOR_NAMES
#: An LED measurement this far (px, and 6σ) off the adjusted point is left out.
OUTLIER_PX = 0.5
#: Lens parameters added to the LED's interior when board views join the adjustment.
JOINT_LENS = ("k1", "k2", "p1", "p2")


@dataclass(frozen=True)
class CalibrateOptions:
    """Options of :func:`run_calibrate` (all optional; the folder's files are the defaults).

    Attributes
    ----------
    led : Path, optional
        The LED point list (default DIR/points.csv).
    board : Path, optional
        The board description (default DIR/board.toml, charuco.toml or checkerboard.xml).
    initial : Path, optional
        Rough starting cameras (default DIR/initial_cameras.toml when present).
    interior : tuple of str, optional
        Interior parameters to adjust (default c hx hy for LED, all nine for boards).
    sigma_px : float, optional
        σ of an image measurement (default 0.5 px, or calibration.toml's).
    origin_frame : int, optional
        Board calibrations: the frame whose board pose is the world frame.
    force : bool
        Replace an existing cameras.toml and report.
    """

    led: Path | None = None
    board: Path | None = None
    initial: Path | None = None
    interior: tuple[str, ...] | None = None
    sigma_px: float | None = None
    origin_frame: int | None = None
    force: bool = False


# ---------------------------------------------------------------------------------------------
# the folder


def _settings(folder: Path) -> dict:
    path = folder / "calibration.toml"
    if not path.exists():
        return {}
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    other = [k for k in data if k != "calibration"]
    if other:
        raise InputError(f"{path}: unknown table or key {other[0]!r} (only [calibration])")
    table = data.get("calibration", {})
    if not isinstance(table, dict):
        raise InputError(f"{path}: 'calibration' must be a table [calibration]")
    allowed = {"cameras", "interior", "sigma_px", "fps", "origin_frame"}
    bad = [k for k in table if k not in allowed]
    if bad:
        raise InputError(f"{path}: unknown key {bad[0]!r} in [calibration]")
    cams = table.get("cameras")
    if cams is not None and (not isinstance(cams, list) or not cams
                             or not all(isinstance(c, str) and c for c in cams)):  # fmt: skip
        raise InputError(f"{path}: cameras must be a list of camera names, got {cams!r}")
    names = table.get("interior")
    if names is not None and not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise InputError(f"{path}: interior must be a list of parameter names, got {names!r}")
    for key in ("sigma_px", "fps"):
        v = table.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not v > 0):
            raise InputError(f"{path}: {key} must be a number > 0, got {v!r}")
    v = table.get("origin_frame")
    if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
        raise InputError(f"{path}: origin_frame must be a frame number ≥ 0, got {v!r}")
    return table


def _media(folder: Path, camera: str) -> Path | None:
    """The camera's video (any of the extensions, in any case) or image folder in ``folder``."""
    if (folder / camera).is_dir():
        return folder / camera
    for p in sorted(folder.iterdir()) if folder.is_dir() else ():
        if p.is_file() and p.stem == camera and p.suffix.lower() in _VIDEO_EXT:
            return p
    return None


def _camera_names(folder: Path) -> list[str]:
    names = set()
    if folder.is_dir():
        for p in folder.iterdir():
            if (p.is_file() and p.suffix.lower() in _VIDEO_EXT) or p.is_dir():
                names.add(p.stem if p.is_file() else p.name)
    return sorted(names)


def _board_sources(folder: Path, board_path: Path | None) -> tuple[Path, dict[str, Path]] | None:
    """The board file and the board video of each camera, or None when there is no board."""
    candidates = [board_path] if board_path else [folder / n for n in ("board.toml", "charuco.toml",
                                                                         "checkerboard.xml")]  # fmt: skip
    board = next((p for p in candidates if p is not None and p.is_file()), None)
    if board is None:
        if board_path is not None:
            raise InputError(f"{board_path}: board file not found")
        return None
    videos: dict[str, Path] = {}
    if (folder / "board").is_dir():
        for cam in _camera_names(folder / "board"):
            videos[cam] = _media(folder / "board", cam)  # type: ignore[assignment]
    if not videos:  # a caliscope project: cam_<i>.mp4 beside charuco.toml
        for p in sorted(folder.iterdir()):
            if p.is_file() and p.suffix.lower() in _VIDEO_EXT:
                videos[p.stem] = p
    if not videos:  # per-camera sub-folders with checkerboard.avi (the UU rig)
        for p in sorted(folder.iterdir()):
            for ext in _VIDEO_EXT:
                if (p / f"checkerboard{ext}").is_file():
                    videos[p.name] = p / f"checkerboard{ext}"
    if not videos:
        raise InputError(f"{folder}: a board file ({board.name}) but no board videos "
                         "(board/<camera>.mp4, <camera>.mp4 or <camera>/checkerboard.avi)")  # fmt: skip
    return board, videos


# ---------------------------------------------------------------------------------------------
# LED


@dataclass(frozen=True)
class _LedData:
    points: LedPoints
    xy: dict[str, NDArray]  # camera → (N, 2), nan unseen
    sizes: dict[str, tuple[int, int]]
    detections: dict[str, LedDetections] | None
    sync: SyncReport | None


def _led_data(folder: Path, points_path: Path, cameras: Sequence[str] | None,
              progress: Callable[[int, int], None] | None) -> _LedData:  # fmt: skip
    obs_path = folder / "observations.csv"
    led_dir = folder / "led"
    use_video = led_dir.is_dir()
    if not use_video and not obs_path.is_file():
        raise InputError(f"{folder}: LED points ({points_path.name}) but neither led/<camera> videos "
                         "nor observations.csv")  # fmt: skip
    points = read_points_csv(points_path, need_frames=use_video)
    names = list(cameras) if cameras else _camera_names(led_dir) if use_video else []
    if not use_video:
        if not names:
            raise InputError(f"{folder}: observations.csv needs the camera list in calibration.toml")
        return _LedData(points, read_observations_csv(obs_path, points, names), {}, None, None)
    if not names:
        raise InputError(f"{led_dir}: no LED videos (led/<camera>.mp4 or led/<camera>/ image folders)")
    streams = {}
    for cam in names:
        media = _media(led_dir, cam)
        if media is None:
            raise InputError(f"{led_dir}: no LED video for camera {cam!r}")
        streams[cam] = open_stream(cam, media)
    last = int(points.frames[:, 1].max())
    for s in streams.values():
        if s.n_frames <= last:
            raise InputError(
                f"{s.path}: {s.n_frames} frames, but {points_path.name} needs frames up to {last}"
            )
    total = sum(min(s.n_frames, last + 1) for s in streams.values())
    done = 0
    dets = {}
    for cam, s in streams.items():

        def tick(n: int) -> None:
            nonlocal done
            done += n
            if progress is not None:
                progress(done, total)

        dets[cam] = detect_led(cam, s.iter_frames(0, last + 1), points.positions(), tick)
    sizes = {cam: (s.width, s.height) for cam, s in streams.items()}
    return _LedData(points, {c: d.xy_px for c, d in dets.items()}, sizes, dets, sync_check(dets))


def _starting_cameras(
    names: Sequence[str], data: _LedData, initial: Mapping[str, Camera] | None
) -> list[Camera]:
    cams = []
    full = np.all(np.isfinite(data.points.known_xyz), axis=1)
    for cam in names:
        size = data.sizes.get(cam)
        if initial is not None:
            if cam not in initial:
                raise InputError(f"the starting cameras have no camera {cam!r} (they have "
                                 f"{', '.join(initial)})")  # fmt: skip
            start = initial[cam]
            if size is not None and (start.width, start.height) != size:
                raise InputError(f"starting camera {cam}: {start.width}×{start.height} px, but its "
                                 f"video is {size[0]}×{size[1]}")  # fmt: skip
        else:
            seen = np.isfinite(data.xy[cam][:, 0]) & full
            if size is None:
                raise InputError(f"{cam}: no image size; give --initial cameras")
            start = starting_camera(cam, size, data.points.known_xyz[seen], data.xy[cam][seen])
            if start is None:
                raise MeasurementError(f"{cam}: no starting pose: it sees {int(seen.sum())} control "
                                       "points (need 6 not in one plane, or 4 on the floor); give "
                                       "rough poses with --initial")  # fmt: skip
        cams.append(start)
    return cams


@dataclass(frozen=True, eq=False)
class _LedSolution:
    result: BundleResult
    warnings: list[str]
    keep: NDArray  # (N,) points adjusted
    sigma_px: float  # the final image σ
    obs: PointObservations  # the measurements adjusted (original point indices), in residual order
    points: NDArray  # (N, 3) adjusted points, nan for those left out
    point_sd: NDArray  # (N, 3) their σ̂


def _calibrate_led(
    names: list[str],
    data: _LedData,
    cams0: list[Camera],
    interior: tuple[str, ...],
    sigma_px: float,
    board: tuple | None = None,
) -> _LedSolution:
    """The LED adjustment (docs/calibration.md, "The adjustment", "The image σ").

    The image σ starts at ``sigma_px`` and is replaced by the a-posteriori value σ̂0·σ (a simple
    variance-component estimate) so that the final σ̂0 is ≈ 1 and the known coordinates keep the
    weight their σ (m) gives them; Huber weights first, then measurements more than 5σ off are
    left out and the last adjustments are plain least squares.
    """
    pts = data.points
    obs2d = np.stack([data.xy[c] for c in names], axis=1)  # (N, K, 2)
    full = np.all(np.isfinite(pts.known_xyz), axis=1)
    start = _on_control_points(cams0, obs2d, full, pts, interior, sigma_px)
    refined = start is not cams0
    tri = triangulate(start, obs2d)
    X0 = np.where(np.isfinite(pts.known_xyz), pts.known_xyz, tri.points)
    lost = ~np.all(np.isfinite(X0), axis=1)
    start_warnings = []
    for j in np.flatnonzero(lost):
        n = int(np.isfinite(obs2d[j, :, 0]).sum())
        log.warning("%s (%s) is seen by %d camera(s) only and is left out", pts.names[j], pts.kinds[j], n)
    # rays that do not meet (a false detection, an LED moved during its frames) give no start;
    # this is only told apart from rough starting cameras after they met the control points
    reproj = np.where(np.isfinite(tri.reprojection_px), tri.reprojection_px, 0.0).max(axis=1)
    limit = max(10.0, 20.0 * sigma_px) if refined else np.inf
    for j in np.flatnonzero(~lost & ~full & (reproj > limit)):
        lost[j] = True
        start_warnings.append(
            f"{pts.names[j]} ({pts.kinds[j]}) is left out: its rays do not meet "
            f"({reproj[j]:.0f} px off in the worst camera); a false detection?"
        )
    keep = ~lost
    sizes = {c: (cm.width, cm.height) for c, cm in zip(names, cams0, strict=True)}
    seen_xyz = {c: X0[keep & np.isfinite(data.xy[c][:, 0])] for c in names}
    seen_xy = {c: data.xy[c][keep & np.isfinite(data.xy[c][:, 0])] for c in names}
    n_interior = len(expand_interior(interior))
    warnings = start_warnings + preflight(names, seen_xyz, seen_xy, sizes, n_interior, pts.known_xyz[keep],
                                          total=len(pts))  # fmt: skip
    use = keep[:, None] & np.isfinite(obs2d[..., 0])  # (N, K): the measurements adjusted

    Solved = tuple[BundleResult, NDArray, PointObservations]

    def solve(cams: Sequence[Camera], X: NDArray, boards: BoardObservations | None, interior: tuple[str, ...],
              sigma: float, robust: str | None = "huber") -> Solved:  # fmt: skip
        """Adjust the kept points only (a point left out has no rows and would be a rank defect)."""
        idx = np.flatnonzero(keep)
        pos = np.full(len(pts), -1)
        pos[idx] = np.arange(idx.size)
        k_i, j_i = np.nonzero(use.T)  # camera-major, points ascending: the order of the residuals
        obs = PointObservations(k_i, pos[j_i], obs2d[j_i, k_i])
        res = bundle_adjust(cams, interior=interior, points=X[idx], point_names=[pts.names[j] for j in idx],
                            point_observations=obs, known_xyz=pts.known_xyz[idx],
                            known_sigma_m=pts.sigma_m[idx], boards=boards, sigma_px=sigma,
                            robust=robust)  # fmt: skip
        _check_result(res)
        X_all = np.array(X, dtype=float)
        X_all[idx] = res.points
        return res, X_all, PointObservations(k_i, j_i, obs2d[j_i, k_i])

    X0 = np.where(np.isfinite(X0), X0, 0.0)
    result, X, obs = solve(cams0, X0, None, interior, sigma_px)
    boards = None
    if board is not None:  # one adjustment of the LED points and the board views together
        boards = _board_views_in(result, names, *board)
        interior = tuple(dict.fromkeys(interior + JOINT_LENS))
        result, X, obs = solve(result.cameras, X, boards, interior, sigma_px)
    # the image σ is what the residuals say, not the a-priori guess: otherwise the known
    # coordinates (σ in metres) get the wrong weight against the image rows and the σ̂ are off
    for _ in range(2):
        sigma_px = sigma_px * result.adjustment.sigma0
        result, X, obs = solve(result.cameras, X, boards, interior, sigma_px)
    # measurements far off (a false detection, an LED that moved: more than 6σ and 0.5 px) are left
    # out, then the final adjustments are plain least squares, whose covariance is exact for the rest
    bad = np.linalg.norm(result.point_residuals_px, axis=1) > max(6.0 * sigma_px, OUTLIER_PX)
    for i in np.flatnonzero(bad):
        j, k = int(obs.point[i]), int(obs.camera[i])
        use[j, k] = False
        warnings.append(f"{names[k]}: the LED at {pts.names[j]} is left out, "
                        f"{float(np.linalg.norm(result.point_residuals_px[i])):.1f} px off the adjusted "
                        "point (a false detection, or the LED moved?)")  # fmt: skip
    for j in np.flatnonzero(keep & ~np.all(np.isfinite(pts.known_xyz), axis=1) & (use.sum(axis=1) < 2)):
        keep[j] = False
        use[j] = False
        warnings.append(f"{pts.names[j]} ({pts.kinds[j]}) is left out: fewer than two cameras keep it")
    for _ in range(2):
        result, X, obs = solve(result.cameras, X, boards, interior, sigma_px, robust=None)
        sigma_px = sigma_px * result.adjustment.sigma0
    result, X, obs = solve(result.cameras, X, boards, interior, sigma_px, robust=None)
    sd = np.full((len(pts), 3), np.nan)
    sd[keep] = result.point_sd
    return _LedSolution(result, warnings, keep, sigma_px, obs, np.where(keep[:, None], X, np.nan), sd)


def _check_board_for_led(board: tuple, board_path: Path, cams: list[Camera]) -> tuple | None:
    """The board's detections fit the LED cameras (same cameras, same image size), or no board."""
    b, dets = board
    for cam in cams:
        if cam.name not in dets:
            raise InputError(f"{board_path}: no board video for camera {cam.name!r} (board videos of "
                             f"{', '.join(dets)})")  # fmt: skip
        if tuple(dets[cam.name].image_size) != (cam.width, cam.height):
            w, h = dets[cam.name].image_size
            raise InputError(f"{board_path}: the board video of {cam.name} is {w}×{h} px, its LED video "
                             f"{cam.width}×{cam.height}")  # fmt: skip
    if not any(dets[c.name].ids.size for c in cams):
        log.warning("%s: the board was found in no frame of any camera; calibrating from the LED alone",
                    board_path)  # fmt: skip
        return None
    return b, dets


def _board_views_in(result: BundleResult, names: list[str], board, dets: Mapping) -> BoardObservations:  # noqa: ANN001
    """The board views in the world of ``result``: each pose from the camera seeing most corners."""
    from gaitfit.calibration import boards as bd

    best: dict[int, tuple[int, NDArray]] = {}
    for k, cam in enumerate(names):
        K, dist, R, t = result.cameras[k].to_opencv()
        T_world_cv = np.eye(4)
        T_world_cv[:3, :3], T_world_cv[:3, 3] = R.T, -R.T @ t
        counts = dict(zip(*np.unique(dets[cam].frames, return_counts=True), strict=True))
        for f, T in bd.board_poses(board, dets[cam], bd.Intrinsics.from_opencv(K, dist)).items():
            if counts[f] > best.get(f, (0, None))[0]:
                best[f] = (int(counts[f]), T_world_cv @ T)
    return _board_observations(board, dets, names, {f: T for f, (_, T) in best.items()}, None)


def _board_observations(board, dets: Mapping, names: list[str], poses: Mapping[int, NDArray],  # noqa: ANN001
                        datum_frame: int | None) -> BoardObservations:  # fmt: skip
    """The corners of the frames with a pose (views in frame order) as bundle observations."""
    frames = sorted(poses)
    view_of = {f: v for v, f in enumerate(frames)}
    ci, vi, co, xy = [], [], [], []
    for k, cam in enumerate(names):
        d = dets[cam]
        sel = np.array([f in view_of for f in d.frames], bool)
        ci.append(np.full(int(sel.sum()), k))
        vi.append(np.array([view_of[f] for f in d.frames[sel]], np.intp))
        co.append(d.ids[sel])
        xy.append(d.xy_px[sel])
    datum = None if datum_frame is None else view_of[datum_frame]
    stacked = [np.concatenate(a) for a in (ci, vi, co, xy)]
    return BoardObservations(board.object_points(), *stacked, np.array([poses[f] for f in frames]), datum)


def _on_control_points(cams0: list[Camera], obs2d: NDArray, full: NDArray, pts: LedPoints,
                       interior: tuple[str, ...], sigma_px: float) -> list[Camera]:  # fmt: skip
    """The starting cameras adjusted to the control points alone (when that is determined).

    Tie points are then triangulated with these cameras rather than with the rough ones, whose
    rays can meet far away or behind a camera.
    """
    idx = np.flatnonzero(full)
    ci, pi, xy = [], [], []
    for k in range(len(cams0)):
        j = np.flatnonzero(np.isfinite(obs2d[idx, k, 0]))
        if j.size < 6:
            return cams0
        ci.append(np.full(j.size, k))
        pi.append(j)
        xy.append(obs2d[idx[j], k])
    obs = PointObservations(np.concatenate(ci), np.concatenate(pi), np.concatenate(xy))
    X = pts.known_xyz[idx]
    res = bundle_adjust(cams0, interior=interior, points=X, point_observations=obs, known_xyz=X,
                        known_sigma_m=pts.sigma_m[idx], sigma_px=sigma_px)  # fmt: skip
    if res.adjustment.rank_defect or res.adjustment.status != "converged":
        return cams0
    return list(res.cameras)


def _check_result(result: BundleResult) -> None:
    adj = result.adjustment
    if adj.rank_defect:
        by_cam: dict[str, list[str]] = {}
        for name in adj.undetermined:
            who, what = name.rsplit(".", 1)
            by_cam.setdefault(who, []).append(what)
        detail = "; ".join(f"{who}: {' '.join(w)}" for who, w in list(by_cam.items())[:6])
        raise MeasurementError(f"the calibration is undetermined (rank defect {adj.rank_defect}): {detail}")
    if adj.status != "converged":
        raise MeasurementError(f"the bundle adjustment did not converge ({adj.status}: {adj.message})")


# ---------------------------------------------------------------------------------------------
# boards


def _board_detections(board_path: Path, videos: Mapping[str, Path],
                      progress: Callable[[int, int], None] | None) -> tuple[object, dict, float]:  # fmt: skip
    """The board and its detections per camera, with the time they took."""
    from gaitfit.calibration import boards as bd

    board = bd.read_board(board_path)
    t0 = time.perf_counter()
    dets = {}
    for i, (cam, path) in enumerate(videos.items()):
        dets[cam] = bd.detect_board_video(board, cam, path)
        if progress is not None:
            progress(i + 1, len(videos))
    return board, dets, time.perf_counter() - t0


def _board_lenses(board, dets: Mapping, lens: Mapping[str, Camera] | None,  # noqa: ANN001
                  interior: tuple[str, ...] = BOARD_INTERIOR) -> dict:  # fmt: skip
    """A lens per camera: given (``lens``), or OpenCV's calibration from its board views.

    OpenCV calibrates only what the adjustment will adjust: a distortion term left out of
    ``interior`` is held at 0 (not left at whatever value OpenCV found for it), and without ``s_y``
    the pixels are square.
    """
    import cv2

    from gaitfit.calibration import boards as bd

    chosen = set(expand_interior(interior))
    flags = 0
    for name, flag in (("k1", cv2.CALIB_FIX_K1), ("k2", cv2.CALIB_FIX_K2), ("k3", cv2.CALIB_FIX_K3),
                       ("s_y", cv2.CALIB_FIX_ASPECT_RATIO)):  # fmt: skip
        if name not in chosen:
            flags |= flag
    if not {"p1", "p2"} & chosen:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    intr = {}
    for cam, d in dets.items():
        if lens is not None and cam in lens:
            K, dist, _, _ = lens[cam].to_opencv()
            intr[cam] = bd.Intrinsics.from_opencv(K, dist)
        else:
            intr[cam] = bd.calibrate_intrinsics(board, d, flags=flags)
    return intr


def _calibrate_board(
    board_path: Path,
    videos: Mapping[str, Path],
    interior: tuple[str, ...],
    sigma_px: float,
    origin_frame: int | None,
    lens: Mapping[str, Camera] | None,
    progress: Callable[[int, int], None] | None,
) -> tuple[BundleResult, dict, list[str]]:
    from gaitfit.calibration import boards as bd

    board, dets, t_det = _board_detections(board_path, videos, progress)
    intr = _board_lenses(board, dets, lens, interior)
    origin = origin_frame if origin_frame is not None else board.origin_frame
    cams0, T_world_board, origin = bd.initial_rig(board, dets, intr, origin)
    names = list(videos)
    frames = sorted(T_world_board)
    obs = _board_observations(board, dets, names, T_world_board, origin)
    warnings = []
    for k, cam in enumerate(names):
        n_views = np.unique(obs.view[obs.camera == k]).size
        cover = image_coverage(obs.xy_px[obs.camera == k], (cams0[cam].width, cams0[cam].height))
        if cover < 0.25:
            warnings.append(f"{cam}: the board corners cover only {cover:.0%} of the image (poor spread)")
        if n_views < 8:
            warnings.append(f"{cam}: the board was used in only {n_views} views")
    result = bundle_adjust([cams0[c] for c in names], interior=interior, boards=obs, sigma_px=sigma_px)
    _check_result(result)
    extra = {"board": {"file": str(board_path), "type": board.type, "columns": board.columns,
                       "rows": board.rows, "square_m": board.square_m, "origin_frame": int(origin)},
             "detection_s": t_det,
             "intrinsics_opencv": {c: {"rms_px": float(i.rms_px), "n_views": int(i.n_views)}
                                   for c, i in intr.items() if lens is None or c not in lens},
             "frames": frames, "names": names, "observations": obs}  # fmt: skip
    return result, extra, warnings


# ---------------------------------------------------------------------------------------------
# report


def _rms(r: NDArray) -> float:
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) if len(r) else math.nan


def _report(kind: str, folder: Path, names: list[str], result: BundleResult, warnings: list[str],
            sync: SyncReport | None, sigma_px: float) -> dict:  # fmt: skip
    adj = result.adjustment
    doc: dict = {
        "software_version": gaitfit.__version__, "kind": kind, "input": str(folder.resolve()),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "adjustment": {"sigma0": adj.sigma0, "redundancy": adj.redundancy,
                       "n_observations": adj.n_observations, "n_unknowns": adj.n_unknowns,
                       "iterations": adj.iterations, "status": adj.status, "condition": adj.condition,
                       "rank_defect": adj.rank_defect, "undetermined": list(adj.undetermined),
                       "sigma_px": sigma_px},
    }  # fmt: skip
    cams = {}
    for k, cam in enumerate(result.cameras):
        cams[cam.name] = {
            "parameters": {n: {"value": v, "sd": s} for n, (v, s) in result.parameters[k].items()},
            "interior_adjusted": list(result.interior[k]),
            "sync_sign": None if sync is None else sync.sign.get(cam.name),
            "delayed": False if sync is None else cam.name in sync.delayed,
            "warnings": [w for w in warnings if w.split(":")[0].split(" ")[0] == cam.name],
        }
    doc["cameras"] = cams
    doc["warnings"] = list(warnings)
    if sync is not None:
        for cam in sync.delayed:
            doc["warnings"].append(
                f"{cam}: the LED's band-pass response has the other sign than in the other cameras: "
                "this camera runs one frame late (or early); check its trigger"
            )
    return doc


def _interior(
    options: CalibrateOptions, settings: dict, default: tuple[str, ...], folder: Path
) -> tuple[str, ...]:
    """The interior parameters to adjust (option, calibration.toml, default), checked by name."""
    given, where = options.interior, "--interior"
    if given is None:
        given, where = settings.get("interior", default), str(folder / "calibration.toml")
    names = () if tuple(given) == ("none",) else expand_interior(given)
    bad = [n for n in names if n not in INTERIOR_NAMES]
    if bad:
        raise InputError(f"{where}: unknown interior parameter {bad[0]!r} "
                         f"(choose from {' '.join(INTERIOR_NAMES)}, h, distortion, or none)")  # fmt: skip
    return names


def run_calibrate(
    folder: str | Path,
    out: str | Path | None = None,
    options: CalibrateOptions = CalibrateOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Calibrate all cameras of a calibration folder together and write ``cameras.toml``.

    Parameters
    ----------
    folder : path-like
        The calibration folder (docs/calibration.md).
    out : path-like, optional
        The calibration to write (default DIR/cameras.toml); the reports go beside it.
    options : CalibrateOptions
    progress : callable, optional
        progress(done, total) over the frames read.

    Returns
    -------
    dict
        The report (as written to ``calibration_report.json``).

    Raises
    ------
    InputError
        Bad folder or files, an existing output without ``force`` (exit 2).
    MeasurementError
        A camera sees too few points, a degenerate geometry, a rank defect (exit 1).
    """
    t_start = time.perf_counter()
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"{root}: calibration folder not found")
    target = Path(out) if out is not None else root / "cameras.toml"
    outputs = [target, target.with_name(REPORT_JSON), target.with_name(REPORT_HTML)]
    if not options.force:
        for p in outputs:
            if p.exists():
                raise InputError(f"{p}: exists; use --force to replace it")
    if not target.parent.is_dir():
        raise InputError(f"{target.parent}: the folder for --out does not exist")
    settings = _settings(root)
    if options.sigma_px is not None and not options.sigma_px > 0:
        raise InputError(f"--sigma-px must be > 0, got {options.sigma_px}")
    sigma_px = float(options.sigma_px if options.sigma_px is not None else settings.get("sigma_px", 0.5))
    points_path = options.led or (root / "points.csv")
    if options.led is not None and not options.led.is_file():
        raise InputError(f"{options.led}: LED point list not found")
    has_led = points_path.is_file()
    boards = _board_sources(root, options.board)
    if not has_led and boards is None:
        raise InputError(f"{root}: nothing to calibrate from: no points.csv (LED) and no board file "
                         "(board.toml, charuco.toml, checkerboard.xml)")  # fmt: skip
    interior = _interior(options, settings, LED_INTERIOR if has_led else BOARD_INTERIOR, root)
    if has_led and options.origin_frame is not None:
        raise InputError("--origin-frame applies to board calibrations only (the LED's control points "
                         "give the world frame)")  # fmt: skip
    origin_frame = options.origin_frame if options.origin_frame is not None else settings.get("origin_frame")
    timings: dict[str, float] = {}
    initial_path = options.initial
    if initial_path is None and (root / "initial_cameras.toml").is_file():
        initial_path = root / "initial_cameras.toml"
    if has_led:
        kind = "led+board" if boards is not None else "led"
        board = None
        if boards is not None:  # the board views join the LED adjustment and give the lens distortion
            b, dets, timings["board_detection_s"] = _board_detections(boards[0], boards[1], None)
            board = (b, dets)
        t0 = time.perf_counter()
        data = _led_data(root, points_path, settings.get("cameras"), progress)
        timings["detection_s"] = time.perf_counter() - t0
        names = list(data.xy)
        sizes = data.sizes
        initial = read_cameras(initial_path, size=sizes or None) if initial_path is not None else None
        if not sizes and initial is not None:
            data = _LedData(data.points, data.xy, {c: (initial[c].width, initial[c].height)
                                                   for c in names if c in initial}, None, None)  # fmt: skip
        cams0 = _starting_cameras(names, data, initial)
        if board is not None:
            board = _check_board_for_led(board, boards[0], cams0)
        t0 = time.perf_counter()
        sol = _calibrate_led(names, data, cams0, interior, sigma_px, board)
        result = sol.result
        timings["adjustment_s"] = time.perf_counter() - t0
        doc = _report(kind, root, names, result, sol.warnings, data.sync, sol.sigma_px)
        doc["adjustment"]["sigma_px_start"] = sigma_px
        _led_tables(doc, sol, data, names)
        xy_ext = result.points[:, :2]
        doc["volume"] = volume_error(result, (float(xy_ext[:, 0].min()), float(xy_ext[:, 0].max())),
                                     (float(xy_ext[:, 1].min()), float(xy_ext[:, 1].max())))  # fmt: skip
        points_xyz = result.points
    else:
        assert boards is not None
        t0 = time.perf_counter()
        lens = read_cameras(initial_path) if initial_path is not None else None
        result, extra, warnings = _calibrate_board(boards[0], boards[1], interior, sigma_px,
                                                   origin_frame, lens, progress)  # fmt: skip
        timings["detection_s"] = extra.pop("detection_s")
        timings["adjustment_s"] = time.perf_counter() - t0 - timings["detection_s"]
        names = extra.pop("names")
        doc = _report("board", root, names, result, warnings, None, sigma_px)
        frames = extra.pop("frames")
        obs = extra.pop("observations")
        doc.update(extra)
        _board_tables(doc, result, obs, names, frames)
        centres = result.board_poses[:, :3, 3]
        lo, hi = centres.min(axis=0), centres.max(axis=0)
        doc["volume"] = volume_error(result, (lo[0], hi[0]), (lo[1], hi[1]),
                                     tuple(np.linspace(lo[2], hi[2], 3)))  # fmt: skip
        points_xyz = None
    t0 = time.perf_counter()
    for w in doc["warnings"]:
        log.warning("%s", w)
    cameras = {c.name: c for c in result.cameras}
    from gaitfit.calibration.report import render_calibration_html

    doc["timings_s"] = timings
    doc["output"] = str(target.resolve())
    page = render_calibration_html(doc, cameras, points_xyz)
    timings["report_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    # everything is computed before anything is written; the calibration itself comes last, so a
    # failed write never leaves a new cameras.toml beside an old report
    write_json(target.with_name(REPORT_JSON), doc)
    atomic_write_text(target.with_name(REPORT_HTML), page)
    write_cameras_toml(target, cameras)
    return doc


def _led_tables(doc: dict, sol: _LedSolution, data: _LedData, names: list[str]) -> None:
    result = sol.result
    res = result.point_residuals_px
    obs_cam, obs_pt = sol.obs.camera, sol.obs.point
    for k, c in enumerate(names):
        r = res[obs_cam == k]
        cam = result.cameras[k]
        doc["cameras"][c].update({
            "n_points": int(r.shape[0]), "rms_px": _rms(r),
            "max_px": float(np.max(np.linalg.norm(r, axis=1))) if len(r) else None,
            "hull_fraction": image_coverage(sol.obs.xy_px[obs_cam == k], (cam.width, cam.height)),
        })  # fmt: skip
    points = []
    for j, name in enumerate(data.points.names):
        sel = np.flatnonzero(obs_pt == j)
        used = bool(sol.keep[j])
        entry = {"point": name, "kind": data.points.kinds[j], "used": used,
                 "xyz_m": sol.points[j].tolist() if used else None,
                 "sd_m": sol.point_sd[j].tolist() if used else None,
                 "n_cameras": int(sel.size), "rms_px": _rms(res[sel]) if sel.size else None,
                 "residuals_px": {names[obs_cam[i]]: res[i].tolist() for i in sel},
                 "xy_px": {names[obs_cam[i]]: sol.obs.xy_px[i].tolist() for i in sel}}  # fmt: skip
        if data.detections is not None:
            entry["not_seen_by"] = {c: d.reason[j] for c, d in data.detections.items() if d.reason[j]}
        points.append(entry)
    doc["points"] = points
    doc["rms_px"] = _rms(res)
    # what the robust weights let through is still worth a look: a false detection, a moved LED
    limit = max(1.0, 10.0 * float(np.median([p["rms_px"] for p in points if p["rms_px"] is not None])))
    for p in points:
        if p["rms_px"] is not None and p["rms_px"] > limit:
            cam, (dx, dy) = max(p["residuals_px"].items(), key=lambda kv: float(np.hypot(*kv[1])))
            doc["warnings"].append(
                f"{p['point']}: residuals of {p['rms_px']:.1f} px RMS (worst "
                f"{float(np.hypot(dx, dy)):.1f} px in {cam}); a false detection or an LED that moved?"
            )


def _board_tables(doc: dict, result: BundleResult, obs: BoardObservations, names: list[str],
                  frames: list[int]) -> None:  # fmt: skip
    res = result.board_residuals_px
    for k, c in enumerate(names):
        sel = obs.camera == k
        cam = result.cameras[k]
        doc["cameras"][c].update({
            "n_points": int(sel.sum()), "n_views": int(np.unique(obs.view[sel]).size),
            "rms_px": _rms(res[sel]),
            "max_px": float(np.max(np.linalg.norm(res[sel], axis=1))) if sel.any() else None,
            "hull_fraction": image_coverage(obs.xy_px[sel], (cam.width, cam.height)),
        })  # fmt: skip
    views = []
    for v, f in enumerate(frames):
        sel = obs.view == v
        views.append({"frame": int(f), "cameras": [names[k] for k in np.unique(obs.camera[sel])],
                      "n_corners": int(sel.sum()), "rms_px": _rms(res[sel])})  # fmt: skip
    doc["views"] = views
    doc["rms_px"] = _rms(res)
