"""``gaitfit detect``: BlazePose keypoints of a trial's videos as OpenPose BODY_25 JSON.

The detector tests need the extra ``gaitfit[detect]`` (``make test`` installs it) and skip with
the reason without it; the refusals run everywhere.
"""

from __future__ import annotations

import importlib.util
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from conftest import copy_trial, gaitfit_cli

from gaitfit.body import load_model
from gaitfit.camera import read_cameras, write_cameras_toml
from gaitfit.io.atomic import atomic_write_bytes
from gaitfit.io.images import png_bytes
from gaitfit.io.keypoints import BODY_25, read_keypoints_dir
from gaitfit.io.results import JOINT_NAMES, read_angles_csv, read_joints_csv
from gaitfit.synth.scene import default_rig

HAVE_DETECTOR = importlib.util.find_spec("mediapipe") is not None
needs_detector = pytest.mark.skipif(
    not HAVE_DETECTOR, reason="the detector is not installed (pip install 'gaitfit[detect]'; make test does)"
)
N_FRAMES = 8
LEGS = ("hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r")
MIRROR = [1, 0, 3, 2, 5, 4]  # LEGS with left and right exchanged


@pytest.fixture(scope="module")
def detected(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small synthetic walk (4 cameras, 640×480) and its detected keypoints/."""
    if not HAVE_DETECTOR:
        pytest.skip("the detector is not installed")
    trial = tmp_path_factory.mktemp("detect") / "walk"
    proc = gaitfit_cli("synth", str(trial), "--frames", str(N_FRAMES), "--seed", "5", "--lossless")
    assert proc.returncode == 0, proc.stderr
    # synth writes its own simulated keypoints: the detector's must replace them
    proc = gaitfit_cli("detect", str(trial), "--force")
    assert proc.returncode == 0, proc.stderr
    assert "a person in cam0 8/8" in proc.stdout
    return trial


@needs_detector
def test_one_body25_file_per_frame_and_camera_with_what_made_them(detected: Path) -> None:
    kp = detected / "keypoints"
    cams = tomllib.loads((detected / "trial.toml").read_text())["trial"]["cameras"]
    assert sorted(p.name for p in kp.iterdir()) == sorted([*cams, "detector.json"])
    for cam in cams:
        assert len(list((kp / cam).glob("*.json"))) == N_FRAMES
    about = json.loads((kp / "detector.json").read_text())
    assert about["mediapipe_version"] == "0.10.21" and about["layout"] == "BODY_25"
    assert {c: s["with_person"] for c, s in about["cameras"].items()} == dict.fromkeys(cams, N_FRAMES)
    assert all(s["leg_confidence_median"] > 0.5 for s in about["cameras"].values())
    assert read_keypoints_dir(kp)[cams[0]].layout == "BODY_25"  # the reader agrees on the layout


@needs_detector
def test_keypoints_lie_on_the_true_joints(detected: Path) -> None:
    """Hips, knees, ankles within a few px of the truth, mostly with the right side labels."""
    cameras = read_cameras(detected / "cameras.toml")
    joints = read_joints_csv(detected / "ground_truth" / "joints.csv")["joints"]
    truth = joints[:, [JOINT_NAMES.index(n) for n in LEGS]]
    for cam, seq in read_keypoints_dir(detected / "keypoints").items():
        true_px = cameras[cam].project(truth)  # (F, 6, 2)
        as_is, mirrored = [], []
        for f in range(N_FRAMES):
            xy = seq.people[f][0][[BODY_25[n] for n in LEGS], :2]
            as_is.append(np.median(np.linalg.norm(xy - true_px[f], axis=-1)))
            mirrored.append(np.median(np.linalg.norm(xy[MIRROR] - true_px[f], axis=-1)))
        best = np.minimum(as_is, mirrored)
        assert np.median(best) < 8.0, (cam, best)
        # a detector (or a mapping) with its sides the wrong way round would be mirrored mostly
        assert np.mean(np.less(as_is, mirrored)) >= 0.5, (cam, as_is, mirrored)


@needs_detector
def test_fit_keypoints_reads_them_and_measures_the_walk(detected: Path, tmp_path: Path) -> None:
    out = tmp_path / "res"
    cameras = str(detected / "cameras.toml")
    proc = gaitfit_cli("fit-keypoints", str(detected / "keypoints"), "--cameras", cameras, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    fit = json.loads((out / "fit.json").read_text())
    assert fit["frames"]["fitted"] == N_FRAMES
    legs = load_model("legs")
    est = read_angles_csv(out / "angles.csv", legs)["x"]
    true = read_angles_csv(detected / "ground_truth" / "angles.csv", legs)["x"]
    for dof in ("knee_flex_l", "knee_flex_r", "hip_flex_l", "hip_flex_r"):
        i = legs.dof_index(dof)
        rmse = np.degrees(np.sqrt(np.mean((est[:, i] - true[:, i]) ** 2)))
        assert rmse < 8.0, (dof, rmse)


@needs_detector
def test_existing_keypoints_stay_without_force(detected: Path) -> None:
    before = {p: p.read_bytes() for p in (detected / "keypoints").rglob("*.json")}
    proc = gaitfit_cli("detect", str(detected))
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last == f"gaitfit: error: {detected / 'keypoints'}: keypoints exist; use --force to overwrite"
    assert {p: p.read_bytes() for p in (detected / "keypoints").rglob("*.json")} == before


def _blank_trial(folder: Path, n_cameras: int = 2, n_frames: int = 3) -> Path:
    """A trial of grey image folders: nobody in view."""
    cams = default_rig(np.c_[np.linspace(-1, 1, 5), np.zeros(5)], n_cameras, width=160, height=120)
    for c in cams:
        (folder / "video" / c.name).mkdir(parents=True)
    write_cameras_toml(folder / "cameras.toml", {c.name: c for c in cams})
    trial = {"trial": {"name": "blank", "fps": 25.0, "cameras": [c.name for c in cams]}}
    (folder / "trial.toml").write_text(tomli_w.dumps(trial))
    for c in cams:
        for f in range(n_frames):
            grey = np.full((120, 160, 3), 128, np.uint8)
            atomic_write_bytes(folder / "video" / c.name / f"{f:06d}.png", png_bytes(grey))
    return folder


@needs_detector
def test_nobody_in_view_fails_and_writes_nothing(tmp_path: Path) -> None:
    trial = _blank_trial(tmp_path / "blank")
    proc = gaitfit_cli("detect", str(trial))
    assert proc.returncode == 1
    assert "no person found in any frame of its cameras (cam0, cam1)" in proc.stderr
    assert not (trial / "keypoints").exists()
    assert [p.name for p in trial.iterdir() if p.name.startswith(".")] == []  # no staging left


def test_without_the_detector_exit_2_before_any_work(walk36: Path, tmp_path: Path) -> None:
    trial = copy_trial(walk36, tmp_path / "walk", keypoints=False)
    shim = tmp_path / "shim" / "mediapipe"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("raise ImportError(\"No module named 'mediapipe'\")\n")
    proc = gaitfit_cli("detect", str(trial), env={"PYTHONPATH": str(shim.parent)})
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("gaitfit: error: the keypoint detector is not installed (No module named 'mediap")
    assert "pip install 'gaitfit[detect]'" in last
    assert not (trial / "keypoints").exists()


def test_a_trial_that_cannot_be_read_is_refused(tmp_path: Path) -> None:
    if not HAVE_DETECTOR:
        pytest.skip("the detector is not installed: its check comes first")
    proc = gaitfit_cli("detect", str(tmp_path / "nowhere"))
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last == f"gaitfit: error: {tmp_path / 'nowhere'}: no such trial folder"
