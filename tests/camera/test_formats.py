from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from gaitfit.camera import Camera, read_cameras, triangulate, write_cameras_toml
from gaitfit.errors import CalibrationError

GOOD_TABLE = """\
[cam0]
width = 640
height = 480
c = -1000.0
h = [319.5, 239.5]
s_y = 1.0
position = [0.0, -4.0, 1.2]
rotation = [0.0, 0.0, 0.0]
"""


def random_cameras(rng: np.random.Generator, distorted: bool) -> dict[str, Camera]:
    cams = {}
    for i in range(4):
        dist = rng.normal(0, 0.05, 5) if distorted and i % 2 == 0 else None
        cams[f"cam{i}"] = Camera(
            name=f"cam{i}",
            width=int(rng.integers(100, 4000)),
            height=int(rng.integers(100, 4000)),
            c=-rng.uniform(300, 3000),
            h=rng.uniform(0, 2000, 2),
            s_y=rng.uniform(0.9, 1.1),
            position=rng.normal(0, 3, 3),
            rotation=rng.uniform(-3, 3, 3),
            distortion=dist,
        )
    return cams


@pytest.mark.parametrize("distorted", [False, True])
def test_cameras_toml_round_trip_exact(tmp_path: Path, distorted: bool) -> None:
    rng = np.random.default_rng(20)
    for _ in range(5):
        cams = random_cameras(rng, distorted)
        path = tmp_path / "cameras.toml"
        write_cameras_toml(path, cams)
        back = read_cameras(path)
        assert list(back) == list(cams)
        assert back == cams
    assert [p.name for p in tmp_path.iterdir()] == ["cameras.toml"]  # no temp files left


def test_good_minimal_file(tmp_path: Path) -> None:
    path = tmp_path / "cameras.toml"
    path.write_text(GOOD_TABLE)
    cam = read_cameras(path)["cam0"]
    assert cam.distortion is None and cam.width == 640
    np.testing.assert_allclose(cam.project([0.0, 0.0, 1.2]), [319.5, 239.5])


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (GOOD_TABLE + "focal = 3.0\n", ["[cam0]", "focal"]),
        (GOOD_TABLE.replace("s_y = 1.0\n", ""), ["[cam0]", "s_y", "missing"]),
        (GOOD_TABLE.replace("h = [319.5, 239.5]", "h = [319.5]"), ["[cam0]", "'h'"]),
        (GOOD_TABLE.replace("width = 640", "width = 640.5"), ["[cam0]", "'width'"]),
        (GOOD_TABLE.replace("c = -1000.0", 'c = "big"'), ["[cam0]", "'c'"]),
        (GOOD_TABLE + "distortion = [0.1, 0.2]\n", ["[cam0]", "distortion"]),
        (GOOD_TABLE.replace("[cam0]", "[cam0"), ["malformed TOML"]),
        ("", ["no camera tables"]),
    ],
)
def test_bad_cameras_toml(tmp_path: Path, text: str, words: list[str]) -> None:
    path = tmp_path / "cameras.toml"
    path.write_text(text)
    with pytest.raises(CalibrationError) as info:
        read_cameras(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(path))
    for word in words:
        assert word in msg


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(CalibrationError, match="not found") as info:
        read_cameras(path)
    assert str(path) in str(info.value)


def test_malformed_xml(tmp_path: Path) -> None:
    path = tmp_path / "config.xml"
    path.write_text("<opencv_storage><CameraMatrix>")
    with pytest.raises(CalibrationError, match="malformed XML"):
        read_cameras(path)


def _opencv_xml(K: np.ndarray, dist: np.ndarray, rvec: np.ndarray, tvec_mm: np.ndarray) -> str:
    def mat(tag: str, a: np.ndarray, rows: int, cols: int) -> str:
        data = " ".join(repr(float(v)) for v in np.ravel(a))
        head = f"<{tag} type_id='opencv-matrix'><rows>{rows}</rows><cols>{cols}</cols><dt>d</dt>"
        return f"{head}<data>{data}</data></{tag}>"

    return (
        "<?xml version='1.0'?><opencv_storage>"
        + mat("CameraMatrix", K, 3, 3)
        + mat("DistortionCoeffs", dist, 1, dist.size)
        + mat("Rotation", rvec, 3, 1)
        + mat("Translation", tvec_mm, 3, 1)
        + "</opencv_storage>"
    )


def test_opencv_xml_size_argument_and_mm(tmp_path: Path) -> None:
    K = np.array([[800.0, 0, 320], [0, 810.0, 240], [0, 0, 1]])
    dist = np.array([-0.1, 0.01, 0.001, 0.0, 0.0])
    rvec, tvec = np.array([0.1, -0.2, 0.3]), np.array([100.0, -50.0, 4000.0])
    path = tmp_path / "camA.xml"
    path.write_text(_opencv_xml(K, dist, rvec, tvec))
    with pytest.raises(CalibrationError, match="size") as info:
        read_cameras(path)
    assert str(path) in str(info.value)
    cam = read_cameras(path, size=(640, 480))["camA"]
    w = np.array([[0.1, 0.2, 0.3], [-0.3, 0.1, 0.0]])
    ref = cv2.projectPoints(w * 1000.0, rvec, tvec, K, dist)[0][:, 0]
    np.testing.assert_allclose(cam.project(w), ref, atol=1e-9)
    # missing element names the element
    path.write_text(_opencv_xml(K, dist, rvec, tvec).replace("Translation", "Shift"))
    with pytest.raises(CalibrationError, match="Translation"):
        read_cameras(path, size=(640, 480))


def _pose2sim_toml(K, dist, rvec, tvec, fisheye="false") -> str:
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in K)
    return (
        '[cam_01]\nname = "cam_01"\nsize = [ 640.0, 480.0]\n'
        f"matrix = [{rows}]\n"
        f"distortions = [{', '.join(repr(float(v)) for v in dist)}]\n"
        f"rotation = [{', '.join(repr(float(v)) for v in rvec)}]\n"
        f"translation = [{', '.join(repr(float(v)) for v in tvec)}]\n"
        f"fisheye = {fisheye}\n\n[metadata]\nadjusted = false\nerror = 0.0\n"
    )


def test_pose2sim_toml(tmp_path: Path) -> None:
    K = np.array([[800.0, 0, 320], [0, 810.0, 240], [0, 0, 1]])
    dist, rvec, tvec = (
        np.array([-0.1, 0.01, 0.001, 0.002]),
        np.array([1.2, 0.3, -0.4]),
        np.array([0.1, 0.2, 3.0]),
    )
    path = tmp_path / "Calib.toml"
    path.write_text(_pose2sim_toml(K, dist, rvec, tvec))
    cams = read_cameras(path)
    assert list(cams) == ["cam_01"]
    cam = cams["cam_01"]
    assert (cam.width, cam.height) == (640, 480)
    w = np.array([[0.1, 0.2, 0.3], [-0.3, 0.1, 0.0]])
    ref = cv2.projectPoints(w, rvec, tvec, K, dist)[0][:, 0]
    np.testing.assert_allclose(cam.project(w), ref, atol=1e-9)
    path.write_text(_pose2sim_toml(K, dist, rvec, tvec, fisheye="true"))
    with pytest.raises(CalibrationError, match="fisheye"):
        read_cameras(path)
    path.write_text(_pose2sim_toml(K, dist, rvec, tvec).replace("translation", "transl"))
    with pytest.raises(CalibrationError, match=r"\[cam_01\] missing key 'translation'"):
        read_cameras(path)


def test_caliscope_camera_array(tmp_path: Path) -> None:
    K = np.array([[900.0, 0, 620], [0, 905.0, 390], [0, 0, 1]])
    dist = [-0.3, 0.05, -0.004, 0.004, 0.07]
    R = cv2.Rodrigues(np.array([1.1, -0.4, 0.3]))[0]
    t = np.array([0.17, -0.03, 1.2])
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in K)
    rot = ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in R)
    path = tmp_path / "camera_array.toml"
    path.write_text(
        f"[cameras.0]\ncam_id = 0\nsize = [1280, 720]\nerror = 0.5\nmatrix = [{rows}]\n"
        f"distortions = {dist}\nrotation = [{rot}]\ntranslation = {t.tolist()}\n"
    )
    cams = read_cameras(path)
    assert list(cams) == ["cam_0"]  # the name of caliscope's video cam_0.mp4
    w = np.array([[0.1, 0.2, 0.3], [-0.3, 0.1, 0.0]])
    ref = cv2.projectPoints(w, cv2.Rodrigues(R)[0], t, K, np.array(dist))[0][:, 0]
    np.testing.assert_allclose(cams["cam_0"].project(w), ref, atol=1e-9)


# ------------------------------------------------------------------ real data
def _xml_values(path: Path, tag: str) -> np.ndarray:
    node = ET.parse(path).getroot().find(tag)
    assert node is not None
    return np.array([float(v) for v in node.findtext("data").split()])


def test_uu_rig_folder(shared_data: Path, tmp_path: Path) -> None:
    folder = shared_data / "multicam" / "uu_4cam"
    if not folder.is_dir():
        pytest.skip(f"{folder} not present")
    cams = read_cameras(folder)
    assert list(cams) == ["cam1", "cam2", "cam3", "cam4"]
    out = tmp_path / "cameras.toml"
    write_cameras_toml(out, cams)
    assert read_cameras(out) == cams
    w = np.array([[0.5, 1.0, 0.2], [1.5, -0.5, 1.0], [0.0, 0.0, 0.0]])
    for name, cam in cams.items():
        config = folder / name / "config.xml"
        K = _xml_values(config, "CameraMatrix").reshape(3, 3)
        dist = _xml_values(config, "DistortionCoeffs")
        rvec, tvec = _xml_values(config, "Rotation"), _xml_values(config, "Translation")
        ref = cv2.projectPoints(w * 1000.0, rvec, tvec, K, dist)[0][:, 0]
        np.testing.assert_allclose(cam.project(w), ref, rtol=0, atol=1e-8)
        assert (cam.width, cam.height) == (644, 486)  # from video.avi
        assert cam.c < 0 and cam.s_y > 0


def _pose2sim_paths(shared_data: Path) -> tuple[Path, Path, Path]:
    root = shared_data / "multicam" / "pose2sim_demo"
    qca = root / "calibration" / "Calib.qca.txt"
    toml = root / "repo_a948c20" / "Calib_qualisys.toml"
    pose = root / "repo_a948c20" / "S00_P00_T01_BalancingTrial" / "pose"
    for p in (qca, toml, pose):
        if not p.exists():
            pytest.skip(f"{p} not present")
    return qca, toml, pose


def test_qualisys_matches_pose2sim_conversion(shared_data: Path) -> None:
    qca_path, toml_path, _ = _pose2sim_paths(shared_data)
    qca, p2s = read_cameras(qca_path), read_cameras(toml_path)
    assert list(qca) == ["cam01", "cam02", "cam03", "cam04"]
    assert list(p2s) == ["cam_01", "cam_02", "cam_03", "cam_04"]
    for a, b in zip(qca.values(), p2s.values(), strict=True):
        assert (a.width, a.height) == (b.width, b.height) == (1088, 1920)
        assert np.max(np.abs(a.position - b.position)) < 1e-3
        dR = a.R_world_cam.T @ b.R_world_cam
        angle = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        assert angle < 0.01
        assert abs(a.c - b.c) < 0.1 and abs(a.s_y * a.c - b.s_y * b.c) < 0.1
        assert np.max(np.abs(a.h - b.h)) < 0.1
        # Pose2Sim divided the dimensionless coefficients by 64 as well
        np.testing.assert_allclose(a.distortion[:4] / 64, b.distortion[:4], rtol=1e-9)


def _keypoints(pose: Path, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(F, 25, K, 2) keypoints and (F, 25, K) weights: conf > 0.3 and seen in ≥ 3 cameras."""
    per_cam = []
    for name in names:
        frames = []
        for f in sorted((pose / f"{name}_json").glob("*.json")):
            people = json.loads(f.read_text())["people"]
            kps = [np.array(p["pose_keypoints_2d"], float).reshape(-1, 3) for p in people]
            frames.append(max(kps, key=lambda a: a[:, 2].mean()) if kps else np.full((25, 3), np.nan))
        per_cam.append(np.array(frames))
    kp = np.stack(per_cam, axis=-2)
    w = np.where(kp[..., 2] > 0.3, 1.0, 0.0)
    w = np.where(((w > 0).sum(-1) >= 3)[..., None], w, 0.0)
    return kp[..., :2], w


def test_qualisys_distortion_reading_by_reprojection(shared_data: Path) -> None:
    qca_path, toml_path, pose = _pose2sim_paths(shared_data)
    qca, p2s = read_cameras(qca_path), read_cameras(toml_path)
    xy, w = _keypoints(pose, list(qca))
    assert w.sum() > 1000
    medians = {}
    for label, cams in (("qca raw", qca), ("pose2sim /64", p2s)):
        err = triangulate(list(cams.values()), xy, w).reprojection_px
        medians[label] = float(np.nanmedian(err))
    assert medians["qca raw"] < medians["pose2sim /64"], medians


def test_qualisys_distortion_reading_by_checkerboard_straightness(shared_data: Path) -> None:
    """Undistorted board corners fit a homography better with the raw (not /64) coefficients."""
    from gaitfit.camera import undistort

    qca_path, _, _ = _pose2sim_paths(shared_data)
    folder = qca_path.parent / "intrinsics"
    qca = read_cameras(qca_path)
    board = np.array([[i, j] for j in range(7) for i in range(4)], float)
    for name, cam in qca.items():
        images = sorted((folder / f"int_{name}_img").glob("*.jpg"))[:3]
        if not images:
            pytest.skip(f"no intrinsic images for {name} in {folder}")
        K = cam.to_opencv()[0]
        rms = {"raw": [], "/64": []}
        for image in images:
            gray = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
            found, corners = cv2.findChessboardCorners(gray, (4, 7))
            if not found:
                continue
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
            corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit).reshape(-1, 2)
            uv_d = (corners - K[:2, 2]) / np.diag(K)[:2]
            for label, dist in (("raw", cam.distortion), ("/64", cam.distortion / 64)):
                px = undistort(uv_d, dist) * np.diag(K)[:2] + K[:2, 2]
                H, _ = cv2.findHomography(board, px, 0)
                fit = cv2.perspectiveTransform(board[None], H)[0]
                rms[label].append(np.sqrt(np.mean(np.sum((fit - px) ** 2, axis=1))))
        assert rms["raw"], f"no board found for {name}"
        assert np.mean(rms["raw"]) < np.mean(rms["/64"]), (name, rms)


def test_cameras_toml_gets_the_permissions_of_an_ordinary_file(tmp_path):
    """It was written through mkstemp, 0600: a lab's other accounts could not read the calibration."""
    import os
    import stat

    from gaitfit.camera import Camera, write_cameras_toml

    cam = Camera.looking_at("cam0", [0.0, -4.0, 1.0], [0.0, 0.0, 0.9], 800.0, 640, 480)
    old = os.umask(0o022)
    try:
        write_cameras_toml(tmp_path / "cameras.toml", {"cam0": cam})
        open(tmp_path / "plain.txt", "w").close()
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "cameras.toml").stat().st_mode)
    assert mode == stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode) == 0o644
