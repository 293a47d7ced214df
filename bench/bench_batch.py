"""Throughput of ``gaitfit batch`` on a LocalCluster of 1 and of 2 workers: trials per minute.

Usage: python bench/bench_batch.py [WORK_DIR] [--trials 4] [--frames 60] [--workers 1 2]

Synthesises (unless already there) ``--trials`` trials ``WORK_DIR/trials/walk<N>`` of ``--frames``
frames of the mean gait, seed N, on the default 4-camera 640×480 rig at the default 50 Hz
(``gaitfit synth WORK_DIR/trials/walk<N> --frames 60 --seed N``). Then, for each K of
``--workers``, runs ``gaitfit batch WORK_DIR/trials --out WORK_DIR/out_w<K> --workers K --force``
as a process of its own — the cluster's start and stop, the resume check and the archive included,
as a user runs it — and checks that it exits 0 and that ``batch.json`` has every trial done.

For each K it prints the wall time of the process, the batch's own seconds (``batch.json``
``seconds``: from the plan to the summary, without the interpreter's start), each trial's seconds
on its worker (``batch.json``), trials per minute of wall time, and the time that is not the
trials' (wall − Σ trial seconds / K: the interpreter, the cluster, the archive). With 1 and 2 in
``--workers``, ``speedup_2_over_1`` is the wall time of K = 1 over that of K = 2 (2 would be
perfect on two free cores), and ``trial_s_mean_2_over_1`` the mean trial seconds of K = 2 over
those of K = 1: how much slower one analysis runs while another shares the machine.

``reference_s`` is the same fixed single-thread workload as in bench_speed.py, run before each K:
this machine's speed drifts, and figures of two runs compare only with it beside them. Progress
goes to stderr; prints one JSON document.
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_speed import REPO, reference_seconds  # noqa: E402


def _gaitfit(*args: str) -> tuple[float, int, str]:
    """``python -m gaitfit.cli ARGS`` as a process: (wall time in s, exit code, stderr's tail)."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-m", "gaitfit.cli", *args], stdout=subprocess.DEVNULL, stderr=err
        )
        wall = time.perf_counter() - t0
        err.seek(0)
        tail = err.read().decode(errors="replace")[-3000:]
    return wall, done.returncode, tail


def synth(trials: Path, n: int, frames: int) -> Path:
    """The trial ``walk<n>``: the mean gait, seed n, default rig; reused when already there."""
    trial = trials / f"walk{n}"
    if (trial / "trial.toml").is_file():
        return trial
    print(f"synth {trial} ({frames} frames, seed {n})", file=sys.stderr)
    wall, code, tail = _gaitfit("synth", str(trial), "--frames", str(frames), "--seed", str(n), "--force")
    if code != 0:
        raise SystemExit(f"gaitfit synth {trial} failed (exit {code}):\n{tail}")
    print(f"  {wall:.1f} s", file=sys.stderr)
    return trial


def batch(trials: Path, out: Path, workers: int, n_trials: int) -> dict:
    """``gaitfit batch TRIALS --out OUT --workers K --force`` as a process; its figures."""
    print(f"batch --workers {workers} -> {out}", file=sys.stderr)
    wall, code, tail = _gaitfit("batch", str(trials), "--out", str(out), "--workers", str(workers), "--force")
    if code != 0:
        raise SystemExit(f"gaitfit batch --workers {workers} exited {code}:\n{tail}")
    doc = json.loads((out / "batch.json").read_text())
    rows = doc["trials"]
    done = [r for r in rows if r["status"] == "done"]
    if len(rows) != n_trials or len(done) != n_trials:
        states = {r["trial"]: (r["status"], r["error"]) for r in rows}
        raise SystemExit(f"batch --workers {workers}: expected {n_trials} trials done, got {states}")
    per_trial = {r["trial"]: round(r["seconds"], 2) for r in rows}
    total = sum(r["seconds"] for r in rows)
    run = {
        "wall_s": round(wall, 2),
        "batch_json_seconds": round(doc["seconds"], 2),
        "cluster": doc["cluster"],
        "trial_s": per_trial,
        "trial_s_mean": round(total / len(rows), 2),
        "trial_s_sum": round(total, 2),
        "trials_per_min": round(60.0 * len(rows) / wall, 2),
        "overhead_s": round(wall - total / workers, 2),
        "attempts": {r["trial"]: r["attempts"] for r in rows if r["attempts"] != 1} or None,
    }
    print(f"  {json.dumps(run)}", file=sys.stderr)
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path("bench-batch"))
    ap.add_argument("--trials", type=int, default=4, help="number of synthetic trials")
    ap.add_argument("--frames", type=int, default=60, help="frames per trial")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="LocalCluster sizes to run")
    args = ap.parse_args()
    if args.trials < 1 or args.frames < 1 or any(k < 1 for k in args.workers):
        ap.error("--trials, --frames and --workers must be at least 1")
    work = args.work.resolve()
    trials = work / "trials"
    trials.mkdir(parents=True, exist_ok=True)
    compileall.compile_dir(REPO / "gaitfit", quiet=1)  # as installed: no process compiles the sources
    for n in range(1, args.trials + 1):
        synth(trials, n, args.frames)
    stray = sorted(
        p.name for p in trials.iterdir()
        if (p / "trial.toml").is_file() and p.name not in {f"walk{n}" for n in range(1, args.trials + 1)}
    )  # fmt: skip
    if stray:  # the batch analyses every trial folder in trials/
        raise SystemExit(f"{trials}: other trials than walk1..walk{args.trials} in it: {stray}")
    doc: dict = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "trials": args.trials,
        "frames": args.frames,
        "cameras": 4,
        "image_size": [640, 480],
        "workers": {},
    }
    for k in args.workers:
        ref = reference_seconds()
        run = batch(trials, work / f"out_w{k}", k, args.trials)
        run["reference_s"] = round(ref, 3)
        doc["workers"][str(k)] = run
    w = doc["workers"]
    if "1" in w and "2" in w:
        doc["speedup_2_over_1"] = round(w["1"]["wall_s"] / w["2"]["wall_s"], 2)
        doc["trial_s_mean_2_over_1"] = round(w["2"]["trial_s_mean"] / w["1"]["trial_s_mean"], 2)
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
