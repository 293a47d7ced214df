"""``gaitfit batch`` as a user runs it: a folder of trials on a LocalCluster, a re-run, a killed worker.

Every analysis of the small walk costs seconds, so the module runs as few as it can: one batch of
three trials (and a broken one) whose results all the first tests read, its re-run with nothing to
do, and one trial whose worker is killed half way on a cluster of the test's own.

The three trials are copies of the shared walk, each with a slightly different frame rate in its
``trial.toml``: three different trials, so three different results for the archive (which keeps
one entry per distinct result, by the checksum of ``angles.csv`` and ``joints.csv``).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import REPO_ROOT, copy_trial, gaitfit_cli

CHECK_FOLDER = REPO_ROOT.parent / "shared" / "tools" / "check_folder.py"
GOOD = {"walk_a": "24.5", "walk_b": "25.0", "walk_c": "25.5"}  # trial → its fps


def check_results(folder: Path) -> None:
    """The results folder passes the shared contract check (DESIGN §5), where the checker is there."""
    if not CHECK_FOLDER.is_file():  # as the other end-to-end tests: the check needs ../shared
        return
    proc = subprocess.run(
        [sys.executable, str(CHECK_FOLDER), "results", str(folder)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def staging_left(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob(".gaitfit-*"))


def archived(db: Path) -> list[dict[str, Any]]:
    from gaitfit.store import Archive

    with Archive(db, create=False) as archive:
        return archive.list()


def with_fps(trial: Path, fps: str) -> Path:
    toml = trial / "trial.toml"
    text = toml.read_text()
    assert "fps = 25.0\n" in text
    toml.write_text(text.replace("fps = 25.0\n", f"fps = {fps}\n"))
    return trial


# -- a batch of three trials and a broken one, then its re-run ---------------------------------------


@pytest.fixture(scope="module")
def first_run(walk36: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``gaitfit batch TRIALS --out DIR --workers 2`` on three good trials and one without cameras.toml."""
    root = tmp_path_factory.mktemp("batch")
    trials, out = root / "trials", root / "results"
    for name, fps in GOOD.items():
        with_fps(copy_trial(walk36, trials / name, keypoints=False), fps)
    broken = copy_trial(walk36, trials / "walk_broken", keypoints=False)
    (broken / "cameras.toml").unlink()
    proc = gaitfit_cli("batch", str(trials), "--out", str(out), "--workers", "2", timeout=600)
    summary = json.loads((out / "batch.json").read_text()) if (out / "batch.json").is_file() else None
    rows = (
        list(csv.DictReader((out / "batch.csv").read_text().splitlines()))
        if (out / "batch.csv").is_file()
        else None
    )
    fit_mtimes = {
        n: (out / n / "fit.json").stat().st_mtime_ns for n in GOOD if (out / n / "fit.json").exists()
    }
    return {
        "trials": trials, "out": out, "broken": broken, "proc": proc, "summary": summary, "rows": rows,
        "fit_mtimes": fit_mtimes,
    }  # fmt: skip


def test_batch_exits_1_when_a_trial_failed(first_run: dict[str, Any]) -> None:
    proc = first_run["proc"]
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert "Nanny" not in proc.stderr and "Scheduler" not in proc.stderr  # dask's INFO only with -v
    assert "3 analysed, 0 up to date, 1 failed" in proc.stdout
    assert "walk_broken" in proc.stdout


def test_batch_json_lists_done_and_failed_trials(first_run: dict[str, Any]) -> None:
    summary, out, broken = first_run["summary"], first_run["out"], first_run["broken"]
    assert summary is not None, first_run["proc"].stderr
    assert summary["counts"] == {"done": 3, "reported": 0, "skipped": 0, "failed": 1}
    by_name = {row["trial"]: row for row in summary["trials"]}
    assert sorted(by_name) == sorted([*GOOD, "walk_broken"])
    for name in GOOD:
        row = by_name[name]
        assert row["status"] == "done", row
        assert (row["exit_code"], row["attempts"], row["error"]) == (0, 1, None)
        assert Path(row["results"]) == out / name
        assert row["seconds"] > 0
        assert 80 < row["cadence_steps_per_min"] < 140
        assert row["gps_deg"] is not None
    failed = by_name["walk_broken"]
    assert failed["status"] == "failed"
    assert failed["exit_code"] == 2  # a bad input, as gaitfit analyze would exit
    assert "cameras.toml" in failed["error"]
    assert str(broken) in failed["error"]
    assert failed["cadence_steps_per_min"] is None


def test_batch_csv_has_a_row_per_trial(first_run: dict[str, Any]) -> None:
    rows = first_run["rows"]
    assert rows is not None
    assert len(rows) == 4
    assert {r["trial"]: r["status"] for r in rows} == {**dict.fromkeys(GOOD, "done"), "walk_broken": "failed"}
    assert "cameras.toml" in next(r["error"] for r in rows if r["trial"] == "walk_broken")


def test_done_trials_have_complete_results(first_run: dict[str, Any]) -> None:
    out = first_run["out"]
    for name in GOOD:
        check_results(out / name)
        assert staging_left(out / name) == []
    assert not (out / "walk_broken" / "fit.json").exists()


def test_archive_holds_the_three_done_trials(first_run: dict[str, Any]) -> None:
    out = first_run["out"]
    trials = archived(out / "archive.sqlite")
    assert len(trials) == 3, trials
    assert sorted(Path(t["results_path"]) for t in trials) == sorted((out / n).resolve() for n in GOOD)
    assert len({t["content_hash"] for t in trials}) == 3


@pytest.fixture(scope="module")
def second_run(first_run: dict[str, Any]) -> subprocess.CompletedProcess:
    """The same command again, the broken trial removed: nothing left to do."""
    shutil.rmtree(first_run["broken"])
    out = first_run["out"]
    return gaitfit_cli("batch", str(first_run["trials"]), "--out", str(out), "--workers", "2", timeout=300)


def test_rerun_with_nothing_to_do(first_run: dict[str, Any], second_run: subprocess.CompletedProcess) -> None:
    out = first_run["out"]
    assert second_run.returncode == 0, second_run.stdout + second_run.stderr
    assert "nothing to do: all 3 trials up to date" in second_run.stdout
    assert "Traceback" not in second_run.stderr
    # no analysis ran: the results are the first run's
    assert first_run["fit_mtimes"] == {n: (out / n / "fit.json").stat().st_mtime_ns for n in GOOD}
    summary = json.loads((out / "batch.json").read_text())
    assert summary["counts"] == {"done": 0, "reported": 0, "skipped": 3, "failed": 0}
    assert summary["cluster"] == "none"
    assert all(r["status"] == "skipped" and r["attempts"] == 0 for r in summary["trials"])
    assert len(archived(out / "archive.sqlite")) == 3


# -- a worker killed half way ----------------------------------------------------------------------


def test_killed_worker_runs_the_trial_again(walk36: Path, tmp_path: Path) -> None:
    """SIGKILL of the worker analysing a trial: the trial runs once more and its results are complete.

    Just before the kill the test leaves a staging folder in the results folder, as a worker killed
    while writing its results does (the real window is a few milliseconds): the second attempt
    removes it.
    """
    import dask
    from distributed import Client, LocalCluster

    from gaitfit.pipeline.batch import plan_batch, run_batch
    from gaitfit.pipeline.batch_manifest import read_batch_input
    from gaitfit.pipeline.options import AnalyzeOptions

    copy_trial(walk36, tmp_path / "trials" / "walk_k", keypoints=False)
    out = tmp_path / "results"
    plans = plan_batch(read_batch_input(tmp_path / "trials", out), AnalyzeOptions(jobs=1))
    assert [p.work for p in plans] == ["analyze"]

    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},  # its HTTP server: not port 8787
        )  # fmt: skip
    client = Client(cluster)
    try:
        done: dict[str, Any] = {}

        def run() -> None:
            try:
                done["result"] = run_batch(
                    plans, out, scheduler=cluster.scheduler_address, db=str(tmp_path / "archive.sqlite")
                )
            except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
                done["error"] = exc

        thread = threading.Thread(target=run, name="run_batch")
        thread.start()
        deadline = time.monotonic() + 120
        busy: list[str] = []
        while not busy:
            assert thread.is_alive(), done
            assert time.monotonic() < deadline, "the task did not start on a worker"
            busy = [w for w, keys in client.processing().items() if keys]
            time.sleep(0.05)
        time.sleep(2.0)  # the analysis is under way
        (worker,) = busy
        pid = client.run(os.getpid, workers=[worker])[worker]
        assert pid != os.getpid()
        (out / "walk_k" / ".gaitfit-new-killed01").mkdir(parents=True)
        (out / "walk_k" / ".gaitfit-new-killed01" / "angles.csv").write_text("frame\n0\n")
        os.kill(pid, signal.SIGKILL)
        thread.join(timeout=300)
        assert not thread.is_alive(), "run_batch did not return"
    finally:
        client.close()
        cluster.close()
    if "error" in done:
        raise done["error"]

    result = done["result"]
    (outcome,) = result.outcomes
    assert outcome.status == "done", outcome
    assert outcome.attempts == 2
    assert result.exit_code == 0
    check_results(out / "walk_k")
    assert staging_left(out / "walk_k") == []
    row = json.loads((out / "batch.json").read_text())["trials"][0]
    assert (row["status"], row["attempts"]) == ("done", 2)
    assert len(archived(tmp_path / "archive.sqlite")) == 1


# -- bad manifests: exit 2 before any work ---------------------------------------------------------


@pytest.mark.parametrize("problem", ["unknown column", "missing trial folder"])
def test_bad_manifest_exits_2_before_any_work(tmp_path: Path, problem: str) -> None:
    (tmp_path / "walk01").mkdir()
    (tmp_path / "walk01" / "trial.toml").write_text("")
    manifest = tmp_path / "manifest.csv"
    if problem == "unknown column":
        manifest.write_text("trial,subject,speed\nwalk01,S01,1.3\n")
        expected = f"{manifest}: unknown column 'speed' (expected trial, out, subject, session, tags)"
    else:
        manifest.write_text("trial,subject\nwalk01,S01\nwalk02,S01\n")
        expected = f"{manifest}, line 3: trial folder {tmp_path / 'walk02'} not found"
    out = tmp_path / "results"
    proc = gaitfit_cli("batch", str(manifest), "--out", str(out), timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.splitlines() == [f"gaitfit: error: {expected}"]
    assert not out.exists()
