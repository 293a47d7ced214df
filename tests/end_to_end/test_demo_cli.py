"""``gaitfit demo``: synth → analyze → report → archive in one command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def gaitfit(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True, timeout=900
    )


def test_demo_runs_the_main_job_and_archives_once(tmp_path):
    from gaitfit.store import Archive

    out = tmp_path / "demo"
    proc = gaitfit("demo", "--out", str(out), "--frames", "40")
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    report = Path(next(ln for ln in lines if ln.startswith("report: ")).split(": ", 1)[1])
    assert report == (out / "results" / "report.html").resolve() and report.stat().st_size > 100_000
    assert any(ln.startswith("gait: cadence ") for ln in lines)
    for name in ("angles.csv", "events.csv", "spatiotemporal.json", "cycles.csv", "trial.c3d", "trial.bvh"):
        assert (out / "results" / name).exists(), name
    with Archive(out / "archive.sqlite", create=False) as archive:
        rows = archive.list()
        assert len(rows) == 1 and rows[0]["subject"] == "demo"
    # the results are not overwritten without --force (a forced re-run gives the same numbers:
    # the synthetic trial is byte-identical, tests/synth/test_determinism.py, and so is the
    # analysis of the same images, test_analyze_cli.py::test_worker_processes_give_the_same_results;
    # the archive then says "already there", tests/end_to_end/test_db_cli.py)
    again = gaitfit("demo", "--out", str(out), "--frames", "40")
    assert again.returncode == 2 and "--force" in again.stderr and "Traceback" not in again.stderr
