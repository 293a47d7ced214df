"""Boards: description files, detection on synthetic renderings, intrinsics, the first rig."""

from __future__ import annotations

import csv
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from gaitfit.calibration.board_rig import (
    Intrinsics,
    board_poses,
    calibrate_intrinsics,
    corner_rms,
    initial_rig,
)
from gaitfit.calibration.boards import Board, BoardDetections, detect_board, detect_board_video, read_board
from gaitfit.errors import CalibrationError, InputError, MeasurementError

SIZE = (640, 480)
K_TRUE = np.array([[520.0, 0.0, 318.2], [0.0, 520.0, 243.6], [0.0, 0.0, 1.0]])
CHARUCO = Board("charuco", 6, 8, 0.04, 0.03, "DICT_4X4_50")  # 5 × 7 = 35 corners
CHECKER = Board("checkerboard", 8, 5, 0.04)  # 8 + 5 odd: the colours tell the two ends apart


# ------------------------------------------------------------------------- synthetic scenes
def board_image(board: Board, ppsq: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """The printed board (uint8) and S: its pixel coordinates (centre convention) → board metres."""
    m = ppsq // 2
    if board.type == "charuco":
        cv_board = cv2.aruco.CharucoBoard(
            (board.columns, board.rows), board.square_m, board.marker_m,
            cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary)),
        )  # fmt: skip
        img = cv_board.generateImage((board.columns * ppsq + 2 * m, board.rows * ppsq + 2 * m), marginSize=m)
        offset = 0.0
    else:
        nx, ny = board.columns + 1, board.rows + 1
        img = np.full((ny * ppsq + 2 * m, nx * ppsq + 2 * m), 255, np.uint8)
        for a in range(nx):
            for b in range(ny):
                if (a + b) % 2 == 0:  # the square outside corner 0 is black
                    img[m + b * ppsq : m + (b + 1) * ppsq, m + a * ppsq : m + (a + 1) * ppsq] = 0
        offset = board.square_m
    if board.inverted:
        img = 255 - img
    s = board.square_m / ppsq
    S = np.array([[s, 0.0, (0.5 - m) * s - offset], [0.0, s, (0.5 - m) * s - offset], [0.0, 0.0, 1.0]])
    return img, S


def render(board: Board, K: np.ndarray, T_cam_board: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Grey image of the board seen by a pinhole camera: 2× supersampled warp, area-averaged, noise."""
    img, S = board_image(board)
    K2 = np.array([[2.0, 0.0, 0.5], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]]) @ K  # 2× image, centre convention
    H = K2 @ T_cam_board[:3, [0, 1, 3]] @ S
    big = cv2.warpPerspective(img, H, (2 * SIZE[0], 2 * SIZE[1]), flags=cv2.INTER_LINEAR, borderValue=110)
    small = cv2.resize(big, SIZE, interpolation=cv2.INTER_AREA).astype(float)
    return np.clip(small + rng.normal(0.0, 1.5, small.shape), 0, 255).astype(np.uint8)


def pose(
    tilt_x_deg: float, tilt_y_deg: float, spin_deg: float, centre_cam: np.ndarray, board: Board
) -> np.ndarray:
    """T_cam_board with the board's centre at ``centre_cam`` (m), facing the camera when untilted."""
    R = cv2.Rodrigues(np.radians([0.0, 0.0, spin_deg]))[0]
    R = (
        R
        @ cv2.Rodrigues(np.radians([tilt_x_deg, 0.0, 0.0]))[0]
        @ cv2.Rodrigues(np.radians([0.0, tilt_y_deg, 0.0]))[0]
    )
    c_board = board.object_points().mean(axis=0)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(centre_cam, float) - R @ c_board
    return T


def truth_xy(board: Board, K: np.ndarray, T_cam_board: np.ndarray) -> np.ndarray:
    p, _ = cv2.projectPoints(
        board.object_points(), cv2.Rodrigues(T_cam_board[:3, :3])[0], T_cam_board[:3, 3], K, None
    )
    return p.reshape(-1, 2)


def views_for_intrinsics(board: Board, n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        T = pose(
            *rng.uniform(-40, 40, 2),
            rng.uniform(-180, 180),
            [*rng.uniform(-0.08, 0.08, 2), rng.uniform(0.55, 0.8)],
            board,
        )
        xy = truth_xy(board, K_TRUE, T)
        if np.all((xy > 25) & (xy < np.array(SIZE) - 25)):
            out.append(T)
    return out


def detections_from(board: Board, camera: str, images: dict[int, np.ndarray]) -> BoardDetections:
    frames, ids, xys = [], [], []
    for f, img in images.items():
        i, xy = detect_board(board, img)
        frames.append(np.full(i.size, f))
        ids.append(i)
        xys.append(xy)
    return BoardDetections(camera, SIZE, np.concatenate(frames), np.concatenate(ids), np.concatenate(xys))


def projected_detections(board: Board, camera: str, poses: dict[int, np.ndarray]) -> BoardDetections:
    """Exact detections by projection (no rendering)."""
    frames = np.concatenate([np.full(board.n_corners, f) for f in poses])
    xy = np.concatenate([truth_xy(board, K_TRUE, T) for T in poses.values()])
    ids = np.tile(np.arange(board.n_corners), len(poses))
    return BoardDetections(camera, SIZE, frames, ids, xy)


def true_intrinsics() -> Intrinsics:
    return Intrinsics.from_opencv(K_TRUE, None)


# ------------------------------------------------------------------------------ the board
def test_object_points() -> None:
    p = CHARUCO.object_points()
    assert p.shape == (35, 3) and CHARUCO.n_corners == 35
    np.testing.assert_allclose(p[0], [0.04, 0.04, 0.0])
    np.testing.assert_allclose(p[1], [0.08, 0.04, 0.0])  # x along the columns
    np.testing.assert_allclose(p[5], [0.04, 0.08, 0.0])  # then the next row
    q = CHECKER.object_points()
    assert q.shape == (40, 3)
    np.testing.assert_allclose(q[[0, 1, 8, 39]], [[0, 0, 0], [0.04, 0, 0], [0, 0.04, 0], [0.28, 0.16, 0]])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"type": "aruco", "columns": 4, "rows": 5, "square_m": 0.05}, "type"),
        ({"type": "checkerboard", "columns": 1, "rows": 5, "square_m": 0.05}, "columns"),
        ({"type": "checkerboard", "columns": 4, "rows": 5, "square_m": -1.0}, "square_m"),
        ({"type": "checkerboard", "columns": 4, "rows": 5, "square_m": 0.05, "marker_m": 0.03}, "marker_m"),
        ({"type": "charuco", "columns": 4, "rows": 5, "square_m": 0.05, "marker_m": 0.06,
          "dictionary": "DICT_4X4_50"}, "smaller"),
        ({"type": "charuco", "columns": 4, "rows": 5, "square_m": 0.05, "marker_m": 0.03,
          "dictionary": "DICT_9X9_1"}, "dictionary"),
        ({"type": "charuco", "columns": 4, "rows": 5, "square_m": 0.05,
          "dictionary": "DICT_4X4_50"}, "marker_m"),
    ],
)  # fmt: skip
def test_board_rejects_bad_fields(kwargs: dict, message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        Board(**kwargs)


# ------------------------------------------------------------------------------- reading
def test_read_our_board_toml(tmp_path: Path) -> None:
    path = tmp_path / "board.toml"
    path.write_text(
        '[board]\ntype = "charuco"\ncolumns = 4\nrows = 5\nsquare_m = 0.054\nmarker_m = 0.0405\n'
        'dictionary = "DICT_4X4_1000"\ninverted = true\norigin_frame = 3\n'
    )
    assert read_board(path) == Board("charuco", 4, 5, 0.054, 0.0405, "DICT_4X4_1000", True, 3)
    path.write_text('[board]\ntype = "checkerboard"\ncolumns = 9\nrows = 6\nsquare_m = 0.025\n')
    assert read_board(path) == Board("checkerboard", 9, 6, 0.025)


def test_read_caliscope_charuco_toml(tmp_path: Path) -> None:
    path = tmp_path / "charuco.toml"
    path.write_text(
        'columns = 4\nrows = 5\nboard_height = 11.0\nboard_width = 8.5\ndictionary = "DICT_4X4_1000"\n'
        'units = "inch"\naruco_scale = 0.75\nsquare_size_override_cm = 5.4\ninverted = true\n'
    )
    b = read_board(path)
    assert (b.type, b.columns, b.rows, b.dictionary, b.inverted) == ("charuco", 4, 5, "DICT_4X4_1000", True)
    assert b.square_m == pytest.approx(0.054) and b.marker_m == pytest.approx(0.0405)
    # without the override: the largest square that fits the sheet (8.5 × 11 in → 5.4 cm across 4)
    path.write_text(path.read_text().replace("square_size_override_cm = 5.4\n", ""))
    assert read_board(path).square_m == pytest.approx(8.5 * 2.54 / 4 / 100, rel=1e-4)
    # caliscope's config.toml holds the same table under [charuco]
    config = tmp_path / "config.toml"
    config.write_text("[charuco]\n" + path.read_text() + "\n[cam_0]\ncam_id = 0\n")
    assert read_board(config) == read_board(path)


def test_read_checkerboard_xml(tmp_path: Path) -> None:
    path = tmp_path / "checkerboard.xml"
    path.write_text(
        '<?xml version="1.0"?>\n<opencv_storage>\n<CheckerBoardWidth>8</CheckerBoardWidth>\n'
        "<CheckerBoardHeight>6</CheckerBoardHeight>\n<CheckerBoardSquareSize>115</CheckerBoardSquareSize>\n"
        "</opencv_storage>\n"
    )
    assert read_board(path) == Board("checkerboard", 8, 6, 0.115)
    root = ET.fromstring(path.read_text())
    root.remove(root.find("CheckerBoardHeight"))
    path.write_text(ET.tostring(root, encoding="unicode"))
    with pytest.raises(CalibrationError, match=r"checkerboard\.xml: is missing <CheckerBoardHeight>"):
        read_board(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[board]\ntype = "checkerboard"\ncolumns = 9\nrows = 6\nsquare_m = 0.025\ncolour = "red"\n',
         "unknown key 'colour'"),
        ('[board]\ntype = "checkerboard"\ncolumns = 9\nsquare_m = 0.025\n', "missing 'rows'"),
        ('[board]\ntype = "checkerboard"\ncolumns = 9\nrows = "six"\nsquare_m = 0.025\n', "rows"),
        ('[board]\ntype = "checkerboard"\ncolumns = 9\nrows = 6\nsquare_m = 0.025\n[extra]\n', "'extra'"),
        ('[board\ntype = "checkerboard"\n', "not valid TOML"),
        ('title = "no board"\n', "no \\[board\\] table"),
        ('[board]\ntype = "checkerboard"\ncolumns = 9\nrows = 6\nsquare_m = 0.025\norigin_frame = -1\n',
         "origin_frame"),
    ],
)  # fmt: skip
def test_read_board_errors_name_the_file_and_problem(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "board.toml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=message) as info:
        read_board(path)
    assert str(info.value).startswith(f"{path}: ")
    assert info.value.exit_code == 2


def test_read_board_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="cannot be read"):
        read_board(tmp_path / "nope.toml")


# ------------------------------------------------------------------------------ detection
@pytest.mark.parametrize("board", [CHARUCO, CHECKER, Board("charuco", 6, 8, 0.04, 0.03, "DICT_4X4_50", True)])
def test_detection_matches_the_projection(board: Board) -> None:
    rng = np.random.default_rng(1)
    for T in views_for_intrinsics(board, 4, seed=2):
        img = render(board, K_TRUE, T, rng)
        ids, xy = detect_board(board, img)
        truth = truth_xy(board, K_TRUE, T)
        assert ids.size >= board.n_corners - 2  # interpolation may skip a corner at a steep edge
        err = np.linalg.norm(xy - truth[ids], axis=1)
        assert err.max() < 0.3, err.max()
        rgb = np.repeat(img[..., None], 3, axis=2)
        ids_rgb, xy_rgb = detect_board(board, rgb)
        np.testing.assert_array_equal(ids_rgb, ids)
        np.testing.assert_allclose(xy_rgb, xy)


def test_checkerboard_numbering_follows_the_colours_when_turned() -> None:
    """A half-turned asymmetric checkerboard keeps its ids (colour rule), seen from the front."""
    rng = np.random.default_rng(3)
    for spin in (0.0, 90.0, 180.0, 270.0):
        T = pose(15.0, -10.0, spin, [0.0, 0.0, 0.7], CHECKER)
        ids, xy = detect_board(CHECKER, render(CHECKER, K_TRUE, T, rng))
        assert ids.size == CHECKER.n_corners
        assert np.abs(xy - truth_xy(CHECKER, K_TRUE, T)).max() < 0.3


def test_symmetric_checkerboard_is_numbered_from_the_top_left() -> None:
    """8 × 6 (columns + rows even): a half turn looks the same, corner 0 is the one nearest the top-left."""
    board = Board("checkerboard", 8, 6, 0.03)
    rng = np.random.default_rng(14)
    for spin in (10.0, 190.0):
        T = pose(10.0, 5.0, spin, [0.0, 0.0, 0.6], board)
        ids, xy = detect_board(board, render(board, K_TRUE, T, rng))
        truth = truth_xy(board, K_TRUE, T)
        if truth[0].sum() > truth[-1].sum():  # the truth's corner 0 is at the far end: half-turned ids
            truth = truth[::-1]
        assert ids.size == board.n_corners
        assert np.abs(xy - truth).max() < 0.3
        assert xy[0].sum() < xy[-1].sum()


def test_nothing_found_and_bad_images() -> None:
    blank = np.full((480, 640), 128, np.uint8)
    for board in (CHARUCO, CHECKER):
        ids, xy = detect_board(board, blank)
        assert ids.shape == (0,) and xy.shape == (0, 2)
    with pytest.raises(InputError, match="image"):
        detect_board(CHARUCO, blank.astype(float))
    with pytest.raises(InputError, match="image"):
        detect_board(CHARUCO, np.zeros((4, 4, 2), np.uint8))


def test_detect_board_video_image_folder(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    folder = tmp_path / "cam0"
    folder.mkdir()
    poses = views_for_intrinsics(CHARUCO, 4, seed=5)
    for i in range(6):
        img = render(CHARUCO, K_TRUE, poses[i], rng) if i < 4 else np.full((480, 640), 128, np.uint8)
        cv2.imwrite(str(folder / f"{i:06d}.png"), img)
    seen = []
    det = detect_board_video(CHARUCO, "cam0", folder, every=2, progress=lambda f, n: seen.append((f, n)))
    assert det.camera == "cam0" and det.image_size == SIZE
    assert det.frame_indices.tolist() == [0, 2]  # 4 is blank, odd frames skipped
    assert seen == [(0, 6), (2, 6), (4, 6)]
    assert [v[0] for v in det.views()] == [0, 2]
    with pytest.raises(InputError, match="every"):
        detect_board_video(CHARUCO, "cam0", folder, every=0)


# ----------------------------------------------------------------------------- intrinsics
@pytest.mark.parametrize("board", [CHARUCO, CHECKER])
def test_intrinsics_recovered(board: Board) -> None:
    rng = np.random.default_rng(6)
    poses = views_for_intrinsics(board, 12, seed=7)
    det = detections_from(board, "cam0", {i: render(board, K_TRUE, T, rng) for i, T in enumerate(poses)})
    intr = calibrate_intrinsics(board, det)
    assert intr.n_views == 12 and intr.per_view_rms.shape == (12,) and intr.frames.tolist() == list(range(12))
    assert intr.K[0, 0] == pytest.approx(K_TRUE[0, 0], rel=0.01)
    assert intr.K[1, 1] == pytest.approx(K_TRUE[1, 1], rel=0.01)
    assert np.abs(intr.K[:2, 2] - K_TRUE[:2, 2]).max() < 3.0
    assert intr.rms_px < 0.2
    assert corner_rms(board, det, intr.K, intr.dist) == pytest.approx(intr.rms_px, rel=0.2)
    # board poses from the recovered lens: close to the truth
    for f, T in board_poses(board, det, intr).items():
        assert np.linalg.norm(T[:3, 3] - poses[f][:3, 3]) < 0.01


def test_intrinsics_max_views_spread() -> None:
    poses = views_for_intrinsics(CHECKER, 10, seed=8)
    det = projected_detections(CHECKER, "cam0", {3 * i: T for i, T in enumerate(poses)})
    intr = calibrate_intrinsics(CHECKER, det, max_views=4)
    assert intr.frames.tolist() == [0, 9, 18, 27]
    assert intr.rms_px < 1e-3


def test_too_few_views() -> None:
    det = projected_detections(CHECKER, "cam2", dict(enumerate(views_for_intrinsics(CHECKER, 2, seed=9))))
    with pytest.raises(MeasurementError, match="cam2: the board was found in only 2 frames; need at least 4"):
        calibrate_intrinsics(CHECKER, det)


def test_no_views_and_bad_intrinsics() -> None:
    empty = BoardDetections("cam3", SIZE, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)))
    with pytest.raises(MeasurementError, match="cam3: the board was found in no frame; need at least 4"):
        calibrate_intrinsics(CHECKER, empty)
    assert Intrinsics.from_opencv(K_TRUE, [0.1, 0.01, 0.0, 0.0]).dist.tolist() == [0.1, 0.01, 0.0, 0.0, 0.0]
    with pytest.raises(InputError, match="dist"):
        Intrinsics.from_opencv(K_TRUE, [0.1, 0.0, 0.0, 0.0, 0.0, 0.3])
    with pytest.raises(InputError, match="K"):
        Intrinsics.from_opencv(np.eye(2), None)


def test_a_board_lying_still_is_one_view() -> None:
    T = views_for_intrinsics(CHECKER, 1, seed=10)[0]
    rng = np.random.default_rng(11)
    det = projected_detections(CHECKER, "cam1", dict.fromkeys(range(20), T))
    det = BoardDetections("cam1", SIZE, det.frames, det.ids, det.xy_px + rng.normal(0, 0.1, det.xy_px.shape))
    with pytest.raises(MeasurementError, match="cam1: .* 20 frames but at only 1 distinct"):
        calibrate_intrinsics(CHECKER, det)


# ---------------------------------------------------------------------------------- the rig
def rig_truth() -> tuple[dict[str, np.ndarray], dict[int, np.ndarray]]:
    """T_cam_ref of three cameras (ref = camera A's OpenCV frame) and T_ref_board of 8 frames."""
    cams = {}
    for name, yaw, x in (("camA", 0.0, 0.0), ("camB", 28.0, -0.45), ("camC", -25.0, 0.40)):
        T_ref_cam = np.eye(4)
        T_ref_cam[:3, :3] = cv2.Rodrigues(np.radians([4.0, yaw, 2.0]))[0]
        T_ref_cam[:3, 3] = [x, 0.03, 0.1 * abs(x)]
        cams[name] = np.linalg.inv(T_ref_cam)
    rng = np.random.default_rng(12)
    boards = {}
    for f in range(8):
        boards[10 + f] = pose(*rng.uniform(-15, 15, 2), rng.uniform(-30, 30),
                              [*rng.uniform(-0.06, 0.06, 2), rng.uniform(0.75, 0.95)], CHARUCO)  # fmt: skip
    return cams, boards


def test_initial_rig_recovers_relative_poses_and_world_frame() -> None:
    cams, boards = rig_truth()
    rng = np.random.default_rng(13)
    dets = {
        c: detections_from(
            CHARUCO, c, {f: render(CHARUCO, K_TRUE, T_c @ T_b, rng) for f, T_b in boards.items()}
        )
        for c, T_c in cams.items()
    }
    intr = dict.fromkeys(cams, true_intrinsics())
    cameras, T_world_board, origin = initial_rig(CHARUCO, dets, intr)
    assert origin == 10  # all cameras see every frame: the lowest
    assert list(cameras) == ["camA", "camB", "camC"]
    np.testing.assert_allclose(T_world_board[origin], np.diag([1.0, -1.0, -1.0, 1.0]))
    assert sorted(T_world_board) == sorted(boards)

    def T_cv(name: str) -> np.ndarray:
        _, _, R, t = cameras[name].to_opencv()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return T

    for b in ("camB", "camC"):
        est = T_cv(b) @ np.linalg.inv(T_cv("camA"))
        true = cams[b] @ np.linalg.inv(cams["camA"])
        dR = est[:3, :3] @ true[:3, :3].T
        assert math.degrees(math.acos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.5
        assert np.linalg.norm(est[:3, 3] - true[:3, 3]) < 0.01
    # the gaitfit cameras reproject the board corners of every frame onto the detections
    obj_h = np.c_[CHARUCO.object_points(), np.ones(CHARUCO.n_corners)]
    for c, det in dets.items():
        assert cameras[c].c < 0 and cameras[c].s_y == pytest.approx(1.0)
        for f, ids, xy in det.views():
            world = (T_world_board[f] @ obj_h[ids].T).T[:, :3]
            assert np.abs(cameras[c].project(world) - xy).max() < 1.0
    # the world frame: z out of the board's face, towards the cameras, so the cameras sit at z > 0
    assert all(cam.position[2] > 0.5 for cam in cameras.values())
    # an explicit origin frame
    _, T_wb, origin = initial_rig(CHARUCO, dets, intr, origin_frame=13)
    assert origin == 13
    np.testing.assert_allclose(T_wb[13], np.diag([1.0, -1.0, -1.0, 1.0]))
    with pytest.raises(MeasurementError, match="origin_frame 99"):
        initial_rig(CHARUCO, dets, intr, origin_frame=99)


def test_initial_rig_disconnected_camera() -> None:
    cams, boards = rig_truth()
    frames = sorted(boards)
    dets = {
        "camA": projected_detections(CHARUCO, "camA", {f: cams["camA"] @ boards[f] for f in frames[:5]}),
        "camB": projected_detections(CHARUCO, "camB", {f: cams["camB"] @ boards[f] for f in frames[:5]}),
        "camC": projected_detections(CHARUCO, "camC", {f: cams["camC"] @ boards[f] for f in frames[5:]}),
    }
    intr = dict.fromkeys(cams, true_intrinsics())
    with pytest.raises(MeasurementError, match="camC: shares no board frame with camA, camB"):
        initial_rig(CHARUCO, dets, intr)
    with pytest.raises(InputError, match="same cameras"):
        initial_rig(CHARUCO, dets, {"camA": true_intrinsics()})
    empty = BoardDetections("camD", SIZE, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)))
    with pytest.raises(MeasurementError, match="camD: the board was found in no usable frame"):
        initial_rig(CHARUCO, {**dets, "camD": empty}, {**intr, "camD": true_intrinsics()})


# ------------------------------------------------------------------------------ real data
def test_caliscope_detection_agrees_with_caliscope(shared_data: Path) -> None:
    folder = shared_data / "multicam" / "caliscope_charuco_4cam"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    board = read_board(folder / "charuco.toml")
    assert board == Board("charuco", 4, 5, 0.054, 0.0405, "DICT_4X4_1000", True)
    # video frame k is caliscope's sync_index first + k (cam_0.mp4 has one frame per sync index)
    with open(folder / "timestamps.csv", newline="") as fh:
        first = min(int(r["sync_index"]) for r in csv.DictReader(fh) if r["cam_id"] == "0")
    theirs: dict[tuple[int, int], np.ndarray] = {}
    with open(folder / "xy_CHARUCO.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r["cam_id"] == "0":
                key = (int(r["sync_index"]) - first, int(r["keypoint_id"]))
                theirs[key] = np.array([float(r["img_loc_x"]), float(r["img_loc_y"])])
                obj = board.object_points()[int(r["keypoint_id"])]
                np.testing.assert_allclose(obj, [float(r[f"obj_loc_{a}"]) for a in "xyz"], atol=1e-9)
    det = detect_board_video(board, "cam_0", folder / "cam_0.mp4")
    ours = {(int(f), int(i)): xy for f, i, xy in zip(det.frames, det.ids, det.xy_px, strict=True)}
    common = sorted(set(ours) & set(theirs))
    assert len(common) >= 0.95 * len(theirs)
    err = np.array([np.linalg.norm(ours[k] - theirs[k]) for k in common])
    # caliscope refines OpenCV's corners once more with an 11 × 11 cornerSubPix; ours are OpenCV's
    # CharucoDetector corners as they come (they fit a calibrated camera better: 0.21 vs 0.36 px RMS)
    assert np.median(err) < 0.3 and np.percentile(err, 95) < 1.0, (np.median(err), np.percentile(err, 95))


def _xml_matrix(path: Path, tag: str) -> np.ndarray:
    node = ET.parse(path).getroot().find(tag)
    shape = int(node.find("rows").text), int(node.find("cols").text)
    return np.array(node.find("data").text.split(), dtype=float).reshape(shape)


def test_uu_checkerboard_is_one_view_and_fits_config_xml(shared_data: Path) -> None:
    folder = shared_data / "multicam" / "uu_4cam"
    if not folder.is_dir():
        pytest.skip(f"{folder} not found")
    board = read_board(folder / "checkerboard.xml")
    assert board == Board("checkerboard", 8, 6, 0.115)
    # the UU checkerboard videos show the board lying still on the floor: one view, no intrinsics
    det = detect_board_video(board, "cam2", folder / "cam2" / "checkerboard.avi", every=25)
    assert det.frame_indices.size >= 4
    with pytest.raises(MeasurementError, match="cam2: .* at only 1 distinct position"):
        calibrate_intrinsics(board, det)
    K = _xml_matrix(folder / "cam2" / "config.xml", "CameraMatrix")
    dist = _xml_matrix(folder / "cam2" / "config.xml", "DistortionCoeffs")
    assert corner_rms(board, det, K, dist) < 0.3
