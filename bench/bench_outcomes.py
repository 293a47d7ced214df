"""Gait events and spatio-temporal parameters of ``gaitfit analyze`` against the synthetic truth.

Usage: python bench/bench_outcomes.py [WORK_DIR] [--skip-treadmill]

Synthesises (unless already there) 4-camera 640×480 trials at 25 Hz: ``mean`` (mean gait, 120
frames), ``c3d`` (``mocap/test_small.c3d``, 80 frames), ``treadmill`` (``mocap/treadmill_events.c3d``,
150 frames), ``mean_minus_x`` (mean gait walking towards −x, 120 frames); analyses each with the
motion model and frame by frame, and prints one JSON document per trial and analysis: heel-strike
and toe-off errors (frames, mean absolute and signed mean; events matched within 3 frames; the
unmatched ones counted), cadence, speed and stride length (% error), stance % (points), the event
rule used, the θ_t consistency, the Gait Profile Score, and the outcome stage's time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_analyze import SHARED, gaitfit  # noqa: E402
from bench_motion import analyze  # noqa: E402

from gaitfit.gait.events import compare_events  # noqa: E402
from gaitfit.io.results import read_events_csv  # noqa: E402


def compare(trial: Path, results: Path) -> dict:
    truth = read_events_csv(trial / "ground_truth" / "events.csv")
    got = read_events_csv(results / "events.csv")
    c = compare_events(truth, got, tolerance_frames=3.0)
    out: dict = {}
    for kind in ("heel_strike", "toe_off"):
        d = np.array([p[4] for p in c["pairs"] if p[1] == kind])
        out[kind] = {
            "n_truth": sum(e[1] == kind for e in truth),
            "n_matched": int(d.size),
            "mean_abs_frames": round(float(np.mean(np.abs(d))), 3) if d.size else None,
            "mean_frames": round(float(np.mean(d)), 3) if d.size else None,
            "max_abs_frames": round(float(np.max(np.abs(d))), 3) if d.size else None,
        }
    out["unmatched_detected"] = len(c["unmatched_recorded"])
    st = json.loads((results / "spatiotemporal.json").read_text())
    tt = json.loads((trial / "ground_truth" / "spatiotemporal.json").read_text())

    def r(v: float | None, n: int) -> float | None:  # null in the JSON: the events allowed no value
        return None if v is None else round(v, n)

    for k in ("cadence_steps_per_min", "speed_m_s", "stride_length_m"):
        err = 100 * (st[k] / tt[k] - 1) if st[k] is not None and tt[k] else None
        out[k] = {"truth": r(tt[k], 4), "fit": r(st[k], 4), "error_pct": r(err, 3)}
    diff = st["stance_pct"] - tt["stance_pct"] if st["stance_pct"] is not None else None
    out["stance_pct"] = {
        "truth": r(tt["stance_pct"], 2),
        "fit": r(st["stance_pct"], 2),
        "error_points": r(diff, 2),
    }
    out["step_width_m"] = {"truth": r(tt["step_width_m"], 4), "fit": r(st["step_width_m"], 4)}
    out["events_method"] = st.get("events_method")
    out["phase_consistency"] = st.get("events", {}).get("phase_consistency")
    scores = results / "scores.json"
    if scores.exists():
        s = json.loads(scores.read_text())
        out["gps_deg"] = {k: round(v, 2) for k, v in s["gps_deg"].items()}
        out["speed_class"] = s["speed_class"]
    fit = json.loads((results / "fit.json").read_text())
    out["outcomes_s"] = round(fit["timings_s"].get("outcomes", float("nan")), 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path("bench-outcomes"))
    ap.add_argument("--skip-treadmill", action="store_true")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    c3d, tread = SHARED / "mocap" / "test_small.c3d", SHARED / "mocap" / "treadmill_events.c3d"
    trials = {"mean": ["--frames", "120"], "mean_minus_x": ["--frames", "120", "--direction=-x"]}
    if c3d.exists():
        trials["c3d"] = ["--frames", "80", "--motion", str(c3d)]
    if tread.exists() and not args.skip_treadmill:
        trials["treadmill"] = ["--frames", "150", "--motion", str(tread)]
    out: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count()}, "trials": {}}
    for name, extra in trials.items():
        trial = args.work / name
        if not (trial / "trial.toml").exists():
            gaitfit("synth", str(trial), "--seed", "5", "--fps", "25", *extra)
        res = {}
        for motion in ("fourier", "none"):
            folder = args.work / f"{name}-{motion}"
            run = analyze(trial, folder, motion)
            res[motion] = run if "error" in run else compare(trial, folder)
        out["trials"][name] = res
        print(json.dumps({name: res}), file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
