"""``synth --backgrounds``: the walker composited onto a rig's own empty-scene footage."""

from __future__ import annotations

import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import gaitfit_cli

from gaitfit.camera import write_cameras_toml
from gaitfit.errors import InputError
from gaitfit.synth.backgrounds import RealBackgrounds, load_backgrounds
from gaitfit.synth.scene import default_rig

W, H, N_FOOTAGE = 160, 120, 5


def _rig(tmp_path: Path) -> Path:
    path = np.c_[np.linspace(-1.0, 1.0, 11), np.zeros(11)]
    cams = default_rig(path, 2, width=W, height=H)
    write_cameras_toml(tmp_path / "rig.toml", {c.name: c for c in cams})
    return tmp_path / "rig.toml"


def _footage(tmp_path: Path) -> tuple[str, dict[str, np.ndarray]]:
    """cam0: a folder of 5 distinct noisy frames; cam1: one still image."""
    rng = np.random.default_rng(0)
    frames = {"cam0": rng.integers(0, 256, (N_FOOTAGE, H, W, 3), dtype=np.uint8),
              "cam1": rng.integers(0, 256, (1, H, W, 3), dtype=np.uint8)}  # fmt: skip
    (tmp_path / "bg" / "cam0").mkdir(parents=True)
    for k, img in enumerate(frames["cam0"]):
        cv2.imwrite(str(tmp_path / "bg" / "cam0" / f"{k:04d}.png"), img[..., ::-1])
    cv2.imwrite(str(tmp_path / "bg" / "cam1.png"), frames["cam1"][0][..., ::-1])
    (tmp_path / "bg" / "cam1").symlink_to(tmp_path / "bg" / "cam1.png")  # one pattern for both
    return str(tmp_path / "bg" / "{cam}"), frames


def test_footage_runs_forwards_and_backwards_and_a_still_stays():
    stack = np.arange(4)[:, None, None, None] * np.ones((1, 2, 2, 3), np.uint8)
    bg = RealBackgrounds({"a": stack, "b": stack[:1]}, {}, {})
    assert [int(bg.frame("a", f)[0, 0, 0]) for f in range(10)] == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3]
    assert all(int(bg.frame("b", f)[0, 0, 0]) == 0 for f in range(5))


def test_bad_patterns_and_footage_name_the_camera_and_file(tmp_path):
    cams = default_rig(np.c_[np.linspace(-1, 1, 5), np.zeros(5)], 2, width=W, height=H)
    with pytest.raises(InputError, match=r"--backgrounds: 'bg\.avi' has no \{cam\} placeholder"):
        load_backgrounds("bg.avi", cams)
    with pytest.raises(InputError, match=r"only the placeholder \{cam\} is known"):
        load_backgrounds("{cam}/{frame}.png", cams)
    with pytest.raises(InputError, match=rf"{tmp_path}/cam0\.png: no such file or folder \(the backgr"):
        load_backgrounds(str(tmp_path / "{cam}.png"), cams)
    for cam in ("cam0", "cam1"):
        cv2.imwrite(str(tmp_path / f"{cam}.png"), np.zeros((H, W + 2, 3), np.uint8))
    with pytest.raises(InputError, match=rf"cam0\.png: {W + 2}×{H} px, but camera cam0 is {W}×{H} px in the"):
        load_backgrounds(str(tmp_path / "{cam}.png"), cams)


def test_the_walker_is_composited_onto_the_footage(tmp_path):
    rig = _rig(tmp_path)
    pattern, footage = _footage(tmp_path)
    out = tmp_path / "t"
    proc = gaitfit_cli("synth", str(out), "--rig", str(rig), "--backgrounds", pattern, "--frames", "8",
                       "--lossless", "--seed", "1")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    meta = tomllib.loads((out / "trial.toml").read_text())
    assert meta["synth"]["backgrounds"] == {c: pattern.replace("{cam}", c) for c in ("cam0", "cam1")}
    # the trial's background image is the per-pixel median of the footage, as a user would make it
    still = cv2.imread(str(out / "background" / "cam0.png"))[..., ::-1]
    np.testing.assert_array_equal(still, np.median(footage["cam0"], axis=0).round().astype(np.uint8))
    still1 = cv2.imread(str(out / "background" / "cam1.png"))[..., ::-1]
    np.testing.assert_array_equal(still1, footage["cam1"][0])
    for f in range(8):
        k = [0, 1, 2, 3, 4, 3, 2, 1][f]  # forwards and backwards through the 5 frames
        for cam, behind in (("cam0", footage["cam0"][k]), ("cam1", footage["cam1"][0])):
            frame = cv2.imread(str(out / "video" / cam / f"{f:06d}.png"))[..., ::-1]
            walker = cv2.imread(str(out / "ground_truth" / "masks" / cam / f"{f:06d}.png"), 0) > 0
            assert walker.sum() > 50  # the walker is in the picture
            same = np.all(frame == behind, axis=-1)
            # away from the walker and its shadow every pixel is the footage's own, unchanged
            assert same[~walker].mean() > 0.8, (cam, f, same[~walker].mean())
            assert same[walker].mean() < 0.05  # and the walker covers it


def test_backgrounds_need_a_rig(tmp_path):
    proc = gaitfit_cli("synth", str(tmp_path / "t"), "--backgrounds", "x/{cam}.png", "--frames", "4")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == (
        "gaitfit: error: --backgrounds: needs --rig (the footage belongs to a real rig's cameras)"
    )
    assert not (tmp_path / "t").exists()


def test_a_rig_whose_z_points_into_the_floor_is_refused_before_rendering(tmp_path):
    from gaitfit.camera import read_cameras
    from gaitfit.camera.checks import TURN_Z_DOWN_TO_UP, rotate_world

    cams = rotate_world(list(read_cameras(_rig(tmp_path)).values()), TURN_Z_DOWN_TO_UP)
    write_cameras_toml(tmp_path / "down.toml", {c.name: c for c in cams})
    proc = gaitfit_cli("synth", str(tmp_path / "t"), "--rig", str(tmp_path / "down.toml"), "--frames", "4")
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "every camera sits below the floor" in proc.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "t").exists()
