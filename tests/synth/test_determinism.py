"""A synthetic trial is the same bytes when synthesised twice, in two processes (videos included).

The analysis tests' verdicts depend on what the analysis sees; a synthetic trial that differed
between runs or machines made them depend on the machine (issue: ``make test`` failing on a fresh
machine). x264 runs single-threaded (its output depends on the thread count, which defaults to the
number of cores) and without its AVX-512 code (``gaitfit.io.video``), and ``--lossless`` trials
hold no codec at all.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

SMALL = ("--frames", "6", "--width", "160", "--height", "120", "--cameras", "2", "--seed", "2")


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _synth(out: Path, extra: tuple[str, ...], cpus: set[int] | None) -> None:
    """``gaitfit synth`` in a process of its own, on the given CPUs only (as on a smaller machine)."""
    proc = subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", "synth", str(out), *SMALL, *extra], capture_output=True,
        text=True, timeout=300, preexec_fn=None if cpus is None else (lambda: os.sched_setaffinity(0, cpus)),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("video", ["h264", "h264 644 wide", "lossless"])
def test_the_same_trial_twice_in_two_processes_is_the_same_bytes(tmp_path, video):
    """The second process runs on one CPU: x264's default thread count would follow it. 644 px
    wide (the UU rig's width) reached x264's AVX-512 code that reads an uninitialised value."""
    sizes = {"lossless": ("--lossless",), "h264 644 wide": ("--width", "644", "--height", "124")}
    extra = sizes.get(video, ())
    cpus = sorted(os.sched_getaffinity(0))
    _synth(tmp_path / "a" / "walk", extra, None)  # the same folder name: trial.toml holds it
    _synth(tmp_path / "b" / "walk", extra, {cpus[0]} if len(cpus) > 1 else None)
    a, b = _files(tmp_path / "a" / "walk"), _files(tmp_path / "b" / "walk")
    assert a.keys() == b.keys()
    videos = [name for name in a if name.startswith("video/")]
    assert len(videos) == (12 if video == "lossless" else 2), videos
    differ = [name for name in a if a[name] != b[name]]
    assert not differ, differ
