"""A damaged trial folder is one line naming the file and the problem, exit 2, before any work."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest
import tomli_w
from conftest import gaitfit_cli

SMALL = ("--frames", "6", "--width", "160", "--height", "120", "--cameras", "2", "--seed", "2", "--lossless")


@pytest.fixture(scope="module")
def trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bad") / "walk"
    proc = gaitfit_cli("synth", str(out), *SMALL)
    assert proc.returncode == 0, proc.stderr
    return out


def _analyze_refuses(trial: Path, out: Path, expected: str) -> None:
    proc = gaitfit_cli("analyze", str(trial), "--out", str(out), "--motion-model", "none")
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr and lines[-1] == f"gaitfit: error: {expected}", lines[-3:]
    assert "libpng" not in proc.stderr  # the native decoder's own complaint is not passed on
    assert not out.exists()


def _edit_trial_toml(trial: Path, **changes) -> None:
    doc = tomllib.loads((trial / "trial.toml").read_text())
    doc["trial"].update(changes)
    (trial / "trial.toml").write_text(tomli_w.dumps(doc))


def test_a_video_without_a_camera_in_cameras_toml(trial, tmp_path):
    bad = shutil.copytree(trial, tmp_path / "t")
    text = (bad / "cameras.toml").read_text()
    (bad / "cameras.toml").write_text(text[: text.index("[cam1]")])
    _analyze_refuses(bad, tmp_path / "r", f"{bad / 'cameras.toml'}: no camera 'cam1', which has a video in "
                                          f"{bad / 'video'} (the file has cam0)")  # fmt: skip


@pytest.mark.parametrize("damage", ["empty", "garbage", "one byte changed", "wrong size"])
def test_a_bad_background_image(trial, tmp_path, damage):
    bad = shutil.copytree(trial, tmp_path / "t")
    png = bad / "background" / "cam1.png"
    if damage == "empty":
        png.write_bytes(b"")
    elif damage == "garbage":
        png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(200)))
    elif damage == "one byte changed":  # libpng: "IDAT: CRC error" on stderr, before gaitfit's line
        data = bytearray(png.read_bytes())
        data[len(data) // 2] ^= 0xFF
        png.write_bytes(bytes(data))
    else:
        cv2.imwrite(str(png), np.zeros((60, 80, 3), np.uint8))
    why = (
        "80×60 px, but camera cam1 is 160×120 px in cameras.toml"
        if damage == "wrong size"
        else "not a readable image (the empty-scene image of camera cam1)"
    )
    _analyze_refuses(bad, tmp_path / "r", f"{png}: {why}")


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("trial = 5\n", "[trial] must be a table"),
        (
            "[trial]\nfps = 'fast'\ncameras = ['cam0', 'cam1']\n",
            "[trial] fps must be a number > 0, got 'fast'",
        ),  # fmt: skip
    ],
)
def test_a_bad_trial_toml(trial, tmp_path, text, why):
    bad = shutil.copytree(trial, tmp_path / "t")
    (bad / "trial.toml").write_text(text)
    _analyze_refuses(bad, tmp_path / "r", f"{bad / 'trial.toml'}: {why}")


def test_frames_in_trial_toml_that_contradict_the_videos(trial, tmp_path):
    bad = shutil.copytree(trial, tmp_path / "t")
    _edit_trial_toml(bad, frames=99)
    _analyze_refuses(bad, tmp_path / "r", f"{bad / 'trial.toml'}: [trial] frames = 99, but the videos have 6 "
                                          "frames each")  # fmt: skip


@pytest.mark.parametrize("command", ["analyze", "synth", "report"])
def test_an_output_folder_that_cannot_be_created(trial, tmp_path, command):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = blocker / "results"
    args = {
        "analyze": ["analyze", str(trial), "--out", str(out), "--motion-model", "none"],
        "synth": ["synth", str(out), *SMALL],
        "report": ["report", str(trial), "--out", str(out / "report.html")],
    }[command]
    proc = gaitfit_cli(*args)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.strip().splitlines()[-1] == (
        f"gaitfit: error: {out}: cannot create the folder ({blocker} is a file)"
    ), proc.stderr[-2000:]


def _main_in_python(setup: str, argv: list[str]):  # noqa: ANN202
    """``gaitfit.cli.main()`` with ``argv`` in a Python of its own, after the statements ``setup``."""
    import subprocess
    import sys

    code = f"import sys\nimport gaitfit.cli as cli\n{setup}\nsys.argv = {argv!r}\ncli.main()\n"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_an_unforeseen_error_is_one_line_and_v_shows_the_traceback(tmp_path):
    """A bug (here: the renderer raising something no code expects) is not a wall of traceback."""
    for verbose in (False, True):
        argv = ["gaitfit", *(["-v"] if verbose else []), "demo", "--out", str(tmp_path / "demo")]
        setup = (
            "import gaitfit.synth.trial as t\n"
            "def boom(*a, **k):\n    raise RuntimeError('an unforeseen   problem\\n on two lines')\n"
            "t.synthesize = boom"
        )
        proc = _main_in_python(setup, argv)
        assert proc.returncode == 1, proc.stderr
        last = proc.stderr.strip().splitlines()[-1]
        assert last.startswith("gaitfit: internal error: RuntimeError: an unforeseen problem on two lines")
        assert ("Traceback" in proc.stderr) is verbose
        assert last.endswith("(run with -v for the traceback)") is not verbose


def test_ctrl_c_inside_a_compiled_kernel_is_an_interruption(tmp_path):
    """SIGINT while numba boxes a kernel's tuple of arrays surfaces as a SystemError (caused by a
    SystemError of numba's unpickling, caused by the KeyboardInterrupt): exit 130, not an internal error."""
    setup = (
        "import os, signal, threading, time\n"
        "import numpy as np\n"
        "from numba import njit\n"
        "import gaitfit.synth.trial as t\n"
        "@njit(nogil=True)\n"
        "def kernel(a):\n"
        "    b, c = np.empty_like(a), np.empty((a.shape[0], 3))\n"
        "    for i in range(a.shape[0]):\n"
        "        b[i], c[i, 0] = 2.0 * a[i], a[i]\n"
        "    return b, c, a.sum() > 0\n"
        "def busy(*args, **kwargs):\n"
        "    a = np.ones(100)\n"
        "    kernel(a)\n"
        "    threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()\n"
        "    while True:\n"
        "        kernel(a)\n"
        "t.synthesize = busy"
    )
    proc = _main_in_python(setup, ["gaitfit", "demo", "--out", str(tmp_path / "demo")])
    assert proc.returncode == 130, proc.stderr
    assert "internal error" not in proc.stderr


def test_videos_of_another_size_than_calibrated(trial, tmp_path):
    bad = shutil.copytree(trial, tmp_path / "t")
    calib = bad / "cameras.toml"
    doc = tomllib.loads(calib.read_text())
    w, h = doc["cam1"]["width"], doc["cam1"]["height"]
    doc["cam1"]["width"] = w + 4
    calib.write_text(tomli_w.dumps(doc))
    video = next((bad / "video").glob("cam1*"))
    expected = f"{video} (camera cam1): frames are {w}×{h}, {calib} says {w + 4}×{h}"
    _analyze_refuses(bad, tmp_path / "r", expected)


def test_main_ends_without_the_teardown_and_keeps_codes_output_and_exit_handlers(tmp_path):
    """main() ends the process by os._exit after the exit handlers: codes and output unchanged."""
    argv = ["gaitfit", "analyze", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]
    setup = (
        "import atexit, os\n"
        "real_exit = os._exit\n"
        "def fast_exit(code):\n    print(f'; os._exit({code})', flush=True)\n    real_exit(code)\n"
        "os._exit = fast_exit\n"
        "print('buffered', end='')\n"  # a pipe's stdout is block-buffered: flushed before the end
        "atexit.register(lambda: print(' and the exit handler ran', end=''))"
    )
    proc = _main_in_python(setup, argv)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout.splitlines() == ["buffered and the exit handler ran; os._exit(2)"]
    assert proc.stderr.strip().splitlines()[-1].startswith("gaitfit: error: ")


def test_main_waits_for_a_thread_still_running(tmp_path):
    """Where another (non-daemon) thread still runs, main() ends the normal way, which joins it."""
    argv = ["gaitfit", "analyze", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]
    setup = (
        "import threading, time\n"
        "threading.Thread(target=lambda: (time.sleep(2), print('the thread finished'))).start()\n"
        "os_exit = __import__('os')._exit\n"
        "__import__('os')._exit = lambda code: (print('os._exit'), os_exit(code))"
    )
    proc = _main_in_python(setup, argv)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout.splitlines() == ["the thread finished"]
