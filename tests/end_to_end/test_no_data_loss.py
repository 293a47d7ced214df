"""Nothing already written is lost: interrupted, failing and refused runs leave earlier outputs whole.

Each case interrupts a real ``gaitfit`` process with SIGINT half way, or injects a failure half
way in-process, and compares every byte of the folder with what was there before.
"""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import gaitfit_cli

SMALL = ("--frames", "12", "--width", "160", "--height", "120", "--cameras", "2", "--seed", "4")


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _interrupt_when(cmd: list[str], ready, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run ``gaitfit CMD``, send SIGINT once ``ready()`` is true, and wait for the process."""
    proc = subprocess.Popen([sys.executable, "-m", "gaitfit.cli", *cmd], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"ended before the interrupt (exit {proc.returncode}): {err[-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail("never got half way")
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@pytest.fixture(scope="module")
def small_trial(tmp_path_factory) -> Path:
    trial = tmp_path_factory.mktemp("loss") / "walk"
    proc = gaitfit_cli("synth", str(trial), *SMALL)
    assert proc.returncode == 0, proc.stderr
    return trial


# ------------------------------------------------------------------------------------------ synth
def test_an_interrupted_forced_synth_leaves_the_old_trial(small_trial, tmp_path):
    import shutil

    trial = shutil.copytree(small_trial, tmp_path / "walk")
    before = _snapshot(trial)

    def rendering() -> bool:  # the new trial's frames are being written into the staging folder
        return any(p.name.startswith(".gaitfit-new-") and any(p.glob("ground_truth/masks/*/*.png"))
                   for p in trial.iterdir())  # fmt: skip

    run = _interrupt_when(["synth", str(trial), "--force", "--frames", "200", "--width", "160",
                           "--height", "120", "--cameras", "2", "--seed", "9"], rendering)  # fmt: skip
    assert run.returncode == 130, run.stderr[-2000:]  # Ctrl-C
    assert _snapshot(trial) == before
    assert sorted(p.name for p in trial.iterdir()) == sorted(p.name for p in small_trial.iterdir())


def test_a_forced_synth_that_fails_half_way_leaves_the_old_trial(small_trial, tmp_path, monkeypatch):
    import shutil

    import gaitfit.render as render_pkg
    from gaitfit.synth.trial import SynthOptions, synthesize

    trial = shutil.copytree(small_trial, tmp_path / "walk")
    before = _snapshot(trial)
    real, calls = render_pkg.render, {"n": 0}

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 9:
            raise MemoryError("the renderer ran out of memory")
        return real(*args, **kwargs)

    monkeypatch.setattr(render_pkg, "render", failing)
    with pytest.raises(MemoryError):
        synthesize(trial, SynthOptions(frames=8, width=160, height=120, n_cameras=2, seed=9, force=True))
    assert calls["n"] == 9 and _snapshot(trial) == before
    assert not [p for p in trial.iterdir() if p.name.startswith(".gaitfit-")]


# ---------------------------------------------------------------------------------------- analyze
@pytest.fixture(scope="module")
def results(small_trial, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("loss-res") / "res"
    proc = gaitfit_cli("analyze", str(small_trial), "--out", str(out), "--motion-model", "none")
    assert proc.returncode == 0, proc.stderr
    return out


def test_results_say_what_their_sd_leave_out(results):
    """Per-frame fit (no motion model) of two cameras: no camera jackknife, and fit.json says so."""
    fit = json.loads((results / "fit.json").read_text())
    assert fit["warnings"][0] == (
        "σ̂ of the per-frame fit without a camera jackknife (it needs three cameras, this trial has 2): "
        "errors the frames share (a segment length, a shoe lost in one view) are not in them"
    )
    assert "camera_jackknife" not in fit["uncertainty"] and fit["uncertainty"]["model_error_sd"]


@pytest.mark.parametrize("name", ["cameras.toml", "events.csv", "trial.c3d", "report.html", "overlays"])
def test_analyze_refuses_a_folder_holding_any_file_it_would_replace(small_trial, tmp_path, name):
    out = tmp_path / "mine"
    out.mkdir()
    if name == "overlays":
        (out / name).mkdir()
        (out / name / "my_picture.png").write_bytes(b"mine")
    else:
        (out / name).write_text("the user's own file")
    (out / "notes.txt").write_text("unrelated")
    before = _snapshot(out)
    proc = gaitfit_cli("analyze", str(small_trial), "--out", str(out), "--motion-model", "none")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    shown = name + ("/" if name == "overlays" else "")
    assert proc.stderr.strip().splitlines()[-1] == (
        f"gaitfit: error: {out}: results exist ({shown}); use --force to overwrite"
    )
    assert _snapshot(out) == before


def test_a_forced_rerun_replaces_every_overlay_and_keeps_other_files(small_trial, results, tmp_path):
    import shutil

    out = shutil.copytree(results, tmp_path / "res")
    (out / "overlays" / "cam9_000099.png").write_bytes(b"an overlay of an earlier analysis")
    (out / "report.html").write_text("<html>an earlier report</html>")
    (out / "notes.txt").write_text("the user's notes")
    proc = gaitfit_cli("analyze", str(small_trial), "--out", str(out), "--motion-model", "none", "--force",
                       "--no-estimate-shape")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (out / "overlays").iterdir()) == sorted(
        p.name for p in (results / "overlays").iterdir()
    )
    assert not (out / "report.html").exists() and (out / "notes.txt").read_text() == "the user's notes"
    assert not [p for p in out.iterdir() if p.name.startswith(".gaitfit-")]
    assert json.loads((out / "fit.json").read_text())["shape_fit"] is None  # the new analysis


def test_an_interrupted_forced_analysis_leaves_the_old_results(small_trial, results, tmp_path):
    import shutil

    out = shutil.copytree(results, tmp_path / "res")
    before = _snapshot(out)
    log = tmp_path / "analyze.log"

    def fitting() -> bool:  # the segmentation is done and the frames are being fitted
        return log.exists() and "shape fit" in log.read_text()

    cmd = [sys.executable, "-m", "gaitfit.cli", "-v", "analyze", str(small_trial), "--out", str(out),
           "--motion-model", "none", "--force"]  # fmt: skip
    with log.open("w") as fh:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=fh)
        t0 = time.monotonic()
        while not fitting() and proc.poll() is None and time.monotonic() - t0 < 120:
            time.sleep(0.02)
        assert proc.poll() is None, log.read_text()[-2000:]
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
    assert proc.returncode == 130, log.read_text()[-2000:]
    assert _snapshot(out) == before


def test_a_forced_analysis_that_fails_while_writing_leaves_the_old_results(small_trial, results, tmp_path,
                                                                            monkeypatch):  # fmt: skip
    import shutil

    import gaitfit.pipeline.analyze as analyze
    from gaitfit.pipeline.options import AnalyzeOptions

    out = shutil.copytree(results, tmp_path / "res")
    before = _snapshot(out)

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(analyze, "write_exports", full_disk)  # after the outcomes, before fit.json
    with pytest.raises(OSError, match="No space"):
        analyze.run_analyze(small_trial, out, AnalyzeOptions(motion_model="none", force=True, jobs=1))
    assert _snapshot(out) == before
    assert not [p for p in out.iterdir() if p.name.startswith(".gaitfit-")]


# --------------------------------------------------------------------------------------------- db
def test_db_add_refuses_another_programs_database(results, tmp_path):
    other = tmp_path / "clinic.sqlite"
    with sqlite3.connect(other) as con:
        con.execute("CREATE TABLE patients (id INTEGER PRIMARY KEY, name TEXT)")
        con.execute("INSERT INTO patients (name) VALUES ('A. Person')")
    before = other.read_bytes()
    for cmd in (["db", "add", str(results), "--db", str(other)], ["db", "list", "--db", str(other)]):
        proc = gaitfit_cli(*cmd)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.strip().splitlines()[-1] == (
            f"gaitfit: error: {other}: not a gaitfit archive (it holds the tables patients); "
            "give --db a file or database of its own"
        )
    assert other.read_bytes() == before
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    proc = gaitfit_cli("db", "add", str(results), "--db", str(empty))
    assert proc.returncode == 0, proc.stderr
    assert "was an empty file; it is now a gaitfit results archive" in " ".join(proc.stderr.split())


def test_demo_refuses_a_trial_folder_of_its_own_without_force(tmp_path):
    """demo writes OUT/trial and OUT/results; it looked only at OUT/results and replaced the trial."""
    trial = tmp_path / "demo" / "trial"
    trial.mkdir(parents=True)
    (trial / "trial.toml").write_text("[trial]\nname = 'mine'\n")
    before = _snapshot(trial)
    proc = gaitfit_cli("demo", "--out", str(tmp_path / "demo"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last == f"gaitfit: error: {trial}: holds a trial; use --force to overwrite"
    assert _snapshot(trial) == before and not (tmp_path / "demo" / "results").exists()
