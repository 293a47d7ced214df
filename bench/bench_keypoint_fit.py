"""Speed of the 4-camera 2D-keypoint fit: one Gauss–Newton iteration and a whole frame.

Prints JSON. Synthetic frame (standard 4-camera rig, 10 joints, σ = 1 px); when the shared data
is present also the whole Pose2Sim demo trial (100 frames, lengths estimated).
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.estimation import adjust
from gaitfit.fit.keypoints import FIT_JOINTS, KeypointFitSettings, fit_frame, keypoint_rows
from gaitfit.synth import default_rig, mean_gait


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    model = load_model("legs")
    L = lengths_from_height(model, 1.75)
    cams = default_rig(np.array([[-1.5, 0.0], [1.5, 0.0]]), 4)
    x_true = mean_gait(20, 50.0).x[7]
    rng = np.random.default_rng(0)
    w = landmark_positions(model, x_true, L, FIT_JOINTS)
    xy = np.stack([c.project(w) for c in cams]) + rng.normal(0, 1.0, (4, 10, 2))
    conf = np.ones((4, 10))
    settings = KeypointFitSettings(sigma_px=1.0)
    start = x_true + rng.normal(0, 0.05, 12)

    def rows():
        return keypoint_rows(model, cams, start, L, xy, conf, settings)

    def one_iteration():
        return adjust(
            lambda x: keypoint_rows(model, cams, x, L, xy, conf, settings),
            start,
            model.dof_names,
            max_iterations=1,
            robust="huber",
        )

    def whole_frame():
        return fit_frame(model, cams, L, xy, conf, start, settings)

    res, _ = whole_frame()
    out = {
        "benchmark": "keypoint_fit",
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count()},
        "frame": {"cameras": 4, "joints": 10, "observations": res.n_observations, "unknowns": res.n_unknowns},
        "rows_ms": 1e3 * median_time(rows, 200),
        "gauss_newton_iteration_ms": 1e3 * median_time(one_iteration, 100),
        "whole_frame_ms": 1e3 * median_time(whole_frame, 50),
        "whole_frame_iterations": res.iterations,
    }
    shared = Path(
        os.environ.get("GAITFIT_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
    )
    p2s = shared / "multicam" / "pose2sim_demo"
    if p2s.is_dir():
        from gaitfit.pipeline.fit_keypoints import FitKeypointsOptions, run_fit_keypoints

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = run_fit_keypoints(
                p2s / "repo_a948c20" / "S00_P00_T01_BalancingTrial" / "pose",
                p2s / "calibration" / "Calib.qca.txt",
                tmp,
                FitKeypointsOptions(fps=60.0),
            )
            out["pose2sim_trial"] = {
                "frames": summary["frames"]["total"],
                "total_s": time.perf_counter() - t0,
                "stages_s": summary["timings_s"],
                "reprojection_median_px": summary["reprojection_px"]["median"],
            }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
