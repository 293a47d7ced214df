"""Accuracy and speed of ``gaitfit analyze`` (per-frame contour fit) on the issue-4 acceptance trials.

Usage: python bench/bench_analyze.py [WORK_DIR] [--frames 80] [--fps 25] [--seed 5] [--jobs 0]

Synthesises (unless already there) WORK_DIR/mean (mean gait) and, when the shared data is present,
WORK_DIR/c3d (motion from ``mocap/test_small.c3d``): 4 cameras, 640×480, default noise. Runs
``analyze --observations contours --motion-model none`` from the synthetic keypoints and the
keypoint-only fit, and prints one JSON document: RMSE and bias against ``ground_truth/angles.csv``
per DOF for both fits (degrees, mm), whether the contour fit beats the keypoint fit on every joint,
frames converged, per-camera residual RMS, fitted segment lengths against the truth, the stage
timings and camera-images per second (segmentation + edge search + fit, with and without the
shape fit).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from gaitfit.body import lengths_from_height, load_model
from gaitfit.io.results import read_angles_csv
from gaitfit.synth.motion import load_motion

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("GAITFIT_SHARED_DATA", REPO.parent / "shared" / "data"))


def gaitfit(*args: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"gaitfit {' '.join(args)} failed:\n{proc.stderr[-2000:]}")


def errors(trial: Path, results: Path) -> dict:
    legs = load_model("legs")
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    x = read_angles_csv(results / "angles.csv", legs)["x"]
    e = x - truth
    out = {}
    for i, d in enumerate(legs.dofs):
        scale = np.degrees(1.0) if d.kind == "rotation" else 1000.0
        ok = np.isfinite(e[:, i])
        out[d.name] = {
            "rmse": round(float(np.sqrt(np.mean(e[ok, i] ** 2)) * scale), 2),
            "bias": round(float(np.mean(e[ok, i]) * scale), 2),
        }
    return out


def true_lengths(trial: Path) -> dict:
    """The synthetic subject's segment lengths, derived as ``gaitfit synth`` does."""
    meta = tomllib.loads((trial / "trial.toml").read_text())
    legs = load_model("legs")
    height = float(meta["trial"]["subject_height_m"])
    motion = meta.get("synth", {}).get("motion")
    if motion and motion != "mean_gait":
        syn, tr = meta["synth"], meta["trial"]
        L = load_motion(
            motion,
            start=int(syn.get("start", 0)),
            n_frames=int(tr["frames"]),
            fps=float(tr["fps"]),
            height_m=height,
        ).lengths
    else:
        L = lengths_from_height(legs, height)
    return {n: round(float(v), 4) for n, v in zip(legs.length_names, L, strict=True)}


def run_trial(name: str, trial: Path, jobs: int) -> dict:
    contours, keypoints = trial.parent / f"{name}-contours", trial.parent / f"{name}-keypoints"
    t0 = time.perf_counter()
    gaitfit(
        "analyze",
        str(trial),
        "--out",
        str(contours),
        "--motion-model",
        "none",
        "--jobs",
        str(jobs),
        "--force",
    )
    wall = time.perf_counter() - t0
    gaitfit("analyze", str(trial), "--out", str(keypoints), "--observations", "keypoints", "--force")
    fit = json.loads((contours / "fit.json").read_text())
    ec, ek = errors(trial, contours), errors(trial, keypoints)
    joints = [n for n in ec if not n.startswith("pelvis")]
    t = fit["timings_s"]
    images = fit["frames"]["total"] * len(fit["residual_rms_px"])
    truth_lengths = true_lengths(trial)
    return {
        "contours": ec,
        "keypoints": ek,
        "beats_keypoints_on_every_joint": all(ec[n]["rmse"] < ek[n]["rmse"] for n in joints),
        "not_better": [n for n in joints if ec[n]["rmse"] >= ek[n]["rmse"]],
        "frames": {
            "total": fit["frames"]["total"],
            "fitted": fit["frames"]["fitted"],
            "failed": fit["frames"]["failed"],
        },  # fmt: skip
        "residual_rms_px": {c: round(v, 3) for c, v in fit["residual_rms_px"].items() if v is not None},
        "segment_lengths_m": {n: round(v["value"], 4) for n, v in fit["segment_lengths_m"].items()},
        "true_segment_lengths_m": truth_lengths,
        "timings_s": {k: round(v, 2) for k, v in t.items()},
        "wall_s": round(wall, 1),
        "camera_images_per_s": {
            "segmentation_edge_search_fit": round(images / (t["segmentation_s"] + t["fit_s"]), 1),
            "with_shape_fit": round(images / (t["segmentation_s"] + t["shape_s"] + t["fit_s"]), 1),
        },
        "jobs": fit.get("jobs"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path("bench-analyze"))
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--fps", type=float, default=25.0)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=0)
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    trials = {"mean": []}
    c3d = SHARED / "mocap" / "test_small.c3d"
    if c3d.exists():
        trials["c3d"] = ["--motion", str(c3d)]
    out = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count()}, "trials": {}}
    for name, extra in trials.items():
        trial = args.work / name
        if not (trial / "trial.toml").exists():
            gaitfit("synth", str(trial), "--frames", str(args.frames), "--fps", str(args.fps),
                    "--seed", str(args.seed), *extra)  # fmt: skip
        out["trials"][name] = run_trial(name, trial, args.jobs)
    if "c3d" not in trials:
        out["skipped"] = f"c3d trial: {c3d} not found (set GAITFIT_SHARED_DATA)"
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
