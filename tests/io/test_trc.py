from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from gaitfit.errors import InputError
from gaitfit.io import BODY_25B, read_trc, trc_to_z_up, write_trc, z_up_to_trc

POSE2SIM = "multicam/pose2sim_demo/repo_a948c20"
TRIAL = f"{POSE2SIM}/S00_P00_T01_BalancingTrial"
FEET = ["RHeel", "LHeel", "RBigToe", "LBigToe", "RSmallToe", "LSmallToe"]

HEADER = (
    "PathFileType\t4\t(X/Y/Z)\tx.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
    "\tOrigNumFrames\n"
    "100\t100\t3\t2\t{units}\t100\t1\t3\n"
    "Frame#\tTime\tA\t\t\tB\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
)


def test_write_read_roundtrip(tmp_path):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-2, 2, (7, 3, 3))
    pts[2, 1] = np.nan
    path = write_trc(tmp_path / "t.trc", ["RHeel", "LHeel", "Head"], pts, 60.0, first_frame=1)
    data = read_trc(path)
    assert data.markers == ("RHeel", "LHeel", "Head")
    assert data.rate_hz == 60.0 and data.units == "m"
    np.testing.assert_array_equal(data.frame_numbers, np.arange(1, 8))
    np.testing.assert_allclose(data.time_s, np.arange(7) / 60.0, atol=1e-9)
    np.testing.assert_allclose(data.points, pts, atol=6e-7, equal_nan=True)
    assert np.isnan(data.points[2, 1]).all()
    np.testing.assert_allclose(data.marker("Head"), pts[:, 2], atol=6e-7)
    assert not data.points.flags.writeable
    assert not list(tmp_path.glob(".*.tmp"))


@settings(max_examples=25, deadline=None)
@given(
    hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=3, max_dims=3, min_side=1, max_side=4).map(lambda s: (s[0], s[1], 3)),
        elements=st.one_of(st.floats(-1e3, 1e3), st.just(np.nan)),
    ),
    st.floats(1, 1000),
    st.integers(0, 10**6),
)
def test_roundtrip_property(tmp_path_factory, pts, rate, first):
    path = tmp_path_factory.mktemp("trc") / "p.trc"
    names = [f"m{i}" for i in range(pts.shape[1])]
    data = read_trc(write_trc(path, names, pts, rate, first_frame=first))
    assert data.points.shape == pts.shape
    np.testing.assert_allclose(data.points, pts, atol=6e-7, equal_nan=True)
    assert data.frame_numbers[0] == first
    assert data.rate_hz == pytest.approx(rate, rel=1e-5)


def test_millimetres_spaces_blank_line_and_missing_values(tmp_path):
    text = HEADER.format(units="mm").replace("PathFileType\t4", "PathFileType  4") + "\n"
    text += "1\t0.00\t1000\t2000\t3000\t4\t5\t6\n"
    text += "2\t0.01\t\t\t\t4\tnan\t6\n"  # empty cells and nan: missing
    text += "3\t0.02\t1\t2\t3\n"  # trailing cells missing
    path = tmp_path / "mm.trc"
    path.write_text(text)
    data = read_trc(path)
    assert data.units == "mm"
    np.testing.assert_allclose(data.points[0], [[1, 2, 3], [0.004, 0.005, 0.006]])
    assert np.isnan(data.points[1, 0]).all() and np.isnan(data.points[1, 1, 1])
    assert np.isnan(data.points[2, 1]).all()
    np.testing.assert_allclose(data.time_s, [0, 0.01, 0.02])


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("hello\n", "not a TRC file"),
        (HEADER.format(units="furlong") + "1\t0\t1\t2\t3\t4\t5\t6\n", "Units"),
        (HEADER.format(units="m"), "no data rows"),
        (HEADER.format(units="m") + "1\t0\t1\t2\tx\t4\t5\t6\n", "line 6"),
        (HEADER.format(units="m") + "1\t0\t1\t2\t3\t4\t5\t6\t7\n", "line 6 has 9 values"),
        (HEADER.format(units="m").replace("100\t100", "fast\tfast"), "DataRate"),
        (
            HEADER.format(units="m").replace("\tB\t", "\tA\t") + "1\t0\t1\t2\t3\t4\t5\t6\n",
            "repeated",
        ),
    ],
)
def test_bad_files(tmp_path, text, problem):
    path = tmp_path / "bad.trc"
    path.write_text(text)
    with pytest.raises(InputError, match=problem) as exc:
        read_trc(path)
    assert str(path) in str(exc.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_trc(tmp_path / "none.trc")


def test_write_checks_arguments(tmp_path):
    with pytest.raises(InputError, match="points"):
        write_trc(tmp_path / "a.trc", ["a"], np.zeros((3, 2, 3)), 60)
    with pytest.raises(InputError, match="markers"):
        write_trc(tmp_path / "a.trc", ["a", "a"], np.zeros((3, 2, 3)), 60)
    with pytest.raises(InputError, match="markers"):
        write_trc(tmp_path / "a.trc", ["a\tb"], np.zeros((3, 1, 3)), 60)
    with pytest.raises(InputError, match="rate_hz"):
        write_trc(tmp_path / "a.trc", ["a"], np.zeros((3, 1, 3)), 0)
    with pytest.raises(InputError, match="time_s"):
        write_trc(tmp_path / "a.trc", ["a"], np.zeros((3, 1, 3)), 60, time_s=[0, 1])
    assert not list(tmp_path.iterdir())


@given(hnp.arrays(np.float64, (4, 3), elements=st.floats(-10, 10)))
def test_axis_conversion_is_a_rotation_and_inverts(pts):
    np.testing.assert_array_equal(z_up_to_trc(trc_to_z_up(pts)), pts)
    np.testing.assert_array_equal(trc_to_z_up(pts)[:, 2], pts[:, 1])  # TRC Y is up
    perm = trc_to_z_up(np.eye(3))
    assert np.linalg.det(perm) == pytest.approx(1.0)


# --- real data -----------------------------------------------------------------------------------


def _trc(shared_data, rel):
    path = shared_data / rel
    if not path.is_file():
        pytest.skip(f"Pose2Sim demo TRC not found at {path}")
    return read_trc(path)


@pytest.mark.parametrize(
    ("name", "n_markers"),
    [
        ("S00_P00_T01_BalancingTrial_0-100.trc", 21),
        ("S00_P00_T01_BalancingTrial_0-100_filt_butterworth.trc", 21),
        ("S00_P00_T01_BalancingTrial_0-100_filt_butterworth_LSTM.trc", 64),
    ],
)
def test_pose2sim_demo_trc(shared_data, name, n_markers):
    data = _trc(shared_data, f"{TRIAL}/pose-3d/{name}")
    assert data.points.shape == (100, n_markers, 3)
    assert data.rate_hz == 60.0 and data.units == "m"
    np.testing.assert_array_equal(data.frame_numbers, np.arange(1, 101))
    np.testing.assert_allclose(data.time_s, data.frame_numbers / 60.0, atol=1e-6)
    assert np.isfinite(data.points).all()
    assert data.markers[:3] == ("RHip", "RKnee", "RAnkle")


def test_pose2sim_static_trial_feet_on_floor_when_z_up(shared_data):
    data = _trc(shared_data, f"{POSE2SIM}/S00_P00_T00_StaticTrial/pose-3d/S00_P00_T00_StaticTrial_0-12.trc")
    world = trc_to_z_up(data.points)
    feet = np.stack([world[:, data.markers.index(m)] for m in FEET], axis=1)
    head = world[:, data.markers.index("Head")]
    assert (feet[..., 2] > 0.0).all() and (feet[..., 2] < 0.06).all()  # toes 3 cm, heels 5 cm
    assert (head[:, 2] > 1.4).all()


def test_pose2sim_trc_reprojects_onto_keypoints(shared_data):
    """Z-up points from trc_to_z_up project onto the 2D keypoints with the demo calibration."""
    rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    calib_path = shared_data / POSE2SIM / "Calib_qualisys.toml"
    if not calib_path.is_file():
        pytest.skip(f"Pose2Sim calibration not found at {calib_path}")
    calib = tomllib.loads(calib_path.read_text())
    data = _trc(shared_data, f"{TRIAL}/pose-3d/S00_P00_T01_BalancingTrial_0-100.trc")
    world = trc_to_z_up(data.points)
    pairs = {
        f"{side.upper()}{joint.capitalize()}": f"{joint}_{side}"
        for side in "rl"
        for joint in ("hip", "knee", "ankle", "heel")
    }
    for cam in ("01", "02", "03", "04"):
        c = calib[f"cam_{cam}"]
        r = rotation.from_rotvec(c["rotation"]).as_matrix()
        k = np.array(c["matrix"])
        errors = []
        for frame in range(0, 100, 10):  # TRC row i (Frame# i+1) is JSON frame i
            doc = json.loads(
                (shared_data / TRIAL / f"pose/cam{cam}_json/cam{cam}.{frame:04d}.json").read_text()
            )
            people = [np.reshape(p["pose_keypoints_2d"], (25, 3)) for p in doc["people"]]
            for marker, joint in pairs.items():
                cam_xyz = r @ world[frame, data.markers.index(marker)] + c["translation"]
                uv = (k @ (cam_xyz / cam_xyz[2]))[:2]
                found = [p[BODY_25B[joint], :2] for p in people if p[BODY_25B[joint], 2] > 0.3]
                if found:
                    errors.append(min(np.linalg.norm(f - uv) for f in found))
        assert np.median(errors) < 30.0, (cam, np.median(errors))  # px, 1088 x 1920 images
