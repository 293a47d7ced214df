"""Accuracy of fit-keypoints on real data: the Pose2Sim demo's balancing trial (4 cameras, 100 frames).

Prints JSON: median reprojection error (px, overall and per camera) and the median distance (mm)
of our hip, knee and ankle centres to Pose2Sim's own triangulated TRC, for the built-in leg
models and for both readings of the calibration (Qualisys file as written; Pose2Sim's TOML with
distortion coefficients divided by 64). ``legs_obliquity`` is run with max_condition 1e4: pelvic
obliquity and hip rotation are weakly determined by leg keypoints (conditions 500–2100).
Needs the shared data (GAITFIT_SHARED_DATA).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from gaitfit.io.results import JOINT_NAMES, read_joints_csv
from gaitfit.io.trc import read_trc, trc_to_z_up
from gaitfit.pipeline.fit_keypoints import FitKeypointsOptions, run_fit_keypoints

PAIRS = {
    "hip_l": "LHip",
    "knee_l": "LKnee",
    "ankle_l": "LAnkle",
    "hip_r": "RHip",
    "knee_r": "RKnee",
    "ankle_r": "RAnkle",
}


def main() -> int:
    shared = Path(
        os.environ.get("GAITFIT_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
    )
    root = shared / "multicam" / "pose2sim_demo"
    if not root.is_dir():
        print(json.dumps({"skipped": f"{root} not found"}))
        return 0
    trial = root / "repo_a948c20" / "S00_P00_T01_BalancingTrial"
    trc = read_trc(trial / "pose-3d" / "S00_P00_T01_BalancingTrial_0-100.trc")
    ref = trc_to_z_up(trc.points)
    calibrations = {
        "qualisys_qca": root / "calibration" / "Calib.qca.txt",
        "pose2sim_toml": root / "repo_a948c20" / "Calib_qualisys.toml",
    }
    runs = []
    for model in ("legs", "legs_obliquity"):
        for cal_name, cal in calibrations.items():
            if model != "legs" and cal_name != "qualisys_qca":
                continue
            with tempfile.TemporaryDirectory() as tmp:
                s = run_fit_keypoints(
                    trial / "pose",
                    cal,
                    tmp,
                    FitKeypointsOptions(fps=60.0, model=model, max_condition=1e3 if model == "legs" else 1e4),
                )
                joints = read_joints_csv(Path(tmp) / "joints.csv")["joints"]
            d = {
                n: 1000
                * np.linalg.norm(joints[:, JOINT_NAMES.index(n)] - ref[:, trc.markers.index(m)], axis=-1)
                for n, m in PAIRS.items()
            }
            runs.append(
                {
                    "model": model,
                    "calibration": cal_name,
                    "frames_fitted": s["frames"]["fitted"],
                    "reprojection_median_px": s["reprojection_px"]["median"],
                    "reprojection_median_px_per_camera": s["reprojection_px"]["per_camera"],
                    "joint_centre_median_mm": float(np.nanmedian(np.concatenate(list(d.values())))),
                    "joint_centre_median_mm_per_joint": {n: float(np.nanmedian(v)) for n, v in d.items()},
                    "fit_s": s["timings_s"]["fit_s"],
                }
            )
    print(json.dumps({"benchmark": "pose2sim_balancing_accuracy", "runs": runs}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
