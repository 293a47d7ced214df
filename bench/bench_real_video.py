"""From a lab's real files to results: ``gaitfit trial`` → ``gaitfit detect`` → fit / analyze.

1. The Pose2Sim demo's real videos (4 cameras, 1080×1920, 60 fps, 100 frames; Qualisys
   calibration): ``make_trial`` → ``run_detect`` (BlazePose) → ``run_fit_keypoints`` with the
   ``legs`` and ``legs_obliquity`` models, compared per joint with Pose2Sim's own triangulation of
   OpenPose keypoints (``pose-3d/*.trc``; not ground truth) as it is and after the best rigid
   alignment (Kabsch over all joints and frames); the same fit of OpenPose's keypoints as the
   reference; and the detector's keypoints against OpenPose's (px per joint and camera, and the
   frames in which BlazePose's left and right are OpenPose's right and left).
2. The UU rig's raw files (4 cameras, 644×486, 50 fps, a seated person): ``gaitfit trial`` →
   ``gaitfit analyze`` as a user runs them: exit code, the last message line, the warnings.

Prints JSON. Needs the shared data (GAITFIT_SHARED_DATA) and the detector (``gaitfit[detect]``);
says what it skipped. Usage: ``python bench/bench_real_video.py [WORKDIR]`` (default a
temporary folder; with a WORKDIR its trials and results are kept to look at).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gaitfit.body import load_model
from gaitfit.camera import read_cameras, triangulate
from gaitfit.io.keypoints import BODY_25, BODY_25B, read_keypoints_dir
from gaitfit.io.markers import trc_joints
from gaitfit.io.results import JOINT_NAMES, read_angles_csv, read_joints_csv
from gaitfit.io.trc import read_trc, trc_to_z_up
from gaitfit.io.trial import read_trial
from gaitfit.pipeline.fit_keypoints import FitKeypointsOptions, run_fit_keypoints
from gaitfit.pipeline.make_trial import make_trial

#: The joints compared with Pose2Sim's triangulation (its LHip … RAnkle, found by name).
JOINTS = ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")
LEG_KEYPOINTS = (
    "hip_l",
    "hip_r",
    "knee_l",
    "knee_r",
    "ankle_l",
    "ankle_r",
    "heel_l",
    "heel_r",
    "toe_l",
    "toe_r",
)
MIRROR = [1, 0, 3, 2, 5, 4, 7, 6, 9, 8]


def _shared() -> Path:
    return Path(
        os.environ.get("GAITFIT_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
    )


def _per_joint(d: np.ndarray) -> dict[str, float]:
    """Median over the frames of distances d (F, 6) per joint of :data:`JOINTS`, rounded."""
    return {n: round(float(np.nanmedian(d[:, i])), 1) for i, n in enumerate(JOINTS)}


def _kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising Σ|R a + t − b|² over the rows of a, b (N, 3)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = (u @ d @ vt).T
    return r, cb - r @ ca


def _distances(joints: np.ndarray, ref: np.ndarray) -> dict:
    """Per joint median distance (mm) as is and after the best rigid alignment; joints (F, 6, 3)."""
    ok = np.isfinite(joints).all(axis=-1) & np.isfinite(ref).all(axis=-1)
    r, t = _kabsch(joints[ok], ref[ok])
    aligned = joints @ r.T + t
    out = {}
    for name, x in (("as_is", joints), ("aligned", aligned)):
        d = 1000 * np.linalg.norm(x - ref, axis=-1)
        out[f"median_mm_{name}"] = round(float(np.nanmedian(d)), 1)
        out[f"median_mm_{name}_per_joint"] = _per_joint(d)
    out["alignment"] = {
        "rotation_deg": round(float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))), 2),
        "translation_mm": [round(float(v), 1) for v in 1000 * t],
    }
    return out


def _fit(keypoints: Path, cameras: Path, out: Path, model: str, ref: np.ndarray) -> dict:
    t0 = time.perf_counter()
    options = FitKeypointsOptions(
        fps=60.0, model=model, max_condition=1e3 if model == "legs" else 1e4, force=True
    )
    s = run_fit_keypoints(keypoints, cameras, out, options)
    joints = read_joints_csv(out / "joints.csv")["joints"][:, [JOINT_NAMES.index(n) for n in JOINTS]]
    fit = json.loads((out / "fit.json").read_text())
    return {
        "model": model,
        "frames_fitted": f"{s['frames']['fitted']}/{s['frames']['total']}",
        "reprojection_median_px": round(s["reprojection_px"]["median"], 2),
        "reprojection_median_px_per_camera": {
            c: round(v, 2) for c, v in s["reprojection_px"]["per_camera"].items()
        },
        "left_right_swaps": fit.get("left_right_swaps"),
        **_distances(joints, ref),
        "seconds": round(time.perf_counter() - t0, 2),
    }


def _fit_vs_fit(a: Path, b: Path, model: str) -> dict:
    """The same fit of two detectors' keypoints: joint distance (mm) and angle RMS difference (°)."""
    legs = load_model(model)
    ja, jb = (
        read_joints_csv(p / "joints.csv")["joints"][:, [JOINT_NAMES.index(n) for n in JOINTS]] for p in (a, b)
    )
    xa, xb = (read_angles_csv(p / "angles.csv", legs)["x"] for p in (a, b))
    d = 1000 * np.linalg.norm(ja - jb, axis=-1)
    rot = [i for i, dof in enumerate(legs.dofs) if dof.kind == "rotation"]
    rms = np.sqrt(np.nanmean((xa[:, rot] - xb[:, rot]) ** 2, axis=0))
    return {
        "model": model,
        "joint_median_mm": round(float(np.nanmedian(d)), 1),
        "joint_median_mm_per_joint": _per_joint(d),
        "angle_rms_difference_deg": {
            legs.dofs[i].name: round(float(np.degrees(r)), 1) for i, r in zip(rot, rms, strict=True)
        },
    }


def _triangulated(trial: Path, ref: np.ndarray, swaps: dict) -> dict:
    """BlazePose's keypoints triangulated (no body model; swaps as the fit found them) vs the reference."""
    cameras = read_cameras(trial / "cameras.toml")
    kp = read_keypoints_dir(trial / "keypoints")
    names = list(JOINTS)
    mirror = [names.index(n[:-1] + ("r" if n.endswith("l") else "l")) for n in names]
    cams = sorted(kp)
    xy = np.zeros((len(kp[cams[0]]), len(names), len(cams), 2))
    w = np.zeros(xy.shape[:-1])
    for k, cam in enumerate(cams):
        for f, people in enumerate(kp[cam].people):
            if len(people):
                p = people[0][[BODY_25[n] for n in names]]
                p = p[mirror] if kp[cam].frames[f] in swaps["frames"].get(cam, []) else p
                xy[f, :, k], w[f, :, k] = np.nan_to_num(p[:, :2]), p[:, 2]
    points = triangulate([cameras[c] for c in cams], xy, w).points
    d = 1000 * np.linalg.norm(points - ref, axis=-1)
    return {
        "median_mm": round(float(np.nanmedian(d)), 1),
        "median_mm_per_joint": _per_joint(d),
    }


def _detector_vs_openpose(detected: Path, openpose: Path) -> dict:
    """Median px per joint and camera between BlazePose and OpenPose (the nearest OpenPose person)."""
    bp, op = read_keypoints_dir(detected), read_keypoints_dir(openpose)
    bi, oi = [BODY_25[n] for n in LEG_KEYPOINTS], [BODY_25B[n] for n in LEG_KEYPOINTS]
    out = {}
    for (cam, b), (_, o) in zip(sorted(bp.items()), sorted(op.items()), strict=True):
        dist, mirrored = [], []
        for f, frame in enumerate(b.frames):
            mine, theirs = b.people[f], o.people[o.index_of(frame)]
            if not len(mine) or not len(theirs):
                continue
            x = mine[0][bi, :2]
            d_all = [np.linalg.norm(p[oi, :2] - x, axis=-1) for p in theirs]
            nearest = int(np.argmin([np.nanmedian(v) if np.isfinite(v).any() else np.inf for v in d_all]))
            d, p = d_all[nearest], theirs[nearest]
            dist.append(d)
            if np.nanmedian(np.linalg.norm(p[oi, :2][MIRROR] - x, axis=-1)) < 0.5 * np.nanmedian(d):
                mirrored.append(int(frame))
        dist = np.array(dist)
        out[cam] = {
            "median_px_per_joint": {
                n: round(float(np.nanmedian(dist[:, i])), 1) for i, n in enumerate(LEG_KEYPOINTS)
            },
            "median_px": round(float(np.nanmedian(dist)), 1),
            "frames_mirrored_against_openpose": mirrored,
        }
    return out


def pose2sim(work: Path) -> dict:
    root = _shared() / "multicam" / "pose2sim_demo"
    if not root.is_dir():
        return {"skipped": f"{root} not found"}
    if importlib.util.find_spec("mediapipe") is None:
        return {"skipped": "the detector is not installed (pip install 'gaitfit[detect]')"}
    from gaitfit.pipeline.detect import run_detect

    session = root / "repo_a948c20" / "S00_P00_T01_BalancingTrial"
    trial = work / "pose2sim_trial"
    t0 = time.perf_counter()
    made = make_trial(
        trial, str(root / "videos" / "{cam}.mp4"), root / "calibration" / "Calib.qca.txt", force=True
    )
    trial_s = time.perf_counter() - t0
    detected = run_detect(trial, force=True)
    turn = np.array(read_trial(trial).tables["source"]["world_rotation"])
    trc = read_trc(session / "pose-3d" / "S00_P00_T01_BalancingTrial_0-100.trc")
    found = trc_joints(trc.markers, trc_to_z_up(trc.points))[0]
    ref = np.stack([found[n] for n in JOINTS], axis=1) @ turn.T
    fits = [
        _fit(trial / "keypoints", trial / "cameras.toml", work / f"pose2sim_{m}", m, ref)
        for m in ("legs", "legs_obliquity")
    ]
    reference = [
        _fit(session / "pose", trial / "cameras.toml", work / f"pose2sim_openpose_{m}", m, ref)
        | {"keypoints": "OpenPose BODY_25B"}
        for m in ("legs", "legs_obliquity")
    ]
    return {
        "trial": {
            "cameras": len(made.cameras),
            "frames": made.n_frames,
            "fps": made.fps,
            "world_up": made.up,
            "seconds": round(trial_s, 2),
        },
        "detect": {
            "seconds": round(detected.seconds, 2),
            "ms_per_image": round(1000 * detected.seconds / (detected.n_frames * len(made.cameras)), 1),
            "frames_with_person": detected.with_person,
        },
        "detector_vs_openpose": _detector_vs_openpose(trial / "keypoints", session / "pose"),
        "fit_detected": fits,
        "fit_openpose_reference": reference,
        "blazepose_fit_vs_openpose_fit": [
            _fit_vs_fit(work / f"pose2sim_{m}", work / f"pose2sim_openpose_{m}", m)
            for m in ("legs", "legs_obliquity")
        ],
        "detector_floor": _triangulated(trial, ref, fits[1]["left_right_swaps"]),
    }


def uu(work: Path) -> dict:
    rig = _shared() / "multicam" / "uu_4cam"
    if not rig.is_dir():
        return {"skipped": f"{rig} not found"}
    trial, out = work / "uu_trial", work / "uu_results"
    cli = [sys.executable, "-m", "gaitfit.cli"]
    runs = {}
    videos, backgrounds = str(rig / "{cam}" / "video.avi"), str(rig / "{cam}" / "background.avi")
    for step, args in (
        ("trial", ["trial", str(trial), "--videos", videos, "--calibration", str(rig),
                   "--backgrounds", backgrounds, "--force"]),
        ("analyze", ["analyze", str(trial), "--out", str(out), "--force"]),
    ):  # fmt: skip
        t0 = time.perf_counter()
        env = {**os.environ, "COLUMNS": "400"}  # log lines unwrapped
        proc = subprocess.run([*cli, *args], capture_output=True, text=True, env=env)
        lines = [
            ln.strip() for ln in (proc.stderr if proc.returncode else proc.stdout).splitlines() if ln.strip()
        ]
        seconds = round(time.perf_counter() - t0, 1)
        runs[step] = {
            "exit_code": proc.returncode,
            "seconds": seconds,
            "last_line": lines[-1] if lines else "",
        }
        if proc.returncode:
            break
    if (out / "fit.json").is_file():
        fit = json.loads((out / "fit.json").read_text())
        runs["analyze"]["warnings"] = fit.get("warnings")
        st = (
            json.loads((out / "spatiotemporal.json").read_text())
            if (out / "spatiotemporal.json").is_file()
            else {}
        )
        runs["analyze"]["cadence_steps_per_min"] = st.get("cadence_steps_per_min")
    return runs


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        doc = {"benchmark": "real_video", "pose2sim_demo": pose2sim(work), "uu_4cam": uu(work)}
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
