from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gaitfit.errors import InputError, KeypointError
from gaitfit.io import (
    BODY_25,
    BODY_25B,
    LAYOUTS,
    choose_person,
    detect_layout,
    frame_number,
    layout_indices,
    match_cameras,
    read_keypoints_dir,
    read_openpose_folder,
)

POSE2SIM_TRIAL = "multicam/pose2sim_demo/repo_a948c20/S00_P00_T01_BalancingTrial"

# An upright person facing the camera, image coordinates (px, y down); the subject's right side
# appears on the image's left.
_STICK = {
    "head_top": (0, -90), "nose": (0, -70), "eye_r": (-6, -75), "eye_l": (6, -75),
    "ear_r": (-12, -72), "ear_l": (12, -72), "upper_neck": (0, -55), "neck": (0, -45),
    "shoulder_r": (-30, -45), "shoulder_l": (30, -45), "elbow_r": (-35, -10),
    "elbow_l": (35, -10), "wrist_r": (-38, 20), "wrist_l": (38, 20), "mid_hip": (0, 30),
    "hip_r": (-15, 30), "hip_l": (15, 30), "knee_r": (-16, 95), "knee_l": (16, 95),
    "ankle_r": (-17, 160), "ankle_l": (17, 160), "heel_r": (-17, 170), "heel_l": (17, 170),
    "toe_r": (-22, 175), "toe_l": (22, 175), "small_toe_r": (-30, 173),
    "small_toe_l": (30, 173),
}  # fmt: skip


def person(layout: str, offset=(500.0, 400.0), scale=1.0, conf=0.8, rng=None) -> np.ndarray:
    """One person's (25, 3) keypoints in the given layout."""
    out = np.zeros((25, 3))
    for name, idx in LAYOUTS[layout].items():
        xy = np.array(_STICK[name], dtype=float) * scale + offset
        if rng is not None:
            xy += rng.normal(0, 2, 2)
        out[idx] = (*xy, conf)
    return out


def write_frame(path: Path, people) -> None:
    doc = {
        "version": 1.3,
        "people": [
            {"person_id": [-1], "pose_keypoints_2d": np.asarray(p).reshape(-1).tolist()} for p in people
        ],
    }
    path.write_text(json.dumps(doc))


def make_folder(folder: Path, layout: str, n=5, pattern="cam01.{:04d}.json", seed=0) -> Path:
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        write_frame(folder / pattern.format(i), [person(layout, offset=(400 + 5 * i, 300), rng=rng)])
    return folder


# --- layouts -------------------------------------------------------------------------------------


def test_layouts_cover_the_leg_joints():
    legs = "hip_l knee_l ankle_l heel_l toe_l hip_r knee_r ankle_r heel_r toe_r".split()
    for layout in LAYOUTS.values():
        assert set(legs) <= set(layout)
        assert sorted(layout.values()) == list(range(25))
    assert [BODY_25[n] for n in legs] == [12, 13, 14, 21, 19, 9, 10, 11, 24, 22]
    assert [BODY_25B[n] for n in legs] == [11, 13, 15, 21, 19, 12, 14, 16, 24, 22]
    assert BODY_25["mid_hip"] == 8 and BODY_25["neck"] == 1 and "neck" not in BODY_25B
    with pytest.raises(TypeError):
        BODY_25["hip_l"] = 0  # type: ignore[index]
    assert layout_indices("BODY_25", ["small_toe_r", "nose"]).tolist() == [23, 0]
    with pytest.raises(InputError, match="pelvis"):
        layout_indices("BODY_25", ["pelvis"])


@pytest.mark.parametrize("layout", ["BODY_25", "BODY_25B"])
def test_auto_layout_detected(tmp_path, layout, caplog):
    folder = make_folder(tmp_path / "cam01_json", layout)
    with caplog.at_level(logging.INFO, logger="gaitfit.io.keypoints"):
        seq = read_openpose_folder(folder)
    assert seq.layout == layout
    assert layout in caplog.text


def test_detect_layout_tolerates_missing_feet_and_lying_person():
    rng = np.random.default_rng(1)
    p = person("BODY_25", rng=rng)
    p[19:25] = (np.nan, np.nan, 0)  # no feet: the neck test alone decides
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    lying = person("BODY_25B", rng=rng)
    lying[:, :2] = lying[:, :2] @ rot.T  # rotated by 90°: the tests do not assume uprightness
    assert detect_layout([p[None]]) == "BODY_25"
    assert detect_layout([lying[None]]) == "BODY_25B"


def test_detect_layout_undecidable():
    with pytest.raises(KeypointError, match="cannot tell"):
        detect_layout([np.zeros((0, 25, 3))], "somewhere")
    mixed = [person("BODY_25")[None], person("BODY_25B")[None]]
    with pytest.raises(KeypointError, match="somewhere"):
        detect_layout(mixed, "somewhere")


# --- reading -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "number"),
    [
        ("cam01.0012.json", 12),
        ("000000000012_keypoints.json", 12),
        ("Static_cam_01.00000.json", 0),
        ("run3_cam2_000105_keypoints.json", 105),
    ],
)
def test_frame_number(name, number):
    assert frame_number(name) == number


def test_frame_number_needs_digits():
    with pytest.raises(KeypointError, match="frame number"):
        frame_number("keypoints.json")


@given(st.lists(st.integers(0, 10**9), min_size=1, max_size=5, unique=True))
def test_frame_number_roundtrip(numbers):
    for n in numbers:
        assert frame_number(f"{n:012d}_keypoints.json") == n
        assert frame_number(f"cam07.{n:04d}.json") == n


def test_frames_sorted_by_number_and_missing_points(tmp_path):
    folder = tmp_path / "cam"
    folder.mkdir()
    p = person("BODY_25B")
    p[3] = (0, 0, 0)  # OpenPose's "not found"
    for n in (10, 2, 100):  # unpadded names sort wrongly as strings
        write_frame(folder / f"{n}_keypoints.json", [p, person("BODY_25B", offset=(900, 400))])
    write_frame(folder / "3_keypoints.json", [])
    seq = read_openpose_folder(folder, layout="BODY_25B")
    assert seq.frames == (2, 3, 10, 100)
    assert seq.camera == "cam" and seq.source == folder and len(seq) == 4
    assert [a.shape for a in seq.people] == [(2, 25, 3), (0, 25, 3), (2, 25, 3), (2, 25, 3)]
    first = seq.people[0]
    assert np.isnan(first[0, 3, :2]).all() and first[0, 3, 2] == 0
    assert np.isfinite(first[1]).all()
    assert not first.flags.writeable
    j = seq.joints(0, 1, ["hip_l", "heel_r"])
    assert j.shape == (2, 3)
    np.testing.assert_allclose(j[0, :2], np.array(_STICK["hip_l"]) + (900, 400))
    assert seq.joints(seq.index_of(10), 0, ["ear_l"])[0, 2] == 0  # index 3 = LEar in BODY_25B
    with pytest.raises(InputError, match="person"):
        seq.joints(1, 0, ["hip_l"])
    with pytest.raises(InputError, match="frame 7"):
        seq.index_of(7)


def test_truncated_json_names_file(tmp_path):
    folder = make_folder(tmp_path / "cam01_json", "BODY_25")
    bad = folder / "cam01.0003.json"
    bad.write_text(bad.read_text()[:120])
    with pytest.raises(KeypointError) as exc:
        read_openpose_folder(folder)
    msg = str(exc.value)
    assert str(bad) in msg and "not valid JSON" in msg and "\n" not in msg


@pytest.mark.parametrize("n_values", [0, 54, 74, 135])
def test_wrong_length(tmp_path, n_values):
    folder = make_folder(tmp_path / "c", "BODY_25")
    bad = folder / "cam01.0001.json"
    bad.write_text(json.dumps({"people": [{"pose_keypoints_2d": [1.0] * n_values}]}))
    with pytest.raises(KeypointError, match=rf"cam01\.0001\.json: people\[0\].*{n_values} values"):
        read_openpose_folder(folder, layout="BODY_25")


@pytest.mark.parametrize(
    "content",
    ['{"version": 1.3}', "[1, 2]", '{"people": [{"pose_keypoints_2d": ["a"]}]}', "\xff\xfe"],
)
def test_malformed_files(tmp_path, content):
    (tmp_path / "0.json").write_bytes(content.encode("latin-1"))
    with pytest.raises(KeypointError, match="0.json"):
        read_openpose_folder(tmp_path, layout="BODY_25")


@pytest.mark.parametrize(
    ("content", "why"),
    [
        ('{"people": [{"pose_keypoints_2d": [' + "9" * 5000 + "]}]}", "a number with more than 4300 digits"),
        ('{"people": [{"pose_keypoints_2d": [' + ",".join(["1"] * 3 + ["9" * 400] + ["1"] * 71) + "]}]}",
         r"people\[0\].pose_keypoints_2d holds a number out of range"),
        ('{"people": ' + "[" * 100_000 + "]" * 100_000 + "}", "nested too deep"),
        ('{"people": [{"pose_keypoints_2d": [' + ",".join(["1"] * 3 + ["1e308"] + ["1"] * 71) + "]}]}",
         r"people\[0\] keypoint 1: \[1e\+308, 1\.0\] is no pixel position"),  # overflowed in the layout vote
    ],
)  # fmt: skip
def test_hostile_json_is_one_line_naming_the_file(tmp_path, content, why):
    folder = make_folder(tmp_path / "c", "BODY_25")
    (folder / "cam01.0001.json").write_text(content)
    with pytest.raises(KeypointError, match=rf"cam01\.0001\.json: .*{why}"):
        read_openpose_folder(folder, layout="BODY_25")


def test_odd_file_names_and_nobody_detected(tmp_path):
    folder = make_folder(tmp_path / "c", "BODY_25")
    huge = folder / ("cam01." + "1" * 23 + ".json")
    write_frame(huge, [person("BODY_25")])
    with pytest.raises(KeypointError, match=f"frame number {'1' * 23} in the file name is too large"):
        read_openpose_folder(folder, layout="BODY_25")
    huge.unlink()
    (folder / "cam01.0099.json").mkdir()
    with pytest.raises(KeypointError, match=r"cam01\.0099\.json: is a folder"):
        read_openpose_folder(folder, layout="BODY_25")
    empty = tmp_path / "kp" / "cam01"
    empty.mkdir(parents=True)
    for f in range(3):
        (empty / f"cam01.{f:04d}.json").write_text('{"version": 1.3, "people": []}')
    with pytest.raises(KeypointError, match="no person was detected in any of its keypoint files"):
        read_keypoints_dir(tmp_path / "kp")


def test_duplicate_frame_numbers(tmp_path):
    make_folder(tmp_path, "BODY_25", n=2)
    write_frame(tmp_path / "other_0001.json", [person("BODY_25")])
    with pytest.raises(KeypointError, match="frame number 1"):
        read_openpose_folder(tmp_path)


def test_empty_folder_and_bad_layout(tmp_path):
    with pytest.raises(KeypointError, match=str(tmp_path)):
        read_openpose_folder(tmp_path)
    with pytest.raises(KeypointError, match="not a folder"):
        read_openpose_folder(tmp_path / "nope")
    with pytest.raises(InputError, match="layout"):
        read_openpose_folder(tmp_path, layout="COCO")


def test_read_keypoints_dir(tmp_path):
    make_folder(tmp_path / "cam02_json", "BODY_25", pattern="cam02.{:04d}.json")
    make_folder(tmp_path / "cam01_json", "BODY_25", n=3)
    (tmp_path / "notes").mkdir()  # no JSON: skipped
    seqs = read_keypoints_dir(tmp_path)
    assert list(seqs) == ["cam01_json", "cam02_json"]
    assert {s.layout for s in seqs.values()} == {"BODY_25"}
    assert seqs["cam01_json"].frames == (0, 1, 2)


def test_read_keypoints_dir_without_json(tmp_path):
    (tmp_path / "cam01").mkdir()
    with pytest.raises(KeypointError, match="no sub-folder"):
        read_keypoints_dir(tmp_path)


# --- camera matching -----------------------------------------------------------------------------


def test_match_cameras_exact_normalised_order():
    mapping, how = match_cameras(["cam01_json", "cam02_json"], ["cam_02", "cam_01"])
    assert mapping == {"cam01_json": "cam_01", "cam02_json": "cam_02"}
    assert set(how.values()) == {"normalised"}
    mapping, how = match_cameras(["cam1", "Cam_02_keypoints"], ["cam1", "cam02"])
    assert mapping == {"cam1": "cam1", "Cam_02_keypoints": "cam02"}
    assert how == {"cam1": "exact", "Cam_02_keypoints": "normalised"}
    mapping, how = match_cameras(["right", "left"], ["b", "a"])
    assert mapping == {"left": "a", "right": "b"} and set(how.values()) == {"order"}
    mapping, how = match_cameras(["cam01_json", "side"], ["cam_1", "front"])
    assert mapping == {"cam01_json": "cam_1", "side": "front"}
    assert how == {"cam01_json": "normalised", "side": "order"}


def test_match_cameras_fewer_folders_than_cameras():
    mapping, _ = match_cameras(["cam03_json"], ["cam_01", "cam_02", "cam_03"])
    assert mapping == {"cam03_json": "cam_03"}


def test_match_cameras_ambiguous_normalisation_fails():
    with pytest.raises(KeypointError, match="ambiguous"):
        match_cameras(["cam1", "cam01"], ["cam_1", "cam_2"])
    with pytest.raises(KeypointError, match="ambiguous"):
        match_cameras(["cam1_json"], ["cam_1", "cam01"])


def test_match_cameras_fails():
    with pytest.raises(KeypointError, match="cannot match"):
        match_cameras(["a", "b", "c"], ["x", "y"])
    with pytest.raises(KeypointError, match="repeated"):
        match_cameras(["a", "a"], ["x", "y"])


# --- choosing the person -------------------------------------------------------------------------


def test_choose_person_with_prediction():
    idx = layout_indices("BODY_25B", ["hip_l", "knee_l", "ankle_l", "hip_r", "knee_r"])
    near = person("BODY_25B", offset=(300, 400), conf=0.3)
    far = person("BODY_25B", offset=(900, 400), conf=0.9)
    people = np.stack([far, near])
    predicted = near[idx, :2] + 10.0
    predicted[0] = np.nan  # unknown predictions are ignored
    assert choose_person(people, predicted, idx) == 1
    assert choose_person(people, None, idx) == 0  # highest confidence
    people[1, idx[1:], 2] = 0.05  # near person's shared joints below min_confidence
    people[1, idx[1:], :2] = np.nan
    assert choose_person(people, predicted, idx) == 0


def test_choose_person_none():
    idx = np.array([11, 12])
    assert choose_person(np.zeros((0, 25, 3)), None, idx) is None
    empty = np.full((2, 25, 3), np.nan)
    empty[..., 2] = 0
    assert choose_person(empty, np.zeros((2, 2)), idx) is None
    with pytest.raises(InputError, match="predicted"):
        choose_person(person("BODY_25")[None], np.zeros((3, 2)), idx)


# --- real data -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pose2sim_keypoints(shared_data):
    folder = shared_data / POSE2SIM_TRIAL / "pose"
    if not folder.is_dir():
        pytest.skip(f"Pose2Sim demo keypoints not found at {folder}")
    return read_keypoints_dir(folder)


def test_pose2sim_demo_keypoints(pose2sim_keypoints):
    seqs = pose2sim_keypoints
    assert list(seqs) == ["cam01_json", "cam02_json", "cam03_json", "cam04_json"]
    for seq in seqs.values():
        assert seq.layout == "BODY_25B"
        assert seq.frames == tuple(range(100))
        assert all(a.shape[1:] == (25, 3) for a in seq.people)
    assert max(a.shape[0] for a in seqs["cam01_json"].people) >= 2
    assert all(a.shape[0] == 2 for a in seqs["cam02_json"].people)
    mapping, _ = match_cameras(list(seqs), ["cam_01", "cam_02", "cam_03", "cam_04"])
    assert mapping["cam03_json"] == "cam_03"


def test_pose2sim_demo_subject_is_tallest(pose2sim_keypoints):
    # cam01/cam02 also see a second, distant person; the subject has the most confident legs
    seq = pose2sim_keypoints["cam02_json"]
    idx = layout_indices("BODY_25B", ["hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r"])
    chosen = choose_person(seq.people[0], None, idx)
    assert chosen is not None
    heights = [np.nanmax(p[:, 1]) - np.nanmin(p[:, 1]) for p in seq.people[0]]
    assert chosen == int(np.argmax(heights))
