"""``gaitfit synth`` driven as a user would, on a small trial (few frames, small images)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from gaitfit.io.video import video_info

REPO = Path(__file__).resolve().parents[2]


def gaitfit(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "walk"
    proc = gaitfit("synth", str(out), "--frames", "8", "--width", "160", "--height", "120", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    assert f"trial: {out.resolve()}" in proc.stdout
    return out


def test_trial_folder_is_complete(trial):
    meta = tomllib.loads((trial / "trial.toml").read_text())
    cams = meta["trial"]["cameras"]
    assert len(cams) == 4 and meta["trial"]["fps"] == 50.0
    for c in cams:
        info = video_info(trial / "video" / f"{c}.mp4")
        assert (info.frames, info.fps, info.width, info.height) == (8, 50.0, 160, 120)
        assert (trial / "background" / f"{c}.png").exists()
        assert len(list((trial / "ground_truth" / "masks" / c).glob("*.png"))) == 8
        assert len(list((trial / "keypoints" / c).glob("*.json"))) == 8
    for f in ("angles.csv", "joints.csv", "events.csv", "spatiotemporal.json"):
        assert (trial / "ground_truth" / f).exists()
    assert (trial / "preview.png").exists() and (trial / "cameras.toml").exists()
    assert set(meta["detector"]) >= {"noise_px", "hip_offset_m", "miss_rate", "swap_rate", "confidence"}
    checker = REPO.parent / "shared" / "tools" / "check_folder.py"
    if checker.exists():
        check = subprocess.run(
            [sys.executable, str(checker), "trial", str(trial)], capture_output=True, text=True
        )
        assert check.returncode == 0, check.stdout + check.stderr


def test_masks_show_the_subject(trial):
    import cv2

    masks = [
        cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        for p in sorted((trial / "ground_truth" / "masks" / "cam0").glob("*.png"))
    ]
    fractions = [float((m > 0).mean()) for m in masks]
    assert all(0.01 < f < 0.5 for f in fractions), fractions


def test_same_seed_same_trial(trial, tmp_path):
    again = tmp_path / "again"
    proc = gaitfit("synth", str(again), "--frames", "8", "--width", "160", "--height", "120", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    for rel in (
        "ground_truth/angles.csv",
        "ground_truth/events.csv",
        "keypoints/cam2/cam2_000000000005_keypoints.json",
        "ground_truth/masks/cam1/000004.png",
    ):
        assert (again / rel).read_bytes() == (trial / rel).read_bytes(), rel


def test_existing_trial_needs_force(trial):
    before = (trial / "trial.toml").read_bytes()
    proc = gaitfit("synth", str(trial), "--frames", "2", "--width", "160", "--height", "120")
    assert proc.returncode == 2 and "--force" in proc.stderr and "Traceback" not in proc.stderr
    assert (trial / "trial.toml").read_bytes() == before


def test_force_leaves_no_stale_cameras_or_frames(tmp_path):
    out = tmp_path / "t"
    small = ("--width", "160", "--height", "120")
    assert gaitfit("synth", str(out), "--frames", "6", *small).returncode == 0
    assert gaitfit("synth", str(out), "--frames", "3", "--cameras", "2", "--force", *small).returncode == 0
    assert sorted(p.name for p in (out / "video").iterdir()) == ["cam0.mp4", "cam1.mp4"]
    assert sorted(p.name for p in (out / "keypoints").iterdir()) == ["cam0", "cam1"]
    assert len(list((out / "ground_truth" / "masks" / "cam0").glob("*.png"))) == 3


def test_a_non_empty_folder_needs_force(tmp_path):
    (tmp_path / "angles.csv").write_text("frame\n")
    proc = gaitfit("synth", str(tmp_path), "--frames", "2", "--width", "160", "--height", "120")
    assert proc.returncode == 2 and "not empty" in proc.stderr


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("--motion", "nowhere.c3d"), "nowhere.c3d"),
        (("--direction", "up"), "--direction"),
        (("--frames", "1"), "--frames"),
    ],
)
def test_bad_input_exit_2(tmp_path, args, fragment):
    proc = gaitfit("synth", str(tmp_path / "t"), "--width", "160", "--height", "120", *args)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and fragment in proc.stderr


def test_rig_that_sees_nothing_of_the_walkway(tmp_path):
    from gaitfit.camera import Camera, write_cameras_toml

    cams = {
        f"c{i}": Camera.looking_at(
            f"c{i}", np.array([30.0 + i, 30.0, 1.0]), np.array([60.0, 60.0, 1.0]), 200, 160, 120
        )
        for i in range(2)
    }
    write_cameras_toml(tmp_path / "rig.toml", cams)
    proc = gaitfit("synth", str(tmp_path / "t"), "--rig", str(tmp_path / "rig.toml"), "--frames", "4")
    assert proc.returncode == 2 and "rig.toml: the cameras see nothing of the walkway" in proc.stderr


def test_default_trial_of_60_frames(tmp_path):
    """The acceptance run: ``gaitfit synth OUT --frames 60 --seed 1`` at the default 4 × 640×480."""
    import time

    out = tmp_path / "walk"
    t0 = time.perf_counter()
    proc = gaitfit("synth", str(out), "--frames", "60", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    assert time.perf_counter() - t0 < 60.0
    from gaitfit.io.video import read_frames

    for cam in tomllib.loads((out / "trial.toml").read_text())["trial"]["cameras"]:
        info = video_info(out / "video" / f"{cam}.mp4")
        assert (info.frames, info.fps, info.width, info.height) == (60, 50.0, 640, 480)
        decoded = list(read_frames(out / "video" / f"{cam}.mp4"))  # decoded, not the header count
        assert len(decoded) == 60 and decoded[0].shape == (480, 640, 3)


def test_mean_gait_options_and_motion_blur(tmp_path):
    import json

    out = tmp_path / "slow"
    args = ["--frames", "150", "--width", "160", "--height", "120", "--speed", "1.0", "--cadence", "100"]
    proc = gaitfit("synth", str(out), *args, "--motion-blur")
    assert proc.returncode == 0, proc.stderr
    st = json.loads((out / "ground_truth" / "spatiotemporal.json").read_text())
    assert st["cadence_steps_per_min"] == pytest.approx(100, rel=0.03)
    assert st["speed_m_s"] == pytest.approx(1.0, rel=0.05)
    assert tomllib.loads((out / "trial.toml").read_text())["synth"]["motion_blur"] is True
