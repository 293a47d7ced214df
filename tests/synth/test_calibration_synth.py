"""Synthetic calibration folders (gaitfit/synth/calibration.py, docs/calibration.md)."""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from gaitfit.calibration.boards import detect_board, read_board
from gaitfit.camera import read_cameras
from gaitfit.errors import InputError
from gaitfit.io.video import read_frames
from gaitfit.synth.calibration import (
    POINT_COLUMNS,
    CalibrationSynthOptions,
    _Sensor,
    synthesize_calibration,
)
from gaitfit.synth.calibration_board import BoardSpec
from gaitfit.synth.scene import SensorSettings, apply_sensor

SMALL = CalibrationSynthOptions(
    width=320, height=240, frames_per_point=4, delay="cam1", board_frames=3, seed=3
)
TINY = CalibrationSynthOptions(n_cameras=2, width=64, height=48, frames_per_point=2, board="none", seed=5)


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory):
    return synthesize_calibration(tmp_path_factory.mktemp("calib") / "small", SMALL)


@pytest.fixture(scope="module")
def board_run(tmp_path_factory: pytest.TempPathFactory):
    """640 × 480 (ArUco cells must be a few px wide), with lens distortion."""
    opts = CalibrationSynthOptions(n_cameras=3, frames_per_point=2, board_frames=7, distortion=True, seed=1)
    return synthesize_calibration(tmp_path_factory.mktemp("calib") / "board", opts)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _grey_frames(path: Path) -> np.ndarray:
    return np.array([f.astype(np.float64).mean(axis=-1) for f in read_frames(path)])


def _led_centroid(frames: np.ndarray, first: int, last: int) -> tuple[np.ndarray, float]:
    """G.2: F = Σ g_t·(−1)^t, the peak of |F| refined by the centroid of a 5×5 window; and F's sign."""
    sign = np.where(np.arange(first, last + 1) % 2 == 0, 1.0, -1.0)
    F = np.tensordot(sign, frames[first : last + 1], 1)
    y, x = np.unravel_index(np.abs(F).argmax(), F.shape)
    w = np.abs(F[y - 2 : y + 3, x - 2 : x + 3])
    w = np.clip(w - np.median(np.abs(F[y - 4 : y + 5, x - 4 : x + 5])), 0, None)
    yy, xx = np.mgrid[-2:3, -2:3]
    return np.array([x + (w * xx).sum() / w.sum(), y + (w * yy).sum() / w.sum()]), float(np.sign(F[y, x]))


def test_the_folder_has_every_file_of_the_contract(small):
    root = small.folder
    names = [c.name for c in small.cameras]
    expected = ["calibration.toml", "points.csv", "board.toml", "initial_cameras.toml"]
    expected += ["ground_truth/cameras.toml", "ground_truth/points.csv", "ground_truth/board_poses.json"]
    expected += [f"{kind}/{n}.mp4" for kind in ("led", "board") for n in names]
    assert all((root / f).is_file() for f in expected), [f for f in expected if not (root / f).is_file()]
    assert not list(root.rglob("*.part")) and not list(root.rglob("*.tmp"))
    calib = tomllib.loads((root / "calibration.toml").read_text())["calibration"]
    assert calib == {"cameras": names, "fps": 25.0, "interior": ["c", "h"]}
    truth = read_cameras(root / "ground_truth" / "cameras.toml")
    assert list(truth) == names and all(truth[c.name] == c for c in small.cameras)
    assert all(c.distortion is None for c in small.cameras)
    assert all(0 < np.abs(c.h - [(c.width - 1) / 2, (c.height - 1) / 2]).max() <= 4 for c in small.cameras)


def test_points_csv_has_the_contract_columns_and_the_truth(small):
    rows = _rows(small.folder / "points.csv")
    truth = _rows(small.folder / "ground_truth" / "points.csv")
    assert tuple(rows[0]) == POINT_COLUMNS == tuple(truth[0])
    assert POINT_COLUMNS == tuple(
        "point,kind,first_frame,last_frame,x_m,y_m,z_m,sigma_xy_m,sigma_z_m".split(",")
    )
    kinds = [r["kind"] for r in rows]
    assert kinds.count("control") >= 18 and kinds.count("tie") >= 10
    assert kinds.count("height") >= 3 and kinds.count("planimetric") >= 2
    known = {"control": "xyz", "planimetric": "xy", "height": "z", "tie": ""}
    for k, (r, t, p) in enumerate(zip(rows, truth, small.points, strict=True)):
        assert r["point"] == t["point"] == p.name
        assert int(r["first_frame"]) == 4 * k and int(r["last_frame"]) == 4 * k + 3
        for axis, v in zip("xyz", p.xyz, strict=True):
            assert float(t[f"{axis}_m"]) == v  # written exactly
            assert r[f"{axis}_m"] == (t[f"{axis}_m"] if axis in known[r["kind"]] else "")
        assert r["sigma_xy_m"] == ("0.001" if "x" in known[r["kind"]] else "")
        assert r["sigma_z_m"] == ("0.001" if "z" in known[r["kind"]] else "")
    floor = [p for p in small.points if p.name.startswith("grid_")]
    assert len(floor) == 28 and all(p.xyz[2] == 0 for p in floor)  # 7 × 4 grid points
    assert sorted({p.xyz[2] for p in small.points if p.name.startswith("plumb_")}) == [0.5, 1.0, 1.5]


def test_every_point_projects_into_at_least_two_cameras(small):
    truth = read_cameras(small.folder / "ground_truth" / "cameras.toml")
    obs = _rows(small.folder / "ground_truth" / "observations.csv")
    for p in small.points:
        seen = []
        for cam in truth.values():
            q = cam.project(p.xyz)
            if cam.in_front(p.xyz) and 0 <= q[0] <= cam.width - 1 and 0 <= q[1] <= cam.height - 1:
                seen.append(cam.name)
        assert len(seen) >= 2 and set(p.seen_by) <= set(seen), p.name
        assert sorted(r["camera"] for r in obs if r["point"] == p.name) == sorted(p.seen_by)


def test_the_led_is_at_the_true_projection_on_in_even_frames(small):
    cam = small.cameras[0]
    frames = _grey_frames(small.folder / "led" / f"{cam.name}.mp4")
    assert len(frames) == small.led_frames == 4 * len(small.points)
    errors = []
    for p in small.points:
        if cam.name in p.seen_by:
            centre, sign = _led_centroid(frames, p.first_frame, p.last_frame)
            assert sign > 0, p.name
            errors.append(np.linalg.norm(centre - cam.project(p.xyz)))
    assert len(errors) >= 30 and max(errors) < 0.5, max(errors)


def test_the_delayed_camera_sees_the_led_on_in_odd_frames(small):
    cam = small.cameras[1]
    assert cam.name == SMALL.delay
    frames = _grey_frames(small.folder / "led" / f"{cam.name}.mp4")
    for p in small.points:
        if cam.name in p.seen_by:
            centre, sign = _led_centroid(frames, p.first_frame, p.last_frame)
            assert sign < 0, p.name
            assert np.linalg.norm(centre - cam.project(p.xyz)) < 0.5, p.name


def test_the_rough_cameras_differ_from_the_truth_within_the_bounds(small):
    initial = read_cameras(small.folder / "initial_cameras.toml")
    for true in small.cameras:
        rough = initial[true.name]
        dp = np.abs(rough.position - true.position)
        da = np.degrees(np.abs(rough.rotation - true.rotation))
        assert np.all(dp <= SMALL.rough_m) and np.all(dp > 0)
        assert np.all(da <= SMALL.rough_deg) and np.all(da > 0)
        assert 0 < abs(rough.c / true.c - 1) <= 0.05
        assert np.array_equal(rough.h, [(true.width - 1) / 2, (true.height - 1) / 2])
        assert rough.distortion is None and rough.s_y == true.s_y


def test_board_toml_and_the_origin_frame_on_the_floor(small):
    board = tomllib.loads((small.folder / "board.toml").read_text())["board"]
    assert board == {"type": "charuco", "columns": 7, "rows": 5, "square_m": 0.15, "marker_m": 0.11,
                     "dictionary": "DICT_4X4_1000", "inverted": False}  # fmt: skip
    doc = json.loads((small.folder / "ground_truth" / "board_poses.json").read_text())
    T0 = np.array(doc["frames"][0]["T_world_board"])
    assert np.array_equal(T0, np.diag([1.0, -1.0, -1.0, 1.0]))
    # the board frame of docs/calibration.md (y against the rows, z out of the face) is the world
    assert np.array_equal(T0 @ np.diag([1.0, -1.0, -1.0, 1.0]), np.eye(4))
    spec = BoardSpec.default("charuco")
    cv_corners = spec.opencv_board().getChessboardCorners()
    assert np.allclose(doc["object_points_m"], cv_corners, atol=1e-6)
    assert len(doc["frames"]) == len(small.board_poses) == 3
    for T in small.board_poses[1:]:  # rigid, in the walking volume
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3)) and np.linalg.det(T[:3, :3]) > 0
        centre = (spec.object_points().mean(axis=0) @ T[:3, :3].T) + T[:3, 3]
        assert -1.6 <= centre[0] <= 1.6 and abs(centre[1]) <= 0.6 and 0.3 <= centre[2] <= 1.7


def test_the_charuco_board_is_detected_at_the_true_corners(board_run):
    board = board_run.board
    detector = cv2.aruco.CharucoDetector(board.opencv_board())
    obj = board.object_points()
    errors, detected = [], set()
    for cam in board_run.cameras:
        assert cam.distortion is not None
        for k, img in enumerate(read_frames(board_run.folder / "board" / f"{cam.name}.mp4")):
            corners, ids, _, _ = detector.detectBoard(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
            if ids is None or len(ids) < 6:
                continue
            detected.add((k, cam.name))
            T = board_run.board_poses[k]
            truth = cam.project(obj[ids.ravel()] @ T[:3, :3].T + T[:3, 3])
            errors.append(np.linalg.norm(corners.reshape(-1, 2) - truth, axis=1))
    seen = {(k, c) for k, cams in enumerate(board_run.board_in_view) for c in cams}
    assert len(detected) >= 8 and len(seen - detected) <= 1
    shared = [k for k in range(len(board_run.board_poses)) if sum(kc[0] == k for kc in detected) >= 2]
    assert shared  # pairs of cameras share frames
    e = np.concatenate(errors)
    assert np.median(e) < 0.25 and np.percentile(e, 90) < 0.5, (np.median(e), np.percentile(e, 90))


def test_the_led_follows_the_distorted_projection(board_run):
    cam = board_run.cameras[2]
    frames = _grey_frames(board_run.folder / "led" / f"{cam.name}.mp4")
    for p in board_run.points:
        if cam.name in p.seen_by:
            centre, _ = _led_centroid(frames, p.first_frame, p.last_frame)
            assert np.linalg.norm(centre - cam.project(p.xyz)) < 0.5, p.name


def test_a_checkerboard_sequence(tmp_path):
    opts = CalibrationSynthOptions(n_cameras=2, frames_per_point=2, board="checkerboard", board_frames=3)
    result = synthesize_calibration(tmp_path / "cb", opts)
    board = tomllib.loads((tmp_path / "cb" / "board.toml").read_text())["board"]
    assert board == {"type": "checkerboard", "columns": 9, "rows": 6, "square_m": 0.12}
    obj = result.board.object_points()
    assert np.array_equal(obj[:2], [[0, 0, 0], [0.12, 0, 0]]) and len(obj) == 54
    detector_board = read_board(tmp_path / "cb" / "board.toml")
    found = 0
    for cam in result.cameras:
        for k, img in enumerate(read_frames(tmp_path / "cb" / "board" / f"{cam.name}.mp4")):
            ids, corners = detect_board(detector_board, img)
            if len(ids) < len(obj):
                continue
            T = result.board_poses[k]
            truth = cam.project(obj[ids] @ T[:3, :3].T + T[:3, 3])
            assert np.linalg.norm(corners - truth, axis=1).max() < 0.6  # in object_points() order
            found += 1
    assert found >= 1


def test_a_non_empty_folder_needs_force(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=str(tmp_path)):
        synthesize_calibration(tmp_path, TINY)
    calls: list[tuple[int, int]] = []
    result = synthesize_calibration(
        tmp_path,
        CalibrationSynthOptions(**{**TINY.__dict__, "force": True}),
        progress=lambda d, t: calls.append((d, t)),
    )
    assert calls[-1] == (2 * result.led_frames,) * 2 and len(calls) == 2 * result.led_frames
    assert (tmp_path / "points.csv").is_file() and (tmp_path / "notes.txt").is_file()
    assert result.board is None and not (tmp_path / "board.toml").exists()


def test_a_seed_gives_the_same_folder(tmp_path):
    a = synthesize_calibration(tmp_path / "a", TINY)
    b = synthesize_calibration(tmp_path / "b", TINY)
    c = synthesize_calibration(tmp_path / "c", CalibrationSynthOptions(**{**TINY.__dict__, "seed": 6}))
    text = [(r.folder / "points.csv").read_text() for r in (a, b, c)]
    assert text[0] == text[1] != text[2]
    first = [next(read_frames(r.folder / "led" / "cam0.mp4")) for r in (a, b)]
    assert np.array_equal(first[0], first[1])


@pytest.mark.parametrize(
    ("change", "flag"),
    [
        ({"frames_per_point": 3}, "--frames-per-point"),
        ({"frames_per_point": 0}, "--frames-per-point"),
        ({"board": "aruco"}, "--board"),
        ({"width": 321}, "--width"),
        ({"noise": -1.0}, "--noise"),
        ({"board_frames": 0}, "--board-frames"),
        ({"fps": 0.0}, "--fps"),
    ],
)
def test_bad_options_name_the_option(change, flag):
    with pytest.raises(InputError, match=flag):
        CalibrationSynthOptions(**change)


def test_delay_must_name_a_camera(tmp_path):
    with pytest.raises(InputError, match="--delay.*cam7"):
        synthesize_calibration(tmp_path / "d", CalibrationSynthOptions(**{**TINY.__dict__, "delay": "cam7"}))
    assert not (tmp_path / "d").exists()


def test_the_sensor_matches_apply_sensor_without_noise():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    settings = SensorSettings(noise_dn=0.0)
    fast = _Sensor(settings, 48, 64, rng)(image.astype(np.float32))
    assert np.array_equal(fast, apply_sensor(image, settings, rng))
    noisy = _Sensor(SensorSettings(noise_dn=2.0), 48, 64, rng)(np.full((48, 64, 3), 100.0, np.float32))
    assert abs(noisy[20:28, 28:36].std() - 2.0) < 0.3  # the centre, where vignetting is flat


def test_the_cli_writes_a_folder(tmp_path):
    from gaitfit.cli import app

    out = tmp_path / "cli"
    args = ["synth-calibration", str(out), "--cameras", "2", "--width", "64", "--height", "48",
            "--frames-per-point", "2", "--board", "none", "--delay", "cam1"]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert f"calibration folder: {out.resolve()}" in res.output and "positions" in res.output
    assert (out / "led" / "cam1.mp4").is_file()
    assert json.loads((out / "ground_truth" / "synth.json").read_text())["delayed_camera"] == "cam1"
