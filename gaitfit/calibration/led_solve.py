"""LED calibrations (docs/calibration.md): detections, starting cameras, the adjustment, the tables."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from gaitfit.calibration.board_rig import Intrinsics, board_poses
from gaitfit.calibration.board_solve import board_observations
from gaitfit.calibration.bundle import (
    BoardObservations,
    BundleResult,
    PointObservations,
    bundle_adjust,
    expand_interior,
)
from gaitfit.calibration.folder import camera_names, media
from gaitfit.calibration.led import LedDetections, SyncReport, detect_led, sync_check
from gaitfit.calibration.points import LedPoints, read_observations_csv, read_points_csv
from gaitfit.calibration.quality import check_result, image_coverage, preflight, rms_px
from gaitfit.calibration.start import starting_camera
from gaitfit.camera import Camera, triangulate
from gaitfit.errors import InputError, MeasurementError
from gaitfit.image.camera_stream import open_stream

__all__ = ["JOINT_LENS", "LED_INTERIOR", "OUTLIER_PX", "LedData", "LedSolution", "check_board_for_led",
           "led_tables", "read_led_data", "solve_led", "starting_cameras"]  # fmt: skip

log = logging.getLogger(__name__)

#: An LED calibration adjusts c and h by default (the distortion stays at the starting cameras').
LED_INTERIOR = ("c", "hx", "hy")
#: An LED measurement this far (px, and 6σ) off the adjusted point is left out.
OUTLIER_PX = 0.5
#: Lens parameters added to the LED's interior when board views join the adjustment.
JOINT_LENS = ("k1", "k2", "p1", "p2")


@dataclass(frozen=True)
class LedData:
    """The LED measurements: the points, xy per camera (N, 2) with nan unseen, sizes, detections."""

    points: LedPoints
    xy: dict[str, NDArray]  # camera → (N, 2), nan unseen
    sizes: dict[str, tuple[int, int]]
    detections: dict[str, LedDetections] | None
    sync: SyncReport | None


def read_led_data(folder: Path, points_path: Path, cameras: Sequence[str] | None,
              progress: Callable[[int, int], None] | None) -> LedData:  # fmt: skip
    """The LED measurements of a folder: detected in ``led/`` videos, or read from observations.csv."""
    obs_path = folder / "observations.csv"
    led_dir = folder / "led"
    use_video = led_dir.is_dir()
    if not use_video and not obs_path.is_file():
        raise InputError(f"{folder}: LED points ({points_path.name}) but neither led/<camera> videos "
                         "nor observations.csv")  # fmt: skip
    points = read_points_csv(points_path, need_frames=use_video)
    names = list(cameras) if cameras else camera_names(led_dir) if use_video else []
    if not use_video:
        if not names:
            raise InputError(f"{folder}: observations.csv needs the camera list in calibration.toml")
        return LedData(points, read_observations_csv(obs_path, points, names), {}, None, None)
    if not names:
        raise InputError(f"{led_dir}: no LED videos (led/<camera>.mp4 or led/<camera>/ image folders)")
    streams = {}
    for cam in names:
        path = media(led_dir, cam)
        if path is None:
            raise InputError(f"{led_dir}: no LED video for camera {cam!r}")
        streams[cam] = open_stream(cam, path)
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
    return LedData(points, {c: d.xy_px for c, d in dets.items()}, sizes, dets, sync_check(dets))


def starting_cameras(
    names: Sequence[str], data: LedData, initial: Mapping[str, Camera] | None
) -> list[Camera]:
    """Starting cameras: the rough ones given (checked against the videos), else from control points."""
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
            found = starting_camera(cam, size, data.points.known_xyz[seen], data.xy[cam][seen])
            if found is None:
                raise MeasurementError(f"{cam}: no starting pose: it sees {int(seen.sum())} control "
                                       "points (need 6 not in one plane, or 4 on the floor); give "
                                       "rough poses with --initial")  # fmt: skip
            start = found
        cams.append(start)
    return cams


@dataclass(frozen=True, eq=False)
class LedSolution:
    """The outcome of :func:`solve_led`."""

    result: BundleResult
    warnings: list[str]
    keep: NDArray  # (N,) points adjusted
    sigma_px: float  # the final image σ
    obs: PointObservations  # the measurements adjusted (original point indices), in residual order
    points: NDArray  # (N, 3) adjusted points, nan for those left out
    point_sd: NDArray  # (N, 3) their σ̂


def solve_led(
    names: list[str],
    data: LedData,
    cams0: list[Camera],
    interior: tuple[str, ...],
    sigma_px: float,
    board: tuple | None = None,
) -> LedSolution:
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
              sigma: float, robust: Literal["huber", "tukey"] | None = "huber") -> Solved:  # fmt: skip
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
        check_result(res)
        X_all = np.array(X, dtype=float)
        X_all[idx] = res.points
        return res, X_all, PointObservations(k_i, j_i, obs2d[j_i, k_i])

    X0 = np.where(np.isfinite(X0), X0, 0.0)
    result, X, obs = solve(cams0, X0, None, interior, sigma_px)
    boards = None
    if board is not None:  # one adjustment of the LED points and the board views together
        boards = board_views_in(result, names, *board)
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
        pt, k = int(obs.point[i]), int(obs.camera[i])
        use[pt, k] = False
        warnings.append(f"{names[k]}: the LED at {pts.names[pt]} is left out, "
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
    return LedSolution(result, warnings, keep, sigma_px, obs, np.where(keep[:, None], X, np.nan), sd)


def check_board_for_led(board: tuple, board_path: Path, cams: list[Camera]) -> tuple | None:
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


def board_views_in(result: BundleResult, names: list[str], board, dets: Mapping) -> BoardObservations:  # noqa: ANN001
    """The board views in the world of ``result``: each pose from the camera seeing most corners."""
    best: dict[int, tuple[int, NDArray]] = {}
    for k, cam in enumerate(names):
        K, dist, R, t = result.cameras[k].to_opencv()
        T_world_cv = np.eye(4)
        T_world_cv[:3, :3], T_world_cv[:3, 3] = R.T, -R.T @ t
        counts = dict(zip(*np.unique(dets[cam].frames, return_counts=True), strict=True))
        for f, T in board_poses(board, dets[cam], Intrinsics.from_opencv(K, dist)).items():
            if counts[f] > best.get(f, (0, None))[0]:
                best[f] = (int(counts[f]), T_world_cv @ T)
    return board_observations(board, dets, names, {f: T for f, (_, T) in best.items()}, None)


def _on_control_points(cams0: list[Camera], obs2d: NDArray, full: NDArray, pts: LedPoints,
                       interior: tuple[str, ...], sigma_px: float) -> list[Camera]:  # fmt: skip
    """The starting cameras adjusted to the control points alone (when that is determined).

    Tie points are then triangulated with these cameras rather than with the rough ones, whose
    rays can meet far away or behind a camera.
    """
    idx = np.flatnonzero(full)
    X = pts.known_xyz[idx]
    ci, pi, xy = [], [], []
    for k in range(len(cams0)):
        j = np.flatnonzero(np.isfinite(obs2d[idx, k, 0]))
        if j.size < 6:
            return cams0
        ci.append(np.full(j.size, k))
        pi.append(j)
        xy.append(obs2d[idx[j], k])
    names = [c.name for c in cams0]
    seen_xyz = {c: X[j] for c, j in zip(names, pi, strict=True)}
    seen_xy = dict(zip(names, xy, strict=True))
    sizes = {c.name: (c.width, c.height) for c in cams0}
    try:  # control points that leave a camera undetermined (on a line): keep the rough start
        preflight(names, seen_xyz, seen_xy, sizes, len(expand_interior(interior)), X)
    except MeasurementError:  # the full check after the triangulation names the problem
        return cams0
    obs = PointObservations(np.concatenate(ci), np.concatenate(pi), np.concatenate(xy))
    res = bundle_adjust(cams0, interior=interior, points=X, point_observations=obs, known_xyz=X,
                        known_sigma_m=pts.sigma_m[idx], sigma_px=sigma_px)  # fmt: skip
    if res.adjustment.rank_defect or res.adjustment.status != "converged":
        return cams0
    return list(res.cameras)


def led_tables(doc: dict, sol: LedSolution, data: LedData, names: list[str]) -> None:
    """The report's per-camera and per-point figures of an LED calibration (into ``doc``)."""
    result = sol.result
    res = result.point_residuals_px
    obs_cam, obs_pt = sol.obs.camera, sol.obs.point
    for k, c in enumerate(names):
        r = res[obs_cam == k]
        cam = result.cameras[k]
        doc["cameras"][c].update({
            "n_points": int(r.shape[0]), "rms_px": rms_px(r),
            "max_px": float(np.max(np.linalg.norm(r, axis=1))) if len(r) else None,
            "hull_fraction": image_coverage(sol.obs.xy_px[obs_cam == k], (cam.width, cam.height)),
        })  # fmt: skip
    points: list[dict[str, Any]] = []
    for j, name in enumerate(data.points.names):
        sel = np.flatnonzero(obs_pt == j)
        used = bool(sol.keep[j])
        entry: dict[str, Any] = {"point": name, "kind": data.points.kinds[j], "used": used,
                 "xyz_m": sol.points[j].tolist() if used else None,
                 "sd_m": sol.point_sd[j].tolist() if used else None,
                 "n_cameras": int(sel.size), "rms_px": rms_px(res[sel]) if sel.size else None,
                 "residuals_px": {names[obs_cam[i]]: res[i].tolist() for i in sel},
                 "xy_px": {names[obs_cam[i]]: sol.obs.xy_px[i].tolist() for i in sel}}  # fmt: skip
        if data.detections is not None:
            entry["not_seen_by"] = {c: d.reason[j] for c, d in data.detections.items() if d.reason[j]}
        points.append(entry)
    doc["points"] = points
    doc["rms_px"] = rms_px(res)
    # what the robust weights let through is still worth a look: a false detection, a moved LED
    limit = max(1.0, 10.0 * float(np.median([p["rms_px"] for p in points if p["rms_px"] is not None])))
    for p in points:
        if p["rms_px"] is not None and p["rms_px"] > limit:
            cam, (dx, dy) = max(p["residuals_px"].items(), key=lambda kv: float(np.hypot(*kv[1])))
            doc["warnings"].append(
                f"{p['point']}: residuals of {p['rms_px']:.1f} px RMS (worst "
                f"{float(np.hypot(dx, dy)):.1f} px in {cam}); a false detection or an LED that moved?"
            )
