"""No C3D file can crash gaitfit: ezc3d reads in a child process whose death is an InputError."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_c3d_export import FPS, _trial

from gaitfit.errors import InputError
from gaitfit.io.c3d import read_results_c3d, write_results_c3d
from gaitfit.io.c3d_read import load_c3d

# one changed byte of gaitfit's own trial.c3d export that makes ezc3d 1.6 read out of bounds and
# die with SIGSEGV (7 of 400 random single-byte changes did; this is one of them)
CRASH_OFFSET, CRASH_BYTE = 535, 170


@pytest.fixture
def crasher(tmp_path) -> Path:
    joints, angles, events = _trial(np.random.default_rng(0))
    good = write_results_c3d(tmp_path / "good.c3d", fps=FPS, first_frame=0, joints=joints, angles=angles,
                             events=events)  # fmt: skip
    data = bytearray(Path(good).read_bytes())
    data[CRASH_OFFSET] = CRASH_BYTE
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(bytes(data))
    return bad


def test_a_file_that_kills_the_reader_is_an_input_error(crasher):
    # in a process of its own: on the code before this test the reader took its process with it
    code = (
        "import sys\nfrom gaitfit.errors import InputError\nfrom gaitfit.io.c3d import read_results_c3d\n"
        f"try:\n    read_results_c3d({str(crasher)!r})\nexcept InputError as e:\n    print(e); sys.exit(2)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    line = proc.stdout.strip()
    assert line.startswith(f"{crasher}: not a readable c3d file") and line.count("\n") == 0, line


def test_synth_with_such_a_motion_file_is_exit_2_naming_it(crasher, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", "synth", str(tmp_path / "t"), "--motion", str(crasher),
         "--frames", "2", "--width", "160", "--height", "120"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert proc.stderr.strip().splitlines()[-1].startswith(f"gaitfit: error: {crasher}: not a readable c3d")
    assert "Traceback" not in proc.stderr and not (tmp_path / "t").exists()


def test_the_child_reads_what_ezc3d_reads(tmp_path):
    import ezc3d

    joints, angles, events = _trial(np.random.default_rng(2))
    path = write_results_c3d(tmp_path / "t.c3d", fps=FPS, first_frame=3, joints=joints, angles=angles,
                             events=events)  # fmt: skip
    c, direct = load_c3d(path), ezc3d.c3d(str(path))
    np.testing.assert_array_equal(c["data"]["points"], direct["data"]["points"])
    labels = direct["parameters"]["POINT"]["LABELS"]["value"]
    assert c["parameters"]["POINT"]["LABELS"]["value"] == list(labels)
    assert c["header"]["points"]["first_frame"] == direct["header"]["points"]["first_frame"]
    assert read_results_c3d(path)["first_frame"] == 3
    with pytest.raises(InputError, match="no such file"):
        load_c3d(tmp_path / "missing.c3d")
    (tmp_path / "text.c3d").write_text("not a c3d at all")
    with pytest.raises(InputError, match="text.c3d: not a readable c3d file"):
        load_c3d(tmp_path / "text.c3d")


def test_a_file_on_which_the_reader_loops_for_ever_is_an_input_error(tmp_path, monkeypatch):
    """A parameter name's length byte 7 -> 129 (the parameter CORNERS): ezc3d 1.6 never returns."""
    import gaitfit.io.c3d_read as c3d_read

    joints, angles, events = _trial(np.random.default_rng(0))
    good = write_results_c3d(tmp_path / "good.c3d", fps=FPS, first_frame=0, joints=joints, angles=angles,
                             events=events)  # fmt: skip
    data = bytearray(Path(good).read_bytes())
    at = data.index(b"\x07\x03CORNERS")  # name length 7, group 3 (FORCE_PLATFORM), the name
    data[at] = 129
    bad = tmp_path / "loops.c3d"
    bad.write_bytes(bytes(data))
    monkeypatch.setattr(c3d_read, "TIMEOUT_S", 2.0)
    monkeypatch.setattr(c3d_read, "TIMEOUT_S_PER_MB", 0.0)
    with pytest.raises(InputError, match=r"loops\.c3d: not a readable c3d file \(the C3D reader was still"):
        load_c3d(bad)
