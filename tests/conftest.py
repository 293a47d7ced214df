"""Shared pytest fixtures: the real-data folder and the synthetic trials several modules use.

A synthetic trial costs seconds to render; the ones below are rendered once per test run and shared
by every module (and every pytest-xdist worker: they are built under a file lock in the run's
common temporary folder). Tests that change a trial copy it first (:func:`copy_trial`).

The trials of the analysis tests are written losslessly (``gaitfit synth --lossless``: PNG image
folders) so that what the analysis sees is the same on every machine and with every build of the
H.264 encoder; ``tests/synth/test_determinism.py`` checks that a trial is byte-identical when
synthesised twice in two processes.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

#: The small walk of the analysis tests: 36 frames (1.4 s, 1.3 strides) at 25 Hz, 4 × 320×240.
WALK36 = ("--frames", "36", "--fps", "25", "--width", "320", "--height", "240", "--seed", "3", "--lossless")


def shared_data_path() -> Path:
    """Where the shared real data is looked for: env GAITFIT_SHARED_DATA or <repo>/../shared/data."""
    env = os.environ.get("GAITFIT_SHARED_DATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Shared real-data folder (:func:`shared_data_path`); skip if absent."""
    path = shared_data_path()
    if not path.is_dir():
        pytest.skip(
            f"shared real data not found at {path} (set GAITFIT_SHARED_DATA to the shared/data folder)"
        )
    return path


def compact_rig() -> list:
    """Four oblique views, f = 600 px, 640×480, 4 m from the walkway (the keypoint-fit tests' rig).

    With it one camera alone exceeds the keypoint fit's condition bound of 10³ (the default rig's
    far side views, f = 800 px at 5 m, stay below it).
    """
    import numpy as np

    from gaitfit.camera import Camera

    return [
        Camera.looking_at(f"cam{i}", np.array(p), np.array([0.0, 0.0, 0.8]), 600.0, 640, 480)
        for i, p in enumerate([(-2.0, -4.0, 1.3), (2.0, -4.0, 1.1), (2.0, 4.0, 1.3), (-2.0, 4.0, 1.1)])
    ]


def gaitfit_cli(
    *args: str, timeout: float = 900, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """``python -m gaitfit.cli ARGS`` as a user runs it, output captured; ``env`` added to the environment."""
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=None if env is None else {**os.environ, **env},
    )


def built_once(tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]) -> Path:
    """The folder ``name`` built by ``build(folder)`` once per test run, shared by all workers."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the workers' base folders share this parent
    folder, done = root / name, root / f"{name}.done"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            build(folder)
            done.touch()
    return folder


def copy_trial(trial: Path, to: Path, *, keypoints: bool = True) -> Path:
    """A copy of a shared trial to change (without ``keypoints/`` unless asked)."""
    ignore = None if keypoints else shutil.ignore_patterns("keypoints")
    shutil.copytree(trial, to, ignore=ignore)
    return to


@pytest.fixture(scope="session")
def walk36(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shared small walk (``WALK36``) with its keypoints; read it, copy it to change it."""

    def build(folder: Path) -> None:
        proc = gaitfit_cli("synth", str(folder), *WALK36)
        assert proc.returncode == 0, proc.stderr

    return built_once(tmp_path_factory, "walk36", build)


#: The longest test files (minutes between them), scheduled first: with pytest-xdist's
#: ``--dist loadfile`` a file runs on one worker, and a long one started last keeps the other idle.
LONG_FIRST = (
    "end_to_end/test_analyze_motion.py",
    "end_to_end/test_calibrate_cli.py",
    "end_to_end/test_calibrate_boards_cli.py",
    "end_to_end/test_analyze_auto.py",
    "report/test_report.py",
    "end_to_end/test_analyze_cli.py",
    "end_to_end/test_demo_cli.py",
    "fit/test_keypoint_fit.py",
    "end_to_end/test_synth_cli.py",
    "synth/test_calibration_synth.py",
    "end_to_end/test_pose2sim_real.py",
    "end_to_end/test_fit_keypoints_cli.py",
)


def pytest_configure(config: pytest.Config) -> None:
    """Ctrl-C works here and in the processes the tests start, however the suite was started.

    A suite started in the background (``make test &``, some CI runners) inherits SIGINT ignored,
    and so does every process it starts: the interrupt tests then interrupt nothing. Python's own
    handler here means SIG_DFL in the children (exec resets a handled signal), where Python
    installs its handler again.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The files of ``LONG_FIRST`` first, in that order; the rest as collected."""
    rank = {name: i for i, name in enumerate(LONG_FIRST)}

    def key(item: pytest.Item) -> int:
        rel = Path(str(item.fspath)).resolve().relative_to(REPO_ROOT / "tests").as_posix()
        return rank.get(rel, len(LONG_FIRST))

    items.sort(key=key)  # stable: the order inside a file is kept
