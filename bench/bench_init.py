"""The automatic initialisation (``--init auto``) and the analysis it starts, against the synthetic truth.

Usage: python bench/bench_init.py [WORK_DIR] [--init-only]

Synthesises (unless already there) 4-camera 640×480 trials: mean gait towards +x and −x at 25 Hz
(100 frames) and at 50 Hz (150 frames, seed 7), ``mocap/test_small.c3d`` at 50 Hz (100 frames)
and 25 Hz (80 frames), ``mocap/treadmill_events.c3d`` at 25 Hz (150 frames). Per trial:

- ``init``: the initialisation exactly as ``analyze`` runs it (every image segmented whole against
  its background image, heads, track, Gabor phase, leading leg, mean-gait states) — person
  presence (every synthetic frame shows the subject), the median distance (px) per camera
  between the head found and the projected true head centre (``ground_truth/head.csv``), the
  starting heading's error against the walking direction (the circular mean of the true pelvis
  heading; the starting pelvis_rz adds the mean gait's pelvis rotation, compared in
  ``start_rmse``), body height, cadence from the Gabor phase, the starting θ_t against the truth (0 at
  each true right heel strike, linear between), the silhouette disagreement of the two leg
  hypotheses, the starting states' RMSE and the stage timings;
- ``analysis``: ``gaitfit analyze --init auto`` (motion model; no keypoints or truth used), its RMSE
  per DOF (deg, mm), the DOFs over the targets (hip/knee flexion 2°, ankle 3°, hip adduction 2.5°,
  pelvis 15 mm) and its timings; ``from_keypoints``: the same analysis started from the trial's
  synthetic keypoints instead, to tell what the start changes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from gaitfit.io.trial import read_trial

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_analyze import SHARED, errors, gaitfit  # noqa: E402

from gaitfit.body import load_model  # noqa: E402
from gaitfit.camera import read_cameras  # noqa: E402
from gaitfit.image import BackgroundModel, open_trial_streams  # noqa: E402
from gaitfit.io.results import read_angles_csv, read_events_csv, read_joints_csv  # noqa: E402
from gaitfit.pipeline.auto_stage import run_automatic_start, segment_whole  # noqa: E402


def _truth_theta(trial: Path, n: int) -> np.ndarray:
    """Strides since a right heel strike per frame from the true events (linear between, extrapolated)."""
    hs = np.array(sorted(e[2] for e in read_events_csv(trial / "ground_truth" / "events.csv")
                         if e[0] == "r" and e[1] == "heel_strike"))  # fmt: skip
    frames = np.arange(n, dtype=float)
    k = np.arange(hs.size, dtype=float)
    if hs.size < 2:
        return np.full(n, np.nan)
    th = np.interp(frames, hs, k)
    slope = np.polyfit(hs, k, 1)[0]
    th[frames < hs[0]] = (frames[frames < hs[0]] - hs[0]) * slope
    th[frames > hs[-1]] = hs.size - 1 + (frames[frames > hs[-1]] - hs[-1]) * slope
    return th


def evaluate(trial: Path) -> dict:
    """The initialisation exactly as ``analyze --init auto`` runs it, against the truth."""
    cams = read_cameras(trial / "cameras.toml")
    streams = open_trial_streams(trial)
    names = streams.cameras
    cameras = [cams[c] for c in names]
    described = read_trial(trial)
    fps = float(described.fps)
    bgs = {}
    for c in names:
        img = cv2.cvtColor(cv2.imread(str(trial / "background" / f"{c}.png")), cv2.COLOR_BGR2RGB)
        bgs[c] = BackgroundModel.from_images([img])
    seg = segment_whole(streams, bgs, set())
    t0 = time.perf_counter()
    height = described.subject_height_m
    auto = run_automatic_start(str(trial), load_model("legs_cones"), cameras, seg, fps, height)
    t_init = time.perf_counter() - t0
    heads, track = seg.heads, auto.track
    F = len(heads)
    truth = read_joints_csv(trial / "ground_truth" / "head.csv", ("head", "head_top"))["joints"]
    legs = load_model("legs")
    gt = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    rz = gt[:, legs.dof_index("pelvis_rz")]
    walk = float(np.angle(np.mean(np.exp(1j * rz))))
    err = np.abs(np.degrees((auto.heading - walk + np.pi) % (2 * np.pi) - np.pi))
    px = {}
    for k, c in enumerate(names):
        d = [np.linalg.norm(h[k].xy - cams[c].project(truth[f, 0]))
             for f, h in enumerate(heads) if h[k].present]  # fmt: skip
        px[c] = round(float(np.median(d)), 2) if d else None
    hs = np.array([e[2] for e in read_events_csv(trial / "ground_truth" / "events.csv")
                   if e[1] == "heel_strike"])  # fmt: skip
    step_truth = 60.0 * (len(hs) - 1) / ((hs.max() - hs.min()) / fps) if hs.size > 1 else float("nan")
    dth = (auto.theta - _truth_theta(trial, F) + 0.5) % 1.0 - 0.5
    n = F * len(names)
    s = auto.summary
    start_err = {}
    for i, d in enumerate(legs.dofs):
        scale = np.degrees(1.0) if d.kind == "rotation" else 1000.0
        e = auto.x[:, i] - gt[:, i]
        if d.name == "pelvis_rz":
            e = (e + np.pi) % (2 * np.pi) - np.pi
        start_err[d.name] = round(float(np.sqrt(np.nanmean(e**2)) * scale), 2)
    return {
        "frames": F,
        "presence": round(sum(o.present for h in heads for o in h) / n, 4),
        "head_px_median": px,
        "heading_error_deg": {
            "median": round(float(np.median(err)), 2),
            "p95": round(float(np.quantile(err, 0.95)), 2),
        },
        "height_m": {
            "track": round(track.height_m, 4),
            "truth_top": round(float(np.median(truth[:, 1, 2])), 4),
        },
        "treadmill": track.treadmill,
        "phase_camera": s["phase_camera"],
        "side_view": [round(float(v), 3) for v in track.side_view],
        "reprojection_px_median": round(float(np.nanmedian(track.reprojection_px)), 3),
        "cadence_gabor": round(auto.cadence_steps_per_min, 2),
        "cadence_truth": round(step_truth, 2),
        "cadence_error_pct": round(100.0 * (auto.cadence_steps_per_min / step_truth - 1.0), 2),
        "theta_start_error_cycles": {
            "mean": round(float(np.mean(dth)), 4),
            "max_abs": round(float(np.max(np.abs(dth))), 4),
        },
        "leading_leg": {k: s["leading_leg"][k] for k in ("disagreement_best", "disagreement_other")},
        "stride_start_m": round(s["stride_length_start_m"], 3),
        "start_rmse": start_err,
        "timings_s": {"segmentation_and_heads": round(seg.seconds, 2), "initialisation": round(t_init, 2),
                      **{k: round(v, 3) for k, v in s["timings_s"].items()}},  # fmt: skip
    }


def analysis(trial: Path, out: Path, init: tuple[str, ...] = ("--init", "auto")) -> dict:
    """``gaitfit analyze`` (motion model; by default from the images), its RMSE and the targets."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", "analyze", str(trial), "--out", str(out),
                           *init, "--force"], capture_output=True, text=True)  # fmt: skip
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"exit": proc.returncode, "error": (proc.stderr.strip().splitlines() or ["?"])[-1]}
    es = errors(trial, out)
    fit = json.loads((out / "fit.json").read_text())
    lim = {"hip_flex": 2.0, "knee_flex": 2.0, "ankle_flex": 3.0, "hip_add": 2.5, "pelvis_t": 15.0}
    over = {n: es[n]["rmse"] for n in es for k, v in lim.items() if n.startswith(k) and es[n]["rmse"] > v}
    return {
        "rmse": {n: v["rmse"] for n, v in es.items()},
        "over_target": over,
        "meets_targets": not over,
        "frames_fitted": [fit["frames"]["fitted"], fit["frames"]["total"]],
        "cadence_after_adjustment": (fit.get("motion") or {}).get("cadence_steps_per_min"),
        "wall_s": round(wall, 1),
        "timings_s": {k: round(v, 2) for k, v in fit["timings_s"].items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path("bench-init"))
    ap.add_argument("--init-only", action="store_true", help="only the initialisation, no analysis")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    c3d, tread = SHARED / "mocap" / "test_small.c3d", SHARED / "mocap" / "treadmill_events.c3d"
    trials = {
        "mean_plus_x": ["--frames", "100", "--fps", "25"],
        "mean_minus_x": ["--frames", "100", "--fps", "25", "--direction=-x"],
        "mean_50hz": ["--frames", "150", "--fps", "50", "--seed", "7"],
    }
    if c3d.exists():
        trials["c3d_50hz"] = ["--frames", "100", "--fps", "50", "--motion", str(c3d)]
        trials["c3d_25hz"] = ["--frames", "80", "--fps", "25", "--motion", str(c3d)]
    if tread.exists():
        trials["treadmill"] = ["--frames", "150", "--fps", "25", "--motion", str(tread)]
    out: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count()}, "trials": {}}
    for name, extra in trials.items():
        trial = args.work / name
        if not (trial / "ground_truth" / "head.csv").exists():
            seed = [] if "--seed" in extra else ["--seed", "5"]
            gaitfit("synth", str(trial), *seed, "--force", *extra)
        out["trials"][name] = {"init": evaluate(trial)}
        if not args.init_only:
            out["trials"][name]["analysis"] = analysis(trial, args.work / f"{name}-auto")
            # the same analysis started from the synthetic keypoints: what the start changes
            kp = analysis(trial, args.work / f"{name}-keypoints", ())
            out["trials"][name]["from_keypoints"] = {k: kp.get(k) for k in ("rmse", "over_target", "error")}
        print(json.dumps({name: out["trials"][name]}), file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
