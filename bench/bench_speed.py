"""Throughput of ``gaitfit analyze`` and ``gaitfit fit-keypoints`` (issue 20): camera images per second.

Usage: python bench/bench_speed.py [WORK_DIR] [--trials f100 t100 t300 t600] [--profile] [--top 25]
       [--pose2sim-python PYTHON]

Synthesises (unless already there) the trials in WORK_DIR, all on the default 4-camera 640×480
rig: ``f<N>`` N frames of the mean gait walked over ground at 25 Hz (``gaitfit synth --frames
N``; f100 is the issue's trial), ``t<N>`` N frames of the treadmill recording
``mocap/treadmill_events.c3d`` kept in place (``--treadmill``; 25 Hz up to 300 frames, 50 Hz
beyond), so that the subject stays in the volume at every length and the seconds per frame show
how the cost grows with the length (``s_per_frame_growth``), and t600 gives the peak memory of
a 600-frame analysis. For each it measures, in one run:

- ``decode_s``: reading every frame of every camera in lock-step (``open_trial_streams``), which is
  the floor any analysis of these videos has;
- the default analysis as a user runs it, a process of its own
  (``gaitfit analyze TRIAL --keypoints TRIAL/keypoints``, motion model on): wall time, camera
  images per second, the wall time as a multiple of ``decode_s``, seconds per frame (to show how
  the cost grows with the length), the stages' seconds from ``fit.json`` ``timings_s``, and the
  peak resident memory of its largest process (``wait4``: the command or one of its workers);
- ``gaitfit fit-keypoints`` on the Pose2Sim demo's OpenPose keypoints (4 cameras × 100 frames,
  from ``$GAITFIT_SHARED_DATA/multicam/pose2sim_demo``) as a process, and side by side with
  Pose2Sim's own post-2D chain (person association, triangulation, filtering, OpenSim scaling and
  inverse kinematics, in a project set up from Pose2Sim's demo configuration) where an interpreter
  with Pose2Sim is given (``--pose2sim-python``, ``$GAITFIT_POSE2SIM_PYTHON``) or this one has it
  (skipped with the reason otherwise).

``reference_s`` before each trial (and before the side-by-side turns) is a fixed single-thread
workload (small linear solves in a Python loop, the kind of work the fits do): this machine's
speed drifts by 20–30 % from hour to hour, and the figures of two runs compare only with their
reference times beside them. ``second_core_ratio`` is the same workload in two processes at once
over one alone: about 1 when the second core is free, up to 2 when something else holds it (the
analysis's workers and fit-keypoints' chunks then run on one core).

``--profile`` also runs the first trial's analysis in this process with one job under cProfile and
puts the top of the profile (by cumulative time) into the JSON (``profile``), to see where the time
goes before optimising. Prints one JSON document.

The package is byte-compiled first (``compileall``, as ``pip install`` and ``make install`` do):
an edited source's stale bytecode would otherwise be compiled again by every process where
``PYTHONDONTWRITEBYTECODE`` is set (0.3–0.45 s a run here).
"""

from __future__ import annotations

import argparse
import compileall
import cProfile
import importlib.util
import io
import json
import os
import platform
import pstats
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("GAITFIT_SHARED_DATA", REPO.parent / "shared" / "data"))


def _tree_pss_mb(root: int) -> float | None:
    """The proportional set size (MB) of ``root`` and all its descendants, None where unreadable.

    PSS shares the pages a forked worker still has in common with its parent between them, so
    the sum over the tree is the memory the analysis occupies (the RSS of the processes would
    count those pages once per process).
    """
    parent: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parent[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, todo = set(), [root]
    while todo:
        pid = todo.pop()
        tree.add(pid)
        todo += [c for c, p in parent.items() if p == pid and c not in tree]
    total = 0.0
    for pid in tree:
        try:
            rollup = Path(f"/proc/{pid}/smaps_rollup").read_text()
        except OSError:
            continue
        pss = [float(line.split()[1]) for line in rollup.splitlines() if line.startswith("Pss:")]
        total += pss[0] if pss else 0.0
    return total / 1024.0 if total else None


class _PeakSampler(threading.Thread):
    """Samples :func:`_tree_pss_mb` of a process every 0.2 s until stopped; keeps the largest."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid, self.peak, self.done = pid, None, threading.Event()

    def run(self) -> None:
        while not self.done.wait(0.2):
            mb = _tree_pss_mb(self.pid) if Path("/proc/self/smaps_rollup").is_file() else None
            if mb is not None:
                self.peak = mb if self.peak is None else max(self.peak, mb)


def _run(*args: str) -> tuple[float, float, float | None]:
    """``python -m gaitfit.cli ARGS`` as a process: wall time (s), peak memory (MB) two ways.

    The largest process's own peak RSS (``wait4``: the command or one of its worker processes,
    not every child this bench ever ran), and the peak of the whole process tree's PSS sampled
    every 0.2 s (None where /proc has no smaps_rollup). Exits on failure.
    """
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "gaitfit.cli", *args], stdout=subprocess.DEVNULL, stderr=err
        )
        sampler = _PeakSampler(proc.pid)
        sampler.start()
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        sampler.done.set()
        sampler.join()
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            tail = err.read().decode(errors="replace")[-2000:]
            raise SystemExit(f"gaitfit {' '.join(args)} failed:\n{tail}")
    return wall, usage.ru_maxrss / 1024.0, sampler.peak


TREADMILL = SHARED / "mocap" / "treadmill_events.c3d"  # 12 s at 100 Hz: 301 frames at 25 Hz


def synth(work: Path, name: str) -> Path:
    """The trial ``name``: ``f<N>`` the mean gait walked over ground, ``t<N>`` the treadmill recording.

    Both 4 cameras, 640×480; f<N> at 25 Hz, t<N> at 25 Hz up to 300 frames and at 50 Hz beyond
    (the recording is 12 s long). The treadmill keeps the subject in the volume at every length.
    """
    kind, frames = name[0], int(name[1:])
    trial = work / name
    if (trial / "trial.toml").is_file():
        return trial
    if kind == "f":
        _run("synth", str(trial), "--frames", str(frames), "--fps", "25", "--force")
    elif kind == "t":
        if not TREADMILL.is_file():
            raise SystemExit(f"{TREADMILL} not found (GAITFIT_SHARED_DATA)")
        fps = "25" if frames <= 300 else "50"
        _run(
            "synth", str(trial), "--motion", str(TREADMILL), "--treadmill", "--frames", str(frames),
            "--fps", fps, "--force",
        )  # fmt: skip
    else:
        raise SystemExit(f"trial {name!r}: expected f<N> (mean gait) or t<N> (treadmill)")
    return trial


def decode_seconds(trial: Path) -> float:
    """Every frame of every camera read in lock-step, as the analysis reads them."""
    from gaitfit.camera import read_cameras
    from gaitfit.image import open_trial_streams

    cameras = read_cameras(trial / "cameras.toml")
    sizes = {n: (c.width, c.height) for n, c in cameras.items()}
    t0 = time.perf_counter()
    streams = open_trial_streams(trial, sizes=sizes)
    for _ in streams.frames():
        pass
    return time.perf_counter() - t0


def analyze(trial: Path, out: Path) -> dict:
    wall, peak_mb, tree_mb = _run(
        "analyze", str(trial), "--keypoints", str(trial / "keypoints"), "--out", str(out), "--force"
    )
    fit = json.loads((out / "fit.json").read_text())
    n_frames, n_cams = fit["frames"]["total"], len(fit["residual_rms_px"])
    return {
        "frames": n_frames,
        "cameras": n_cams,
        "wall_s": round(wall, 2),
        "images_per_s": round(n_frames * n_cams / wall, 2),
        "s_per_frame": round(wall / n_frames, 4),
        "stages_s": {k: round(v, 2) for k, v in fit["timings_s"].items()},
        "jobs": fit["jobs"],
        "peak_rss_mb_largest_process": round(peak_mb, 1),
        "peak_pss_mb_all_processes": None if tree_mb is None else round(tree_mb, 1),
    }


def profile(trial: Path, out: Path, top: int) -> dict:
    """The analysis in this process with one job under cProfile: the top functions."""
    from gaitfit.pipeline.analyze import AnalyzeOptions, run_analyze

    options = AnalyzeOptions(keypoints_dir=trial / "keypoints", jobs=1, force=True)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.runcall(run_analyze, trial, out, options)
    wall = time.perf_counter() - t0
    stats = pstats.Stats(prof, stream=io.StringIO())
    rows = []
    for (file, line, name), (_, ncalls, tottime, cumtime, _) in stats.stats.items():
        rows.append((cumtime, tottime, ncalls, f"{Path(file).name}:{line}:{name}"))
    rows.sort(reverse=True)
    by_total = sorted(rows, key=lambda r: -r[1])[:top]
    fmt = lambda r: {"function": r[3], "cumulative_s": round(r[0], 2), "own_s": round(r[1], 2), "calls": r[2]}  # noqa: E731
    return {
        "wall_s_one_job_profiled": round(wall, 1),
        "by_cumulative": [fmt(r) for r in rows[:top]],
        "by_own_time": [fmt(r) for r in by_total],
    }


_POSE2SIM_CHAIN = (
    "# Pose2Sim's post-2D chain in this folder, as one process (written by bench_speed.py)\n"
    "from Pose2Sim import Pose2Sim\n"
    "for step in ('personAssociation', 'triangulation', 'filtering', 'kinematics'):\n"
    "    getattr(Pose2Sim, step)()\n"
)


def _pose2sim_python(given: str | None) -> str | None:
    """An interpreter with Pose2Sim: ``given`` (``--pose2sim-python``), else this one if it has it."""
    if given:
        return os.path.abspath(given)  # the chain runs in the project folder
    return sys.executable if importlib.util.find_spec("Pose2Sim") is not None else None


def _pose2sim_project(python: str, demo: Path, project: Path) -> None:
    """A Pose2Sim project of the demo's OpenPose keypoints: its own demo's Config.toml, patched.

    60 Hz and all 100 frames, the BODY_25B layout of these keypoints, no figures, no C3D, no
    marker augmentation (an LSTM the post-2D chain of the issue did not run); its calibration in
    Pose2Sim's TOML.
    """
    import re
    import shutil

    pkg = subprocess.run(
        [python, "-c", "import Pose2Sim, os; print(os.path.dirname(Pose2Sim.__file__))"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    shutil.rmtree(project, ignore_errors=True)
    (project / "calibration").mkdir(parents=True)
    shutil.copy(demo / "repo_a948c20" / "Calib_qualisys.toml", project / "calibration")
    shutil.copytree(demo / "repo_a948c20" / "S00_P00_T01_BalancingTrial" / "pose", project / "pose")
    config = (Path(pkg) / "Demo_SinglePerson" / "Config.toml").read_text()
    for key, value in (
        ("frame_rate", "60"), ("frame_range", "'all'"), ("pose_model", "'BODY_25B'"),
        ("use_augmentation", "false"), ("display_figures", "false"), ("save_filt_plots", "false"),
        ("save_sync_plots", "false"), ("make_c3d", "false"),
    ):  # fmt: skip
        config, n = re.subn(rf"(?m)^{key}\s*=\s*[^#\n]*", f"{key} = {value} ", config)
        if not n:
            raise SystemExit(f"Pose2Sim's demo Config.toml has no {key!r}: another Pose2Sim version?")
    (project / "Config.toml").write_text(config)
    (project / "run_chain.py").write_text(_POSE2SIM_CHAIN)


def _pose2sim_seconds(python: str, project: Path) -> float:
    """Wall time of Pose2Sim's post-2D chain as a process, from a project without its outputs."""
    import shutil

    for out in ("pose-associated", "pose-3d", "kinematics"):
        shutil.rmtree(project / out, ignore_errors=True)
    t0 = time.perf_counter()
    done = subprocess.run([python, "run_chain.py"], cwd=project, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"Pose2Sim's chain failed: {done.stderr.strip().splitlines()[-1:]}")
    return wall


def pose2sim_fit_keypoints(work: Path, pose2sim_python: str | None = None, turns: int = 3) -> dict:
    """fit-keypoints on the Pose2Sim demo as a process, and side by side with Pose2Sim's chain.

    Pose2Sim (with OpenSim) is best installed in an interpreter of its own (``pip install
    pose2sim opensim``: it brings the GUI build of OpenCV); ``pose2sim_python`` names it. The two
    commands run in turn ``turns`` times; the ratio is of the medians.
    """
    root = SHARED / "multicam" / "pose2sim_demo"
    if not root.is_dir():
        return {"skipped": f"{root} not found"}
    from gaitfit.pipeline.make_trial import make_trial

    trial = work / "pose2sim_trial"
    if not (trial / "cameras.toml").is_file():
        make_trial(
            trial, str(root / "videos" / "{cam}.mp4"), root / "calibration" / "Calib.qca.txt", force=True
        )
    pose = root / "repo_a948c20" / "S00_P00_T01_BalancingTrial" / "pose"
    out = work / "pose2sim_fit"
    cams = str(trial / "cameras.toml")  # the demo films at 60 Hz; its pose/ folder has no trial.toml
    args = ("fit-keypoints", str(pose), "--cameras", cams, "--fps", "60", "--out", str(out), "--force")
    wall, _, _ = _run(*args)
    fit = json.loads((out / "fit.json").read_text())
    doc: dict = {
        "frames": fit["frames"]["total"],
        "cameras": len(fit["residual_rms_px"]),
        "wall_s_process": round(wall, 2),
        "stages_s": {k: round(v, 2) for k, v in fit["timings_s"].items()},
    }
    python = _pose2sim_python(pose2sim_python)
    if python is None:
        doc["pose2sim"] = {
            "skipped": "Pose2Sim is not installed (pip install pose2sim opensim; --pose2sim-python) "
            "— no side-by-side run"
        }
        return doc
    project = work / "pose2sim_project"
    _pose2sim_project(python, root, project)
    ref = reference_seconds()
    doc["reference_s"], doc["second_core_ratio"] = round(ref, 3), round(second_core_ratio(ref), 2)
    ours, theirs = [], []
    for _ in range(turns):
        theirs.append(_pose2sim_seconds(python, project))
        ours.append(_run(*args)[0])
    version = subprocess.run(
        [python, "-c", "import importlib.metadata as m; print(m.version('pose2sim'), m.version('opensim'))"],
        capture_output=True, text=True,
    ).stdout.split()  # fmt: skip
    doc["pose2sim"] = {
        "versions": {"pose2sim": version[0], "opensim": version[1]} if len(version) == 2 else None,
        "chain": "personAssociation, triangulation, filtering (Butterworth), kinematics (scaling, IK)",
        "wall_s_process": [round(t, 2) for t in theirs],
        "fit_keypoints_wall_s_process": [round(t, 2) for t in ours],
        "speed_up_of_medians": round(float(statistics.median(theirs) / statistics.median(ours)), 1),
    }
    return doc


def _workload() -> float:
    """Seconds of a fixed single-thread workload: 20 000 solves of a 12 × 12 system."""
    import numpy as np

    rng = np.random.default_rng(0)
    A = rng.normal(size=(12, 12))
    A = A @ A.T + 12.0 * np.eye(12)
    b = rng.normal(size=12)
    t = time.perf_counter()
    for _ in range(20_000):
        np.linalg.solve(A, b)
    return time.perf_counter() - t


def reference_seconds() -> float:
    """The fastest of three runs of the fixed single-thread workload."""
    return min(_workload() for _ in range(3))


def second_core_ratio(reference: float) -> float:
    """The workload in two processes at once (the fastest of three) over ``reference`` alone.

    About 1 when the second core is free, up to 2 when something else holds it: a parallel
    figure (the analysis's workers, fit-keypoints' chunks) measured beside a ratio near 2 had one core.
    """
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        pid = os.fork()
        if pid == 0:  # the child: the same workload, then out without cleaning up the parent's state
            _workload()
            os._exit(0)
        _workload()
        os.waitpid(pid, 0)
        best = min(best, time.perf_counter() - t)
    return best / reference


def growth(trials: dict) -> dict:
    """Seconds per frame of each treadmill trial over the shortest one's (1 = no growth with length)."""
    tread = sorted((int(k[1:]), v["s_per_frame"]) for k, v in trials.items() if k.startswith("t"))
    if len(tread) < 2:
        return {}
    n0, s0 = tread[0]
    return {f"t{n}_over_t{n0}": round(s / s0, 3) for n, s in tread[1:]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path("bench-speed"))
    ap.add_argument(
        "--trials", nargs="+", default=["f100", "t100", "t300", "t600"],
        help="f<N>: mean gait over ground (the issue's trial); t<N>: the treadmill recording",
    )  # fmt: skip
    ap.add_argument("--profile", action="store_true", help="also profile the first trial's analysis")
    ap.add_argument("--top", type=int, default=25, help="functions listed from the profile")
    ap.add_argument(
        "--pose2sim-python", default=os.environ.get("GAITFIT_POSE2SIM_PYTHON"),
        help="an interpreter with Pose2Sim and OpenSim for the side-by-side run ($GAITFIT_POSE2SIM_PYTHON)",
    )  # fmt: skip
    args = ap.parse_args()
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    compileall.compile_dir(REPO / "gaitfit", quiet=1)  # as installed: no process compiles the sources
    doc: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count()}, "trials": {}}
    for name in args.trials:
        trial = synth(work, name)
        ref = reference_seconds()
        second = second_core_ratio(ref)
        dec = decode_seconds(trial)
        run = analyze(trial, work / f"{name}_results")
        run.update(decode_s=round(dec, 3), times_decode=round(run["wall_s"] / dec, 1))
        run["reference_s"] = round(ref, 3)
        run["second_core_ratio"] = round(second, 2)
        doc["trials"][name] = run
        print(json.dumps({name: run}), file=sys.stderr)
    doc["s_per_frame_growth"] = growth(doc["trials"])
    doc["fit_keypoints_pose2sim_demo"] = pose2sim_fit_keypoints(work, args.pose2sim_python)
    if args.profile:
        first = synth(work, args.trials[0])
        doc["profile"] = profile(first, work / f"{args.trials[0]}_profiled", args.top)
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
