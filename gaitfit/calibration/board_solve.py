"""Board calibrations (docs/calibration.md): detection, lenses, the starting rig and the adjustment."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gaitfit.calibration.board_rig import Intrinsics, calibrate_intrinsics, initial_rig
from gaitfit.calibration.boards import Board, BoardDetections, detect_board_video, read_board
from gaitfit.calibration.bundle import BoardObservations, BundleResult, bundle_adjust, expand_interior
from gaitfit.calibration.quality import check_result, image_coverage, rms_px
from gaitfit.camera import INTERIOR_NAMES, Camera

__all__ = ["BOARD_INTERIOR", "board_detections", "board_lenses", "board_observations", "board_tables",
           "solve_board"]  # fmt: skip

#: A board calibration adjusts every interior parameter by default.
BOARD_INTERIOR = INTERIOR_NAMES


def board_detections(
    board_path: Path, videos: Mapping[str, Path], progress: Callable[[int, int], None] | None
) -> tuple[Board, dict[str, BoardDetections], float]:
    """The board and its detections per camera, with the time they took."""
    board = read_board(board_path)
    t0 = time.perf_counter()
    dets = {}
    for i, (cam, path) in enumerate(videos.items()):
        dets[cam] = detect_board_video(board, cam, path)
        if progress is not None:
            progress(i + 1, len(videos))
    return board, dets, time.perf_counter() - t0


def board_lenses(
    board: Board,
    dets: Mapping[str, BoardDetections],
    lens: Mapping[str, Camera] | None,
    interior: tuple[str, ...] = BOARD_INTERIOR,
) -> dict[str, Intrinsics]:
    """A lens per camera: given (``lens``), or OpenCV's calibration from its board views.

    OpenCV calibrates only what the adjustment will adjust: a distortion term left out of
    ``interior`` is held at 0 (not left at whatever value OpenCV found for it), and without ``s_y``
    the pixels are square.
    """
    import cv2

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
            intr[cam] = Intrinsics.from_opencv(K, dist)
        else:
            intr[cam] = calibrate_intrinsics(board, d, flags=flags)
    return intr


def solve_board(
    board_path: Path,
    videos: Mapping[str, Path],
    interior: tuple[str, ...],
    sigma_px: float,
    origin_frame: int | None,
    lens: Mapping[str, Camera] | None,
    progress: Callable[[int, int], None] | None,
) -> tuple[BundleResult, dict, list[str]]:
    """Calibrate from board videos alone: detection, lenses, starting rig, one bundle adjustment.

    The world frame is the board at ``origin_frame`` (docs/calibration.md); returns the result,
    the report's extra entries and the warnings (poor spread, few views).
    """
    board, dets, t_det = board_detections(board_path, videos, progress)
    intr = board_lenses(board, dets, lens, interior)
    origin = origin_frame if origin_frame is not None else board.origin_frame
    cams0, T_world_board, origin = initial_rig(board, dets, intr, origin)
    names = list(videos)
    frames = sorted(T_world_board)
    obs = board_observations(board, dets, names, T_world_board, origin)
    warnings = []
    for k, cam in enumerate(names):
        n_views = np.unique(obs.view[obs.camera == k]).size
        cover = image_coverage(obs.xy_px[obs.camera == k], (cams0[cam].width, cams0[cam].height))
        if cover < 0.25:
            warnings.append(f"{cam}: the board corners cover only {cover:.0%} of the image (poor spread)")
        if n_views < 8:
            warnings.append(f"{cam}: the board was used in only {n_views} views")
    result = bundle_adjust([cams0[c] for c in names], interior=interior, boards=obs, sigma_px=sigma_px)
    check_result(result)
    extra = {"board": {"file": str(board_path), "type": board.type, "columns": board.columns,
                       "rows": board.rows, "square_m": board.square_m, "origin_frame": int(origin)},
             "detection_s": t_det,
             "intrinsics_opencv": {c: {"rms_px": float(i.rms_px), "n_views": int(i.n_views)}
                                   for c, i in intr.items() if lens is None or c not in lens},
             "frames": frames, "names": names, "observations": obs}  # fmt: skip
    return result, extra, warnings


def board_observations(
    board: Board,
    dets: Mapping[str, BoardDetections],
    names: list[str],
    poses: Mapping[int, NDArray],
    datum_frame: int | None,
) -> BoardObservations:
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
    camera, view, corner, xy_px = (np.concatenate(a) for a in (ci, vi, co, xy))
    poses_v = np.array([poses[f] for f in frames])
    return BoardObservations(board.object_points(), camera, view, corner, xy_px, poses_v, datum)


def board_tables(doc: dict, result: BundleResult, obs: BoardObservations, names: list[str],
                  frames: list[int]) -> None:  # fmt: skip
    """The report's per-camera figures and per-view RMS of a board calibration (into ``doc``)."""
    res = result.board_residuals_px
    for k, c in enumerate(names):
        sel = obs.camera == k
        cam = result.cameras[k]
        doc["cameras"][c].update({
            "n_points": int(sel.sum()), "n_views": int(np.unique(obs.view[sel]).size),
            "rms_px": rms_px(res[sel]),
            "max_px": float(np.max(np.linalg.norm(res[sel], axis=1))) if sel.any() else None,
            "hull_fraction": image_coverage(obs.xy_px[sel], (cam.width, cam.height)),
        })  # fmt: skip
    views = []
    for v, f in enumerate(frames):
        sel = obs.view == v
        views.append({"frame": int(f), "cameras": [names[k] for k in np.unique(obs.camera[sel])],
                      "n_corners": int(sel.sum()), "rms_px": rms_px(res[sel])})  # fmt: skip
    doc["views"] = views
    doc["rms_px"] = rms_px(res)
