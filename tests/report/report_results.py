"""A small analysed trial for the report tests (shared by tests/report and tests/end_to_end).

``results_folder(tmp_path_factory)`` synthesises a 75-frame 320×240 trial (3 s: two strides per
side) and analyses it with ``gaitfit analyze``, which writes every file the report shows. It is
built once per test run (``conftest.built_once``), so both test modules share it.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import built_once

from gaitfit.gait.normative import load_normative

OPTIONAL = ("events.csv", "spatiotemporal.json", "cycles.csv", "scores.json", "cameras.toml")


def gaitfit(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True, timeout=600
    )


def read_table(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def numeric_columns(path: Path) -> dict[str, np.ndarray]:
    header, body = read_table(path)
    out = {}
    for j, h in enumerate(header):
        try:
            out[h] = np.array([float(r[j]) if r[j] != "" else np.nan for r in body])
        except ValueError:
            out[h] = np.array([r[j] for r in body], dtype=object)
    return out


def results_folder(tmp_path_factory) -> tuple[Path, Path]:
    """(results folder, trial folder) of the shared analysed trial; built on first use."""

    def build(root: Path) -> None:
        root.mkdir()
        proc = gaitfit("synth", str(root / "walk"), "--frames", "75", "--fps", "25", "--width", "320",
                       "--height", "240", "--seed", "3", "--lossless")  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        proc = gaitfit("analyze", str(root / "walk"), "--out", str(root / "results"))
        assert proc.returncode == 0, proc.stderr
        # scores.json needs the normative file, which lives in the shared data (absent: no scores)
        expected = [n for n in OPTIONAL if n != "scores.json" or load_normative() is not None]
        missing = [name for name in expected if not (root / "results" / name).exists()]
        assert not missing, f"the analysis did not write {missing}"

    root = built_once(tmp_path_factory, "report-trial", build)
    return root / "results", root / "walk"
