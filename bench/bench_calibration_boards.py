"""Board calibration (gaitfit.calibration.boards) on real data, against the tools that made it.

Usage: python bench/bench_calibration_boards.py [--only caliscope|uu] [--every K] [--uu-every K]

Data: ``$GAITFIT_SHARED_DATA`` (default ``<repo>/../shared/data``), skipped with a message when absent.

- ``caliscope`` (``multicam/caliscope_charuco_4cam``: four 1280×720 ChArUco videos, caliscope's
  ``camera_array.toml``): detection per camera (frames with the board, corners, time, and the
  agreement with caliscope's own corners in ``xy_CHARUCO.csv``, video frame = sync_index − first
  sync_index); intrinsics per camera (fx, fy, cx, cy, distortion beside camera_array's, our RMS and
  theirs on our corners); :func:`initial_rig`, and the poses of cam_1…3 relative to cam_0 against
  camera_array's (rotation angle, translation difference) — once with our intrinsics and once with
  camera_array's, which separates the lens from the rig.
- ``uu`` (``multicam/uu_4cam``: per camera ``checkerboard.avi`` 644×486, ``intrinsics.xml``,
  ``config.xml``): detection; intrinsics (the board lies still on the floor in these videos, so
  this is expected to fail with one distinct view — the message is reported); intrinsics.xml
  against config.xml (c, h, s_y, distortion); both lenses' RMS on our corners; the board pose
  from our corners with config.xml's lens against config.xml's rvec/tvec.

:func:`load_caliscope` and :func:`load_uu` return the board, detections, intrinsics, rig and the
reference values for reuse (e.g. by a bundle adjustment benchmark).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np

from gaitfit.calibration.board_rig import (
    Intrinsics,
    board_poses,
    calibrate_intrinsics,
    corner_rms,
    initial_rig,
)
from gaitfit.calibration.boards import detect_board_video, read_board
from gaitfit.errors import GaitfitError

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("GAITFIT_SHARED_DATA", REPO.parent / "shared" / "data"))
CALISCOPE = SHARED / "multicam" / "caliscope_charuco_4cam"
UU = SHARED / "multicam" / "uu_4cam"


# ------------------------------------------------------------------------------- helpers
def _rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, float).reshape(3)
    return T


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _pose_diff(T_est: np.ndarray, T_ref: np.ndarray) -> dict:
    """Rotation angle (deg) and translation difference (cm) of two rigid transforms."""
    return {
        "rotation_deg": round(_angle_deg(T_est[:3, :3] @ T_ref[:3, :3].T), 3),
        "translation_cm": round(100.0 * float(np.linalg.norm(T_est[:3, 3] - T_ref[:3, 3])), 2),
    }


def _r(x: float, n: int = 4) -> float:
    return round(float(x), n)


def _lens(K: np.ndarray, dist: np.ndarray) -> dict:
    return {
        "fx": _r(K[0, 0], 2), "fy": _r(K[1, 1], 2), "cx": _r(K[0, 2], 2), "cy": _r(K[1, 2], 2),
        "distortion": [_r(d, 4) for d in np.asarray(dist, float).reshape(-1)[:5]],
    }  # fmt: skip


def _T_cv(camera) -> np.ndarray:  # noqa: ANN001 - gaitfit Camera
    _, _, R, t = camera.to_opencv()
    return _rt(R, t)


def _xml_matrix(path: Path, tag: str) -> np.ndarray:
    node = ET.parse(path).getroot().find(tag)
    shape = int(node.find("rows").text), int(node.find("cols").text)
    return np.array(node.find("data").text.split(), dtype=float).reshape(shape)


# ----------------------------------------------------------------------------- caliscope
def load_caliscope(folder: Path = CALISCOPE, every: int = 1) -> dict:
    """Board, detections, intrinsics, initial rig and caliscope's values for the 4-camera ChArUco set.

    Returns a dict: ``board``; ``cameras`` (ids ``cam_0`` …); ``detections`` and ``intrinsics`` by
    camera; ``rig`` = (cameras, T_world_board, origin_frame) of :func:`initial_rig`;
    ``reference`` = {cam: {"K", "dist", "T_cam_world" (OpenCV, m), "error"}} from camera_array.toml;
    ``first_sync_index``; ``timings_s``.
    """
    board = read_board(folder / "charuco.toml")
    array = tomllib.loads((folder / "camera_array.toml").read_text())["cameras"]
    names = [f"cam_{k}" for k in sorted(int(k) for k in array)]
    reference = {}
    for name in names:
        c = array[name.split("_")[1]]
        reference[name] = {
            "K": np.array(c["matrix"], float), "dist": np.array(c["distortions"], float),
            "T_cam_world": _rt(np.array(c["rotation"], float), c["translation"]), "error": float(c["error"]),
        }  # fmt: skip
    timings: dict = {"detection_s": {}, "intrinsics_s": {}}
    detections, intrinsics = {}, {}
    for name in names:
        t0 = time.perf_counter()
        detections[name] = detect_board_video(board, name, folder / f"{name}.mp4", every=every)
        timings["detection_s"][name] = round(time.perf_counter() - t0, 3)
        t0 = time.perf_counter()
        intrinsics[name] = calibrate_intrinsics(board, detections[name])
        timings["intrinsics_s"][name] = round(time.perf_counter() - t0, 3)
    t0 = time.perf_counter()
    rig = initial_rig(board, detections, intrinsics)
    timings["initial_rig_s"] = round(time.perf_counter() - t0, 3)
    with open(folder / "timestamps.csv", newline="") as fh:
        first = min(int(r["sync_index"]) for r in csv.DictReader(fh))
    return {
        "board": board, "cameras": names, "detections": detections, "intrinsics": intrinsics, "rig": rig,
        "reference": reference, "first_sync_index": first, "timings_s": timings,
    }  # fmt: skip


def _relative_poses(cams: dict, reference: dict, names: list[str]) -> dict:
    """Pose of each camera relative to the first, ours against caliscope's."""
    base = names[0]
    out = {}
    for name in names[1:]:
        ours = _T_cv(cams[name]) @ np.linalg.inv(_T_cv(cams[base]))
        theirs = reference[name]["T_cam_world"] @ np.linalg.inv(reference[base]["T_cam_world"])
        out[f"{name}_vs_{base}"] = {
            **_pose_diff(ours, theirs),
            "baseline_cm_theirs": round(100.0 * float(np.linalg.norm(theirs[:3, 3])), 1),
            "baseline_cm_ours": round(100.0 * float(np.linalg.norm(ours[:3, 3])), 1),
        }
    return out


def _agreement_with_caliscope(folder: Path, data: dict) -> dict:
    """Our corners against caliscope's xy_CHARUCO.csv (same frame and corner id)."""
    theirs: dict = {}
    with open(folder / "xy_CHARUCO.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            key = (
                f"cam_{r['cam_id']}",
                int(r["sync_index"]) - data["first_sync_index"],
                int(r["keypoint_id"]),
            )
            theirs[key] = (float(r["img_loc_x"]), float(r["img_loc_y"]))
    out = {}
    for name, det in data["detections"].items():
        ours = {(name, int(f), int(i)): xy for f, i, xy in zip(det.frames, det.ids, det.xy_px, strict=True)}
        mine = {k for k in theirs if k[0] == name}
        common = sorted(set(ours) & mine)
        err = np.array([np.linalg.norm(ours[k] - np.array(theirs[k])) for k in common])
        out[name] = {
            "corners_both": len(common), "only_caliscope": len(mine - set(ours)),
            "only_ours": len(set(ours) - mine),
            "distance_px": {"median": _r(np.median(err), 3), "p95": _r(np.percentile(err, 95), 3),
                            "max": _r(err.max(), 3)},
        }  # fmt: skip
    return out


def bench_caliscope(folder: Path, every: int) -> dict:
    data = load_caliscope(folder, every)
    board, names, ref = data["board"], data["cameras"], data["reference"]
    per_camera = {}
    for name in names:
        det, intr = data["detections"][name], data["intrinsics"][name]
        K_ref, d_ref = ref[name]["K"], ref[name]["dist"]
        per_camera[name] = {
            "frames_with_board": int(det.frame_indices.size),
            "corners": int(det.ids.size),
            "detection_s": data["timings_s"]["detection_s"][name],
            "ours": {**_lens(intr.K, intr.dist), "n_views": intr.n_views, "rms_px": _r(intr.rms_px)},
            "caliscope": {**_lens(K_ref, d_ref), "stated_error": ref[name]["error"]},
            "difference": {
                "fx": _r(intr.K[0, 0] - K_ref[0, 0], 2),
                "fy": _r(intr.K[1, 1] - K_ref[1, 1], 2),
                "cx": _r(intr.K[0, 2] - K_ref[0, 2], 2),
                "cy": _r(intr.K[1, 2] - K_ref[1, 2], 2),
            },  # fmt: skip
            "rms_on_our_corners_px": {
                "ours": _r(corner_rms(board, det, intr.K, intr.dist)),
                "caliscope": _r(corner_rms(board, det, K_ref, d_ref)),
            },
        }
    cams, T_world_board, origin = data["rig"]
    bundle = _bundle_caliscope(folder, ref, names)
    theirs_intr = {n: Intrinsics.from_opencv(ref[n]["K"], ref[n]["dist"]) for n in names}
    t0 = time.perf_counter()
    cams_theirs, _, _ = initial_rig(board, data["detections"], theirs_intr, origin)
    return {
        "board": {
            "columns": board.columns,
            "rows": board.rows,
            "square_m": board.square_m,
            "marker_m": board.marker_m,
            "dictionary": board.dictionary,
            "inverted": board.inverted,
        },
        "frame_mapping": f"video frame = sync_index - {data['first_sync_index']}",
        "cameras": per_camera,
        "agreement_with_xy_CHARUCO": _agreement_with_caliscope(folder, data),
        "initial_rig": {
            "origin_frame": origin,
            "board_poses": len(T_world_board),
            "relative_to_cam_0_with_our_intrinsics": _relative_poses(cams, ref, names),
            "relative_to_cam_0_with_caliscope_intrinsics": _relative_poses(cams_theirs, ref, names),
        },  # fmt: skip
        "timings_s": {
            **data["timings_s"],
            "initial_rig_caliscope_lens_s": round(time.perf_counter() - t0, 3),
        },
        "bundle": bundle,
    }


def _bundle_caliscope(folder: Path, ref: dict, names: list[str]) -> dict:
    """``gaitfit calibrate`` on the videos: lens from the videos, caliscope's lens fixed, or as a start."""
    import shutil
    import tempfile

    from gaitfit.calibration import CalibrateOptions, run_calibrate
    from gaitfit.camera import read_cameras

    variants = {
        "lens_from_these_videos": CalibrateOptions(force=True),
        "caliscope_lens_fixed": CalibrateOptions(
            initial=folder / "camera_array.toml", interior=(), force=True
        ),
        "caliscope_lens_as_start": CalibrateOptions(initial=folder / "camera_array.toml", force=True),
    }
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for p in sorted(folder.glob("cam_*.mp4")) + [folder / "charuco.toml"]:
            shutil.copy(p, work / p.name)
        for key, opts in variants.items():
            t0 = time.perf_counter()
            doc = run_calibrate(work, None, opts)
            cams = read_cameras(work / "cameras.toml")
            out[key] = {
                "relative_to_cam_0": _relative_poses(cams, ref, names),
                "rms_px": _r(doc["rms_px"]), "sigma0": _r(doc["adjustment"]["sigma0"]),
                "rms_px_per_camera": {c: _r(d["rms_px"]) for c, d in doc["cameras"].items()},
                "iterations": doc["adjustment"]["iterations"],
                "timings_s": {k: _r(v, 2) for k, v in doc["timings_s"].items()},
                "wall_s": _r(time.perf_counter() - t0, 1),
            }  # fmt: skip
    return out


# ------------------------------------------------------------------------------------ UU
def load_uu(folder: Path = UU, every: int = 1) -> dict:
    """Board, detections, intrinsics (or the reason there are none) and the UU rig's own values.

    Returns a dict: ``board``; ``cameras`` (``cam1`` …); ``detections`` by camera; ``intrinsics``
    by camera (an :class:`Intrinsics`, or the error message as a str); ``reference`` =
    {cam: {"config": {"K", "dist", "T_cam_world" (OpenCV, m)}, "intrinsics_xml": {"K", "dist"}}};
    ``timings_s``.
    """
    board = read_board(folder / "checkerboard.xml")
    names = sorted(p.name for p in folder.iterdir() if (p / "checkerboard.avi").is_file())
    timings: dict = {"detection_s": {}}
    detections, intrinsics, reference = {}, {}, {}
    for name in names:
        cfg, ixml = folder / name / "config.xml", folder / name / "intrinsics.xml"
        rvec, tvec_mm = _xml_matrix(cfg, "Rotation").reshape(3), _xml_matrix(cfg, "Translation").reshape(3)
        reference[name] = {
            "config": {"K": _xml_matrix(cfg, "CameraMatrix"),
                       "dist": _xml_matrix(cfg, "DistortionCoeffs").ravel(),
                       "T_cam_world": _rt(cv2.Rodrigues(rvec)[0], tvec_mm / 1000.0)},
            "intrinsics_xml": {"K": _xml_matrix(ixml, "CameraMatrix"),
                               "dist": _xml_matrix(ixml, "DistortionCoeffs").ravel()},
        }  # fmt: skip
        t0 = time.perf_counter()
        detections[name] = detect_board_video(board, name, folder / name / "checkerboard.avi", every=every)
        timings["detection_s"][name] = round(time.perf_counter() - t0, 3)
        try:
            intrinsics[name] = calibrate_intrinsics(board, detections[name])
        except GaitfitError as exc:
            intrinsics[name] = str(exc)
    return {
        "board": board, "cameras": names, "detections": detections, "intrinsics": intrinsics,
        "reference": reference, "timings_s": timings,
    }  # fmt: skip


def _interior(K: np.ndarray) -> dict:
    """Our camera's interior from K: c = −fx, h = (cx, cy), s_y = fy/fx (DESIGN §4)."""
    return {"c": -K[0, 0], "hx": K[0, 2], "hy": K[1, 2], "s_y": K[1, 1] / K[0, 0]}


def _interior_diff(K_a: np.ndarray, d_a: np.ndarray, K_b: np.ndarray, d_b: np.ndarray) -> dict:
    a, b = _interior(K_a), _interior(K_b)
    out = {f"d{k}": _r(a[k] - b[k], 4 if k == "s_y" else 2) for k in a}
    out["ddistortion"] = [_r(x, 4) for x in (np.asarray(d_a).ravel()[:5] - np.asarray(d_b).ravel()[:5])]
    return out


def _single_view_focal(board, det, K_cfg: np.ndarray, d_cfg: np.ndarray, K_ixml: np.ndarray) -> dict:  # noqa: ANN001
    """The one thing a static board can give: f from one view, with config.xml's h and distortion.

    The board lies still in every frame, so the corners are averaged over the frames; OpenCV's
    single-view calibration then estimates f (square pixels) with the principal point and the
    distortion held at config.xml's values.
    """
    ids = np.unique(det.ids)
    xy = np.array([det.xy_px[det.ids == i].mean(axis=0) for i in ids], np.float32)
    obj = board.object_points()[ids].astype(np.float32)
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT | cv2.CALIB_FIX_ASPECT_RATIO
    flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_FIX_TANGENT_DIST
    K0 = K_cfg.copy()
    K0[1, 1] = K0[0, 0]
    rms, K, *_ = cv2.calibrateCamera([obj], [xy], det.image_size, K0, d_cfg.copy(), flags=flags)
    fx = K[0, 0]
    return {"fx": _r(fx, 2), "config_xml_fx": _r(K_cfg[0, 0], 2), "intrinsics_xml_fx": _r(K_ixml[0, 0], 2),
            "minus_config_xml": _r(fx - K_cfg[0, 0], 2), "minus_intrinsics_xml": _r(fx - K_ixml[0, 0], 2),
            "rms_px": _r(rms)}  # fmt: skip


def bench_uu(folder: Path, every: int) -> dict:
    data = load_uu(folder, every)
    board = data["board"]
    # the half turn of the 8 × 6 grid about its centre: the numbering the colours cannot exclude
    half_turn = _rt(np.diag([-1.0, -1.0, 1.0]), [(board.columns - 1) * board.square_m,
                                                 (board.rows - 1) * board.square_m, 0.0])  # fmt: skip
    per_camera = {}
    for name in data["cameras"]:
        det, intr, ref = data["detections"][name], data["intrinsics"][name], data["reference"][name]
        cfg, ixml = ref["config"], ref["intrinsics_xml"]
        entry: dict = {
            "frames_with_board": int(det.frame_indices.size),
            "corners": int(det.ids.size),
            "detection_s": data["timings_s"]["detection_s"][name],
            "config_xml": _lens(cfg["K"], cfg["dist"]),
            "intrinsics_xml": _lens(ixml["K"], ixml["dist"]),
            "intrinsics_xml_minus_config_xml": _interior_diff(ixml["K"], ixml["dist"], cfg["K"], cfg["dist"]),
        }
        if isinstance(intr, str):
            entry["ours"] = {"error": intr}
        else:
            entry["ours"] = {**_lens(intr.K, intr.dist), "n_views": intr.n_views, "rms_px": _r(intr.rms_px)}
            entry["ours_minus_config_xml"] = _interior_diff(intr.K, intr.dist, cfg["K"], cfg["dist"])
            entry["ours_minus_intrinsics_xml"] = _interior_diff(intr.K, intr.dist, ixml["K"], ixml["dist"])
        if det.ids.size:
            entry["rms_on_our_corners_px"] = {
                "config_xml": _r(corner_rms(board, det, cfg["K"], cfg["dist"])),
                "intrinsics_xml": _r(corner_rms(board, det, ixml["K"], ixml["dist"])),
            }
            if not isinstance(intr, str):
                entry["rms_on_our_corners_px"]["ours"] = _r(corner_rms(board, det, intr.K, intr.dist))
            entry["single_view_focal"] = _single_view_focal(board, det, cfg["K"], cfg["dist"], ixml["K"])
            poses = board_poses(board, det, Intrinsics.from_opencv(cfg["K"], cfg["dist"]))
            T = poses[min(poses)]
            entry["board_pose_vs_config_xml"] = {
                "our_numbering": _pose_diff(T, cfg["T_cam_world"]),
                "half_turned_numbering": _pose_diff(T @ half_turn, cfg["T_cam_world"]),
                "distance_m_ours": _r(np.linalg.norm(T[:3, 3]), 3),
                "distance_m_config_xml": _r(np.linalg.norm(cfg["T_cam_world"][:3, 3]), 3),
            }
        per_camera[name] = entry
    return {
        "board": {"columns": board.columns, "rows": board.rows, "square_m": board.square_m},
        "cameras": per_camera,
        "timings_s": data["timings_s"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=["caliscope", "uu"], help="run one data set only")
    ap.add_argument("--every", type=int, default=1, help="search every K-th frame (caliscope)")
    ap.add_argument("--uu-every", type=int, default=1, help="search every K-th frame (UU)")
    a = ap.parse_args()
    out: dict = {
        "machine": {"python": platform.python_version(), "opencv": cv2.__version__, "cpus": os.cpu_count()},
    }
    t0 = time.perf_counter()
    for key, folder, run, every in (("caliscope", CALISCOPE, bench_caliscope, a.every),
                                    ("uu", UU, bench_uu, a.uu_every)):  # fmt: skip
        if a.only and a.only != key:
            continue
        if not folder.is_dir():
            out[key] = {"skipped": f"{folder} not found (set GAITFIT_SHARED_DATA to the shared/data folder)"}
            print(out[key]["skipped"], file=sys.stderr)
            continue
        out[key] = run(folder, every)
    out["total_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
