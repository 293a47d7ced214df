"""BlazePose → BODY_25: the landmark mapping, the installation check, the quiet native stderr."""

from __future__ import annotations

import subprocess
import sys
import types

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.image import pose_detector
from gaitfit.image.pose_detector import BLAZEPOSE_TO_BODY25, blazepose_to_body25, require_blazepose
from gaitfit.io.keypoints import BODY_25, N_KEYPOINTS


def _landmarks() -> np.ndarray:
    """33 distinct landmarks: x = i/40, y = 0.5 + i/100, visibility = 0.5 + i/100."""
    i = np.arange(33)
    return np.column_stack([i / 40, 0.5 + i / 100, 0.5 + i / 100])


def test_every_landmark_goes_to_its_keypoint_in_pixels() -> None:
    w, h = 640, 480
    kp = blazepose_to_body25(_landmarks(), w, h)
    assert kp.shape == (N_KEYPOINTS, 3)
    for name, i in BLAZEPOSE_TO_BODY25.items():
        # normalised coordinates count from the image's corner, pixels from the first pixel's centre
        expected = [i / 40 * w - 0.5, (0.5 + i / 100) * h - 0.5, 0.5 + i / 100]
        np.testing.assert_allclose(kp[BODY_25[name]], expected)
    # the subject's left is BlazePose's left: left hip 23, right hip 24, left big toe 31
    assert kp[BODY_25["hip_l"], 0] == pytest.approx(23 / 40 * w - 0.5)
    assert kp[BODY_25["toe_r"], 0] == pytest.approx(32 / 40 * w - 0.5)


def test_neck_and_mid_hip_are_midpoints_with_the_lower_confidence() -> None:
    lm = _landmarks()
    kp = blazepose_to_body25(lm, 100, 100)
    for name, (a, b) in (("neck", (11, 12)), ("mid_hip", (23, 24))):
        np.testing.assert_allclose(kp[BODY_25[name], :2], 0.5 * (lm[a, :2] + lm[b, :2]) * 100 - 0.5)
        assert kp[BODY_25[name], 2] == pytest.approx(min(lm[a, 2], lm[b, 2]))


def test_small_toes_and_a_frame_without_person_are_missing() -> None:
    kp = blazepose_to_body25(_landmarks(), 100, 100)
    for name in ("small_toe_l", "small_toe_r"):
        assert np.isnan(kp[BODY_25[name], :2]).all() and kp[BODY_25[name], 2] == 0.0
    none = blazepose_to_body25(np.full((33, 3), np.nan), 100, 100)
    assert np.isnan(none[:, :2]).all() and (none[:, 2] == 0).all()
    with pytest.raises(InputError, match=r"expected shape \(33, 3\)"):
        blazepose_to_body25(np.zeros((25, 3)), 100, 100)


def test_visibility_is_clipped_to_a_confidence() -> None:
    lm = _landmarks()
    lm[25, 2], lm[26, 2] = 1.7, -0.2
    kp = blazepose_to_body25(lm, 100, 100)
    assert kp[BODY_25["knee_l"], 2] == 1.0 and kp[BODY_25["knee_r"], 2] == 0.0


def test_missing_mediapipe_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_module(name: str) -> types.ModuleType:
        raise ImportError(f"No module named {name!r}")

    monkeypatch.setattr(pose_detector.importlib, "import_module", no_module)
    with pytest.raises(InputError, match=r"not installed .*No module named 'mediapipe'.*gaitfit\[detect\]"):
        require_blazepose()


def test_a_mediapipe_without_the_full_model_is_refused(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    fake = types.ModuleType("mediapipe")
    fake.__file__ = str(tmp_path / "__init__.py")
    fake.__version__ = "1.5.0"
    monkeypatch.setattr(pose_detector.importlib, "import_module", lambda name: fake)
    with pytest.raises(InputError, match=r"mediapipe 1\.5\.0: no BlazePose solution"):
        require_blazepose()
    fake.solutions = types.SimpleNamespace(pose=object())
    fake.__version__ = "0.10.30"
    with pytest.raises(InputError, match=r"mediapipe 0\.10\.30: no .*pose_landmark_full\.tflite"):
        require_blazepose()


def test_native_stderr_is_dropped_and_python_stderr_kept() -> None:
    code = (
        "import os, sys\n"
        "from gaitfit.image.pose_detector import python_stderr_only\n"
        "with python_stderr_only():\n"
        "    os.write(2, b'native noise\\n')\n"
        "    print('python line', file=sys.stderr)\n"
        "os.write(2, b'native after\\n')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines() == ["python line", "native after"]
