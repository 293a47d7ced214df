"""``gaitfit trial``: a trial folder from a lab's videos and calibration, the world turned z-up."""

from __future__ import annotations

import tomllib
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
from conftest import REPO_ROOT, gaitfit_cli

from gaitfit.camera import read_cameras, write_cameras_toml
from gaitfit.camera.checks import rotate_world
from gaitfit.errors import InputError
from gaitfit.image import open_trial_streams
from gaitfit.image.camera_stream import open_stream
from gaitfit.pipeline.make_trial import UP_TURNS, choose_world_up
from gaitfit.synth.scene import default_rig

W, H, N = 160, 120, 12
NAMES = ("cam0", "cam1", "cam2")


def _rig() -> list:
    return default_rig(np.c_[np.linspace(-1.0, 1.0, 11), np.zeros(11)], len(NAMES), width=W, height=H)


def _frames(seed: int, n: int = N) -> np.ndarray:
    """Smooth frames (an MPEG-4 encoder keeps them recognisable), different per frame."""
    yy, xx = np.mgrid[0:H, 0:W]
    out = np.empty((n, H, W, 3), np.uint8)
    for f in range(n):
        out[f, ..., 0] = (xx * 1.5 + 10 * f + seed * 40) % 256
        out[f, ..., 1] = (yy * 2 + 5 * f) % 256
        out[f, ..., 2] = 128
    return out


def _write_avi(path: Path, frames: np.ndarray, fps: int = 25) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as out:
        s = out.add_stream("mpeg4", rate=fps)
        s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
        for img in frames:
            for packet in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(packet)
        for packet in s.encode():
            out.mux(packet)


def _lab(tmp_path: Path, turn: str = "-z", n: dict | None = None, size: dict | None = None) -> tuple:
    """A lab's files: rig/<cam>/video.avi, rig/<cam>/empty.png, a calibration whose world is turned.

    ``turn`` is the axis that will point up in the file: the z-up rig turned by UP_TURNS[turn]ᵀ.
    """
    cams = rotate_world(_rig(), UP_TURNS[turn].T)
    write_cameras_toml(tmp_path / "calib.toml", {c.name: c for c in cams})
    for k, c in enumerate(NAMES):
        w, h = (size or {}).get(c, (W, H))
        frames = _frames(k, (n or {}).get(c, N))
        if (w, h) != (W, H):
            frames = np.stack([cv2.resize(f, (w, h)) for f in frames])
        _write_avi(tmp_path / "rig" / c / "video.avi", frames)
        cv2.imwrite(str(tmp_path / "rig" / c / "empty.png"), _frames(k + 7, 1)[0][..., ::-1])
    return tmp_path / "calib.toml", str(tmp_path / "rig" / "{cam}" / "video.avi")


def test_avi_videos_and_a_z_down_calibration_become_a_z_up_trial(tmp_path: Path) -> None:
    calib, videos = _lab(tmp_path, "-z")
    out = tmp_path / "trial"
    bg = str(tmp_path / "rig" / "{cam}" / "empty.png")
    proc = gaitfit_cli("trial", str(out), "--videos", videos, "--calibration", str(calib),
                       "--backgrounds", bg, "--subject-height", "1.7", "--name", "walk 1")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "the calibration's -z axis is up now" in proc.stdout
    meta = tomllib.loads((out / "trial.toml").read_text())
    assert meta["trial"] == {"name": "walk 1", "fps": 25.0, "cameras": list(NAMES), "frames": N,
                             "subject_height_m": 1.7}  # fmt: skip
    assert meta["source"]["world_up"] == "-z" and meta["source"]["world_turn"] == "180° about x"
    # the cameras as they were before the file's turn, to 1e-9 m
    got = read_cameras(out / "cameras.toml")
    for cam in _rig():
        np.testing.assert_allclose(got[cam.name].position, cam.position, atol=1e-9)
        p = np.array([[0.3, 0.1, 0.9]])
        np.testing.assert_allclose(got[cam.name].project(p), cam.project(p), atol=1e-6)
    # remuxed without re-encoding: the trial's frames are the source's, bit for bit
    synced = open_trial_streams(out)
    assert synced.n_frames == N and synced.fps == 25.0
    for c in NAMES:
        assert meta["source"]["video_storage"][c] == "remuxed"
        src = np.stack(list(open_stream(c, tmp_path / "rig" / c / "video.avi").iter_frames()))
        np.testing.assert_array_equal(np.stack(list(synced.streams[c].iter_frames())), src)
        png = cv2.imread(str(out / "background" / f"{c}.png"))[..., ::-1]
        np.testing.assert_array_equal(png, _frames(NAMES.index(c) + 7, 1)[0])
    if (REPO_ROOT.parent / "shared" / "tools" / "check_folder.py").exists():
        import subprocess
        import sys

        tool = REPO_ROOT.parent / "shared" / "tools" / "check_folder.py"
        check = subprocess.run([sys.executable, str(tool), "trial", str(out)], capture_output=True, text=True)
        assert check.returncode == 0, check.stdout + check.stderr


@pytest.mark.parametrize("turn", ["+y", "-y", "+z"])
def test_the_up_axis_is_found(turn: str) -> None:
    cams = rotate_world(_rig(), UP_TURNS[turn].T)
    assert choose_world_up(cams, "auto", "calib") == turn
    assert choose_world_up(cams, turn, "calib") == turn
    wrong = "-z" if turn != "-z" else "+z"
    with pytest.raises(InputError, match=rf"calib: with --up {wrong}: .*cam"):
        choose_world_up(cams, wrong, "calib")


def test_an_undecidable_world_frame_names_the_cameras() -> None:
    cams = _rig()
    cams[1] = cams[1].replace(position=cams[1].position * np.array([1.0, 1.0, -1.0]))  # one under the floor
    with pytest.raises(InputError, match=r"calib: cannot tell which way is up .*cam1 at \[.*\] m.*give --up"):
        choose_world_up(cams, "auto", "calib")
    with pytest.raises(InputError, match="--up: expected auto, "):
        choose_world_up(cams, "up", "calib")


def _refused(tmp_path: Path, *args: str) -> str:
    out = tmp_path / "trial"
    proc = gaitfit_cli("trial", str(out), *args)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert not out.exists() or not any(out.iterdir())  # nothing written
    return proc.stderr.strip().splitlines()[-1]


def test_refusals_name_the_file_and_the_problem(tmp_path: Path) -> None:
    calib, videos = _lab(tmp_path, "+z", n={"cam2": N - 1}, size={"cam1": (W + 20, H)})
    c = ("--calibration", str(calib))
    assert _refused(tmp_path, "--videos", str(tmp_path / "rig" / "video.avi"), *c).endswith(
        "has no {cam} placeholder (e.g. 'rig/{cam}/video.avi')"
    )
    missing = str(tmp_path / "rig" / "{cam}" / "none.avi")
    line = _refused(tmp_path, "--videos", missing, *c)
    assert f"no video for camera cam0 ({tmp_path}/rig/cam0/none.avi)" in line
    (tmp_path / "rig" / "cam9").mkdir()
    clip = (tmp_path / "rig" / "cam0" / "video.avi").read_bytes()
    (tmp_path / "rig" / "cam9" / "video.avi").write_bytes(clip)
    assert "cam9 has a video but no camera in" in _refused(tmp_path, "--videos", videos, *c)
    (tmp_path / "rig" / "cam9" / "video.avi").unlink()
    line = _refused(tmp_path, "--videos", videos, *c)
    assert line.endswith(f"(camera cam2): {N - 1} frames, the other cameras have {N}"), line
    (tmp_path / "rig" / "cam2" / "video.avi").unlink()
    _write_avi(tmp_path / "rig" / "cam2" / "video.avi", _frames(2))
    line = _refused(tmp_path, "--videos", videos, *c)
    assert line.endswith(f"(camera cam1): frames are {W + 20}×{H}, {calib} has {W}×{H}"), line
    line = _refused(tmp_path, "--videos", videos, *c, "--fps", "30")
    assert "video is at 25 fps, the trial's rate is 30 fps" in line


def test_codec_padding_is_let_through_and_an_existing_trial_kept(tmp_path: Path) -> None:
    calib, videos = _lab(tmp_path, "+z", size={"cam0": (W - 8, H)})  # calibrated 8 columns wider
    out = tmp_path / "trial"
    proc = gaitfit_cli("trial", str(out), "--videos", videos, "--calibration", str(calib))
    assert proc.returncode == 0, proc.stderr
    got = read_cameras(out / "cameras.toml")
    assert (got["cam0"].width, got["cam0"].height) == (W - 8, H)
    assert np.array_equal(got["cam0"].h, _rig()[0].h)  # the pixel coordinates kept
    meta = tomllib.loads((out / "trial.toml").read_text())
    assert meta["source"]["world_up"] == "+z" and meta["source"]["calibrated_size_cropped"] == {
        "cam0": f"{W}×{H} → {W - 8}×{H}"
    }
    before = (out / "trial.toml").read_bytes()
    proc = gaitfit_cli("trial", str(out), "--videos", videos, "--calibration", str(calib))
    assert proc.returncode == 2 and "a trial exists; use --force to overwrite" in proc.stderr
    assert (out / "trial.toml").read_bytes() == before
    # --force replaces the whole trial: an earlier one's truth does not stay behind
    (out / "ground_truth").mkdir()
    (out / "ground_truth" / "angles.csv").write_text("frame\n")
    (out / "notes.txt").write_text("mine")
    proc = gaitfit_cli("trial", str(out), "--videos", videos, "--calibration", str(calib), "--force")
    assert proc.returncode == 0, proc.stderr
    assert not (out / "ground_truth").exists() and (out / "notes.txt").read_text() == "mine"


def test_the_uu_rig_files_become_a_z_up_trial(shared_data: Path, tmp_path: Path) -> None:
    uu = shared_data / "multicam" / "uu_4cam"
    out = tmp_path / "uu"
    bg = str(uu / "{cam}" / "background.avi")
    proc = gaitfit_cli("trial", str(out), "--videos", str(uu / "{cam}" / "video.avi"),
                       "--calibration", str(uu), "--backgrounds", bg)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    cams = read_cameras(out / "cameras.toml")
    assert sorted(cams) == ["cam1", "cam2", "cam3", "cam4"]
    assert all(1.6 <= c.position[2] <= 2.2 for c in cams.values())  # above the floor now
    assert sorted(p.name for p in (out / "background").iterdir()) == [f"cam{k}.png" for k in range(1, 5)]
    synced = open_trial_streams(out)
    assert synced.fps == 50.0 and synced.n_frames > 100
