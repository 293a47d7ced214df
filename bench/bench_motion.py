"""Accuracy, uncertainty and speed of the motion model (``gaitfit analyze --motion-model fourier``).

Usage: python bench/bench_motion.py [WORK_DIR] [--skip-treadmill]

Synthesises (unless already there) the issue-5 trials, 4 cameras 640×480, default noise:
``mean`` (mean gait, 25 Hz, 120 frames ≈ 4.4 strides), ``c3d`` (``mocap/test_small.c3d``, 25 Hz,
80 frames), ``mean10`` (mean gait at 10 Hz, 48 frames), ``treadmill`` (``mocap/treadmill_events.c3d``,
50 Hz, 600 frames; its first 300 frames as ``treadmill300``). Each is analysed with the motion
model and frame by frame (``--motion-model none``) from the synthetic keypoints, plus the
keypoint-only fit, and one JSON document is printed: RMSE and bias per DOF (deg, mm) of the three,
whether the motion model is at least as good as the per-frame fit on every DOF, the mean σ̂ per
DOF of both and the coverage of ±3σ̂ (fraction of true errors inside), cadence and phase against
the truth (phase 0 at each right heel strike, linear between; with the model's origin and after
removing a constant), frames, residuals, the stage timings and the peak memory of the analysis.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_analyze import SHARED, errors, gaitfit  # noqa: E402

from gaitfit.body import load_model  # noqa: E402
from gaitfit.io.results import read_angles_csv  # noqa: E402

RUN = """
import json, resource, sys
from gaitfit.pipeline.analyze import AnalyzeOptions, run_analyze
options = AnalyzeOptions(motion_model=sys.argv[3], overlay_frames=0, force=True)
s = run_analyze(sys.argv[1], sys.argv[2], options)
usage = [resource.getrusage(w).ru_maxrss for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
peak = max(usage)
print(json.dumps({"timings_s": s["timings_s"], "peak_rss_mb": peak / 1024}))
"""


def analyze(trial: Path, out: Path, motion: str) -> dict:
    cmd = [sys.executable, "-c", RUN, str(trial), str(out), motion]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def coverage(trial: Path, results: Path) -> dict:
    legs = load_model("legs")
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    r = read_angles_csv(results / "angles.csv", legs)
    out = {}
    for i, d in enumerate(legs.dofs):
        scale = np.degrees(1.0) if d.kind == "rotation" else 1000.0
        e, sd = r["x"][:, i] - truth[:, i], r["sd"][:, i]
        ok = np.isfinite(e) & np.isfinite(sd)
        out[d.name] = {
            "mean_sd": round(float(np.mean(sd[ok]) * scale), 3),
            "coverage_3sd": round(float(np.mean(np.abs(e[ok]) <= 3.0 * sd[ok])), 3),
        }
    return out


def phase_errors(trial: Path, results: Path, fps: float) -> dict:
    legs = load_model("legs")
    phase = read_angles_csv(results / "angles.csv", legs)["phase"]
    with (trial / "ground_truth" / "events.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    hs = np.array([float(r["frame"]) for r in rows if r["side"] == "r" and r["event"] == "heel_strike"])
    fit = json.loads((results / "fit.json").read_text())["motion"]
    stride = float(np.mean(np.diff(hs))) / fps
    frames = np.arange(phase.size)
    inside = (frames >= hs[0]) & (frames <= hs[-1])
    d = phase[inside] - np.interp(frames[inside], hs, np.arange(hs.size))
    d -= np.round(d)
    offset = float(np.median(d))
    return {
        "cadence_truth": round(120.0 / stride, 2),
        "cadence_fit": round(fit["cadence_steps_per_min"], 2),
        "cadence_error_pct": round(100.0 * (fit["cadence_steps_per_min"] * stride / 120.0 - 1.0), 3),
        "phase_max_abs_error_cycles": round(float(np.max(np.abs(d))), 4),
        "phase_origin_offset_cycles": round(offset, 4),
        "phase_max_abs_error_after_offset_cycles": round(float(np.max(np.abs(d - offset))), 4),
        "frames_compared": int(inside.sum()),
        "harmonics": fit["harmonics"],
        "status": fit["status"],
        "rounds": fit["rounds"],
    }


def run(name: str, trial: Path, targets: bool) -> dict:
    res = {}
    for motion in ("fourier", "none"):
        res[motion] = analyze(trial, trial.parent / f"{name}-{motion}", motion)
    out: dict = {"runs": res}
    if "error" in res["fourier"]:
        return out
    kp = trial.parent / f"{name}-keypoints"
    gaitfit("analyze", str(trial), "--out", str(kp), "--observations", "keypoints", "--force")
    seq, per = trial.parent / f"{name}-fourier", trial.parent / f"{name}-none"
    es = errors(trial, seq)
    ek = errors(trial, kp)
    out["fourier"] = es
    out["keypoints"] = {n: v["rmse"] for n, v in ek.items()}
    fps = json.loads((seq / "fit.json").read_text())["fps"]
    if "error" not in res["none"]:
        ep = errors(trial, per)
        out["per_frame"] = ep
        out["not_better_than_per_frame"] = [n for n in es if es[n]["rmse"] > ep[n]["rmse"]]
        out["uncertainty_per_frame"] = coverage(trial, per)
    out["uncertainty_fourier"] = coverage(trial, seq)
    if "uncertainty_per_frame" in out:
        uf, up = out["uncertainty_fourier"], out["uncertainty_per_frame"]
        out["sd_not_smaller_than_per_frame"] = [n for n in es if uf[n]["mean_sd"] >= up[n]["mean_sd"]]
    out["timing"] = phase_errors(trial, seq, fps)
    fit = json.loads((seq / "fit.json").read_text())
    out["frames"] = fit["frames"]["fitted"], fit["frames"]["total"]
    out["residual_rms_px"] = {c: round(v, 3) for c, v in fit["residual_rms_px"].items() if v is not None}
    out["serial_correlation"] = fit["uncertainty"]
    if targets:
        lim = {"hip_flex": 2.0, "knee_flex": 2.0, "ankle_flex": 3.0, "hip_add": 2.5}
        out["over_target"] = {
            n: es[n]["rmse"] for n in es for k, v in lim.items() if n.startswith(k) and es[n]["rmse"] > v
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path("bench-motion"))
    ap.add_argument("--skip-treadmill", action="store_true")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    c3d, tread = SHARED / "mocap" / "test_small.c3d", SHARED / "mocap" / "treadmill_events.c3d"
    trials = {
        "mean": (["--frames", "120", "--fps", "25"], True),
        "mean10": (["--frames", "48", "--fps", "10"], False),
    }
    if c3d.exists():
        trials["c3d"] = (["--frames", "80", "--fps", "25", "--motion", str(c3d)], True)
    if tread.exists() and not args.skip_treadmill:
        trials["treadmill"] = (["--frames", "600", "--fps", "50", "--motion", str(tread)], False)
        trials["treadmill300"] = (["--frames", "300", "--fps", "50", "--motion", str(tread)], False)
    out: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count()}, "trials": {}}
    for name, (extra, targets) in trials.items():
        trial = args.work / name
        if not (trial / "trial.toml").exists():
            gaitfit("synth", str(trial), "--seed", "5", *extra)
        out["trials"][name] = run(name, trial, targets)
        print(json.dumps({name: out["trials"][name]}), file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
