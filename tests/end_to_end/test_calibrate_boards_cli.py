"""``gaitfit synth-calibration`` → ``gaitfit calibrate`` with ChArUco boards, and a real board project.

The LED folders are in test_calibrate_cli.py (whose helpers and module docstring apply here); the
two files run on different pytest-xdist workers.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_calibrate_cli import Run, _calibrate, _copy, _errors, _pose_error, _relative, _synth

from gaitfit.camera import read_cameras


@pytest.fixture(scope="module")
def board(tmp_path_factory) -> Run:
    """A 640×480 LED + ChArUco folder (20 board frames, 2 LED frames per position), calibrated."""
    folder = tmp_path_factory.mktemp("cal") / "board"
    _synth(folder, "--seed", "3", "--frames-per-point", "2", "--board-frames", "20")
    return _calibrate(folder)


# --------------------------------------------------------------------------------------- board
def test_led_and_board(board):
    assert board.proc.returncode == 0, board.proc.stderr
    doc = board.report
    assert doc["kind"] == "led+board"
    adj = doc["adjustment"]
    assert adj["status"] == "converged" and adj["redundancy"] == adj["n_observations"] - adj["n_unknowns"]
    for name, cam in doc["cameras"].items():  # the board views give the lens distortion
        assert {"c", "hx", "hy", "k1", "k2", "p1", "p2"} <= set(cam["interior_adjusted"]), name
    e = _errors(board)
    # 640×480 (see the module docstring). Measured (crf 18 / 12): positions ≤ 5.6 / 1.6 mm and ≤ 2.6
    # / 0.7 σ̂ (σ̂ ≤ 3.3 / 2.8 mm), so better than the 320×240 LED folder (≤ 10.2 / 5.8 mm without
    # phantoms, bound 35 mm); c ≤ 1.42 / 0.25 px. The lens parameters k1 k2 p1 p2 join the unknowns
    # and correlate with h: σ̂(hx) grows from 0.5 to 1.8 px, and the measured h error is 2.9 / 1.1 px,
    # the rotation error 0.23 / 0.09° (2.9 px at c = 800 px is 0.2°), so those two bounds are wider
    # than the LED folder's. Bounds: 3 σ̂ + 1 mm and 12 mm, c 3 px, h 5 px, 0.5°.
    for cam, d in e.position_mm.items():
        assert np.all(np.abs(d) <= 3.0 * e.position_sd_mm[cam] + 1.0), (cam, d, e.position_sd_mm[cam])
    assert e.max_position_mm <= 12.0, e.position_mm
    assert max(e.c_px.values()) <= 3.0 and max(e.h_px.values()) <= 5.0, (e.c_px, e.h_px)
    assert max(e.rotation_deg.values()) <= 0.5, e.rotation_deg
    # the truth has no distortion: measured |k1| ≤ 0.011 / 0.019
    got = read_cameras(board.folder / "cameras.toml")
    assert all(abs(got[n].distortion[0]) < 0.05 for n in got), {n: got[n].distortion for n in got}


def test_board_only(board, tmp_path):
    folder = _copy(board.folder, tmp_path / "board_only", ("board", "board.toml", "ground_truth"))
    run = _calibrate(folder)
    assert run.proc.returncode == 0, run.proc.stderr
    doc = run.report
    assert doc["kind"] == "board"
    adj = doc["adjustment"]
    assert adj["status"] == "converged" and adj["redundancy"] == adj["n_observations"] - adj["n_unknowns"]
    # board.toml from synth-calibration has no origin_frame: the world is the board at the frame seen
    # by the most cameras
    origin = doc["board"]["origin_frame"]
    views = {v["frame"]: v["cameras"] for v in doc["views"]}
    assert len(views[origin]) == max(len(c) for c in views.values()) >= 2
    truth = read_cameras(folder / "ground_truth" / "cameras.toml")
    got = read_cameras(folder / "cameras.toml")
    poses = json.loads((folder / "ground_truth" / "board_poses.json").read_text())
    # docs/calibration.md's board frame: x along the columns, y against the rows, z out of the face
    T_world_board = np.array(poses["frames"][origin]["T_world_board"]) @ np.diag([1.0, -1.0, -1.0, 1.0])
    to_board = np.linalg.inv(T_world_board)
    # Measured (20 frames, 5–6 views per camera, the corners covering 18–23 % of the images, all nine
    # interior parameters adjusted; crf 18 / 12): in the board frame ≤ 0.70 / 0.96° and ≤ 29 / 15 mm;
    # relative to cam0 ≤ 0.99 / 1.22° and ≤ 94 / 53 mm. The rotation errors follow the principal
    # point's (Δh 9.6 px at c = 800 px is 0.7°; cam2 at crf 12: Δhx −12 px, 0.96°, with k3 = 15), and
    # cam0's 0.3–0.7° over the 8–10 m baselines make the 0.05–0.1 m of the relative translations.
    # Bounds: 2° and 60 mm in the board frame, 2.5° and 200 mm relative.
    for name, t in truth.items():
        rot, pos = _pose_error(got[name].T_world_cam, to_board @ t.T_world_cam)
        assert rot <= 2.0 and pos <= 60.0, (name, rot, pos)
    rel_got, rel_true = _relative(got, "cam0"), _relative(truth, "cam0")
    for name in truth:
        rot, pos = _pose_error(rel_got[name], rel_true[name])
        assert rot <= 2.5 and pos <= 200.0, (name, rot, pos)


# ----------------------------------------------------------------------------------- real data
def test_caliscope_charuco_project(shared_data, tmp_path):
    src = shared_data / "multicam" / "caliscope_charuco_4cam"
    if not src.is_dir():
        pytest.skip(f"{src} not found")
    videos = tuple(f"cam_{k}.mp4" for k in range(4))
    folder = _copy(src, tmp_path / "caliscope", (*videos, "charuco.toml"))
    run = _calibrate(folder, "--initial", str(src / "camera_array.toml"), "--interior", "none")
    assert run.proc.returncode == 0, run.proc.stderr
    assert run.report["kind"] == "board"
    theirs = read_cameras(src / "camera_array.toml")
    ours = read_cameras(folder / "cameras.toml")
    assert list(ours) == list(theirs) == ["cam_0", "cam_1", "cam_2", "cam_3"]
    # measured ≤ 0.48° and ≤ 8.0 mm (cam_1 0.48° 3.6 mm, cam_2 0.38° 7.5 mm, cam_3 0.22° 8.0 mm) against
    # caliscope's own bundle adjustment
    rel_ours, rel_theirs = _relative(ours, "cam_0"), _relative(theirs, "cam_0")
    for name in theirs:
        rot, pos = _pose_error(rel_ours[name], rel_theirs[name])
        assert rot <= 1.0 and pos <= 20.0, (name, rot, pos)
        # --interior none keeps caliscope's lenses
        assert ours[name].c == pytest.approx(theirs[name].c) and np.allclose(ours[name].h, theirs[name].h)
