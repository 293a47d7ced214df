"""The report renders in a real browser: headless Chromium, no console errors, every figure drawn.

Skipped when Chromium is not installed (Debian: ``apt-get install chromium``); CI has it.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from gaitfit.report import LEFT, RIGHT, write_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium not installed (apt-get install chromium); CI runs this test"
)
_spec = importlib.util.spec_from_file_location(
    "report_results", Path(__file__).resolve().parents[1] / "report" / "report_results.py"
)
report_results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(report_results)

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--hide-scrollbars",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000"]  # fmt: skip
# console messages that are about the headless software renderer, not the report
BENIGN = ("willReadFrequently", "GPU stall due to ReadPixels", "software WebGL")


def chromium(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, *FLAGS, *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    results, _ = report_results.results_folder(tmp_path_factory)
    out = tmp_path_factory.mktemp("browser") / "report.html"
    return write_report([results], out)


def console_errors(stderr: str) -> list[str]:
    lines = [ln for ln in stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln]
    return [ln for ln in lines if not any(b in ln for b in BENIGN)]


def test_renders_every_figure_without_console_errors(report):
    proc = chromium("--dump-dom", report.as_uri())
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert console_errors(proc.stderr) == []
    dom = proc.stdout
    figures = re.findall(r'<div class="gaitfit-figure[^"]*" id="([^"]+)"', dom)
    n_spec = report.read_text().count('class="gaitfit-figure"')
    assert len(figures) == n_spec >= 4
    # plotly replaced each empty div by its SVG layers; count the main-svg per figure div
    for fid in figures:
        start = dom.index(f'id="{fid}"')
        nxt = [dom.index(f'id="{f}"') for f in figures if dom.index(f'id="{f}"') > start]
        chunk = dom[start : min(nxt) if nxt else len(dom)]
        assert 'class="main-svg"' in chunk, f"figure {fid} not rendered"
    assert "gl-container" in dom  # the 3D scene has a WebGL canvas


def test_screenshot_is_not_blank_and_shows_both_sides(report, tmp_path):
    import cv2

    shot = tmp_path / "report.png"
    proc = chromium(f"--screenshot={shot}", "--window-size=1400,6000", report.as_uri())
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (6000, 1400)
    non_white = np.any(img < 235, axis=2)
    assert non_white.mean() > 0.05, "page looks blank"
    for colour in (LEFT, RIGHT):
        bgr = np.array([int(colour[i : i + 2], 16) for i in (5, 3, 1)])
        close = np.all(np.abs(img.astype(int) - bgr) < 30, axis=2)
        assert close.sum() > 500, f"no pixels of the trace colour {colour}"
    shutil.copy(shot, Path(report).with_suffix(".png"))  # kept beside the report for a look by eye
