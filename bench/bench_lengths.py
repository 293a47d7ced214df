"""Segment lengths as unknowns of the sequence adjustment: accuracy and uncertainty before/after.

Usage: python bench/bench_lengths.py WORK_DIR VARIANT [VARIANT …]

WORK_DIR holds the synthetic trials ``mean`` (mean gait, 25 Hz, 120 frames) and ``c3d``
(``mocap/test_small.c3d``, 25 Hz, 80 frames), made with ``gaitfit synth --seed 5`` as in
``bench_motion.py`` if missing. A VARIANT is ``fixed`` (lengths of the shape fit held) or a
comma-separated list of lengths the motion model estimates (``thigh,shank``), optionally with
``@REL``, the priors' σ as a fraction of each length (default: the shape fit's σ̂). Prints one JSON
document: RMSE and bias per DOF (deg, mm), mean σ̂ and ±3σ̂ coverage per DOF, the lengths with
their σ̂ and the truth, and the timings.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_analyze import SHARED, errors, gaitfit, true_lengths  # noqa: E402
from bench_motion import coverage  # noqa: E402

RUN = """
import json, sys
from gaitfit.pipeline.analyze import AnalyzeOptions, run_analyze
from gaitfit.pipeline.motion_fit import MotionModelOptions
spec, _, rel = sys.argv[3].partition("@")
names = () if spec == "fixed" else tuple(spec.split(","))
kw = {"estimate_lengths": names} if "estimate_lengths" in MotionModelOptions.__dataclass_fields__ else {}
if rel:
    kw["length_prior_sd_rel"] = float(rel)
motion = MotionModelOptions(**kw)
options = AnalyzeOptions(motion_model="fourier", overlay_frames=0, force=True, motion=motion)
s = run_analyze(sys.argv[1], sys.argv[2], options)
print(json.dumps({"timings_s": s["timings_s"], "segment_lengths_m": s["segment_lengths_m"],
                  "status": s["motion"]["status"], "rounds": s["motion"]["rounds"]}))
"""


def main() -> None:
    work = Path(sys.argv[1])
    variants = sys.argv[2:] or ["fixed"]
    c3d = SHARED / "mocap" / "test_small.c3d"
    trials = {
        "mean": ["--frames", "120", "--fps", "25"],
        "c3d": ["--frames", "80", "--fps", "25", "--motion", str(c3d)],
    }
    out: dict = {}
    for name, extra in trials.items():
        trial = work / name
        if not (trial / "trial.toml").exists():
            gaitfit("synth", str(trial), "--seed", "5", *extra)
        truth = true_lengths(trial)
        for variant in variants:
            res = work / f"{name}-{variant.replace(',', '+').replace('@', '-at-')}"
            t0 = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, "-c", RUN, str(trial), str(res), variant], capture_output=True, text=True
            )
            wall = time.perf_counter() - t0
            if proc.returncode != 0:
                out[f"{name}/{variant}"] = {"error": proc.stderr.strip().splitlines()[-1:]}
                continue
            run = json.loads(proc.stdout.strip().splitlines()[-1])
            e, u = errors(trial, res), coverage(trial, res)
            lengths = {
                nm: {
                    "value_mm": round(v["value"] * 1000, 1),
                    "sd_mm": round(v["sd"] * 1000, 2),
                    "truth_mm": round(truth[nm] * 1000, 1) if nm in truth else None,
                    "estimated_in": v["estimated_in"],
                }
                for nm, v in run["segment_lengths_m"].items()
            }
            out[f"{name}/{variant}"] = {
                "rmse": {d: v["rmse"] for d, v in e.items()},
                "bias": {d: v["bias"] for d, v in e.items()},
                "mean_sd": {d: v["mean_sd"] for d, v in u.items()},
                "coverage_3sd": {d: v["coverage_3sd"] for d, v in u.items()},
                "lengths": lengths,
                "sequence_s": round(run["timings_s"].get("sequence_s", float("nan")), 2),
                "wall_s": round(wall, 1),
                "status": run["status"],
                "rounds": run["rounds"],
            }
            print(json.dumps({f"{name}/{variant}": out[f"{name}/{variant}"]}), file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
