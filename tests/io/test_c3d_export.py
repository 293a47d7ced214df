"""trial.c3d export (joint centres, PiG-like angles, events) and write_exports of the results folder."""

from __future__ import annotations

import math

import ezc3d
import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model, parse_model
from gaitfit.errors import InputError
from gaitfit.io.bvh import read_bvh_angles
from gaitfit.io.c3d import pig_angles, read_results_c3d, write_results_c3d
from gaitfit.io.exports import EXPORT_FILES, fill_gaps, write_exports
from gaitfit.io.mocap import _c3d_events
from gaitfit.io.opensim import read_mot
from gaitfit.io.results import JOINT_NAMES
from gaitfit.io.trc import read_trc, trc_to_z_up

LEGS = load_model("legs")

FPS = 100.0


def _trial(rng, n=12):
    joints = {name: rng.uniform(-1.5, 1.5, (n, 3)) for name in JOINT_NAMES}
    joints["knee_l"][3] = np.nan
    angles = {"LHipAngles": rng.uniform(-40, 40, (n, 3)), "RKneeAngles": rng.uniform(0, 60, (n, 3))}
    angles["LHipAngles"][5, 1] = np.nan
    events = [("r", "toe_off", 31.25, 31.25 / FPS), ("l", "heel_strike", 27.5, 27.5 / FPS)]
    return joints, angles, events


def test_roundtrip(tmp_path):
    joints, angles, events = _trial(np.random.default_rng(1))
    path = write_results_c3d(
        tmp_path / "trial.c3d", fps=FPS, first_frame=25, joints=joints, angles=angles, events=events
    )
    assert [p.name for p in tmp_path.iterdir()] == ["trial.c3d"]  # no temporary file left
    r = read_results_c3d(path)
    assert r["fps"] == FPS and r["first_frame"] == 25
    assert list(r["joints"]) == list(JOINT_NAMES) and list(r["angles"]) == list(angles)
    for name, v in joints.items():  # float32 in mm: better than 1 µm
        np.testing.assert_allclose(r["joints"][name], v, atol=1e-6, equal_nan=True)
    # a point is missing as a whole: one nan component makes the frame a gap
    assert np.isnan(r["joints"]["knee_l"][3]).all() and np.isfinite(r["joints"]["knee_l"][4]).all()
    expect = angles["LHipAngles"].copy()
    expect[5] = np.nan
    np.testing.assert_allclose(r["angles"]["LHipAngles"], expect, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(r["angles"]["RKneeAngles"], angles["RKneeAngles"], atol=1e-4)
    assert [(s, e) for s, e, _, _ in r["events"]] == [("l", "heel_strike"), ("r", "toe_off")]
    np.testing.assert_allclose([e[2] for e in r["events"]], [27.5, 31.25], atol=1e-3)
    np.testing.assert_allclose([e[3] for e in r["events"]], [0.275, 0.3125], atol=1e-6)


def test_file_layout_is_vicon_like(tmp_path):
    joints, angles, events = _trial(np.random.default_rng(2))
    path = write_results_c3d(
        tmp_path / "t.c3d", fps=FPS, first_frame=25, joints=joints, angles=angles, events=events
    )
    c = ezc3d.c3d(str(path))
    p = c["parameters"]
    assert p["POINT"]["UNITS"]["value"] == ["mm"]
    assert p["POINT"]["ANGLES"]["value"] == ["LHipAngles", "RKneeAngles"]
    assert p["POINT"]["ANGLE_UNITS"]["value"] == ["deg"]
    assert p["POINT"]["RATE"]["value"][0] == FPS
    assert c["header"]["points"]["first_frame"] == 25  # ezc3d counts from 0: c3d frame 26
    assert list(p["TRIAL"]["ACTUAL_START_FIELD"]["value"]) == [26, 0]
    assert p["TRIAL"]["ACTUAL_START_FIELD"]["type"] == ezc3d.ezc3d.INT
    # the gap is a c3d gap: residual −1 (and zeros), not nan written as numbers
    k = p["POINT"]["LABELS"]["value"].index("knee_l")
    assert c["data"]["meta_points"]["residuals"][0, k, 3] == -1.0
    assert c["data"]["meta_points"]["residuals"][0, k, 4] == 0.0
    ev = p["EVENT"]
    assert ev["USED"]["value"][0] == 2 and ev["USED"]["type"] == ezc3d.ezc3d.INT
    assert ev["CONTEXTS"]["value"] == ["Left", "Right"]
    assert ev["LABELS"]["value"] == ["Foot Strike", "Foot Off"]
    assert ev["TIMES"]["value"].shape == (2, 2)
    np.testing.assert_allclose(ev["TIMES"]["value"], [[0, 0], [0.275, 0.3125]], atol=1e-7)
    assert list(ev["ICON_IDS"]["value"]) == [1, 2] and ev["ICON_IDS"]["type"] == ezc3d.ezc3d.INT
    # our mocap reader of Vicon files reads the events, frames counted from the first data frame
    got = _c3d_events(p, FPS)
    assert [(e.side, e.event) for e in got] == [("l", "heel_strike"), ("r", "toe_off")]
    np.testing.assert_allclose([e.frame for e in got], [27.5 - 25, 31.25 - 25], atol=1e-3)


def test_event_times_in_minutes_and_large_first_frame(tmp_path):
    j = {"hip_l": np.zeros((3, 3))}
    frame = 40000 + 1.5  # 400 s: 6 minutes 40 s
    path = write_results_c3d(
        tmp_path / "t.c3d", fps=FPS, first_frame=40000, joints=j, angles={},
        events=[("l", "toe_off", frame, frame / FPS)],
    )  # fmt: skip
    t = ezc3d.c3d(str(path))["parameters"]["EVENT"]["TIMES"]["value"]
    assert t[0, 0] == 6.0 and t[1, 0] == pytest.approx(40.015, abs=1e-5)
    r = read_results_c3d(path)
    assert r["first_frame"] == 40000 and "ANGLES" not in ezc3d.c3d(str(path))["parameters"]["POINT"]
    assert r["events"][0][2] == pytest.approx(frame, abs=1e-3)


def test_write_errors_leave_existing_file(tmp_path):
    joints, angles, events = _trial(np.random.default_rng(3))
    dest = tmp_path / "t.c3d"
    dest.write_bytes(b"old")
    bad = [
        dict(joints={"hip_l": np.zeros((4, 2))}, angles={}, events=()),
        dict(joints={"hip_l": np.zeros((4, 3))}, angles={"LHipAngles": np.zeros((5, 3))}, events=()),
        dict(joints={"hip l": np.zeros((4, 3))}, angles={}, events=()),
        dict(joints=joints, angles=angles, events=[("x", "toe_off", 1.0, 0.01)]),
        dict(joints=joints, angles=angles, events=[("l", "toe_off", 1.0, 0.5)]),  # time ≠ frame/fps
        dict(joints=joints, angles=angles, events=[("l", "toe_off", math.nan, math.nan)]),
        dict(joints={}, angles={}, events=()),
    ]
    for kw in bad:
        with pytest.raises(InputError):
            write_results_c3d(dest, fps=FPS, first_frame=0, **kw)
    with pytest.raises(InputError, match="fps"):
        write_results_c3d(dest, fps=0.0, first_frame=0, joints=joints, angles={})
    with pytest.raises(InputError, match="first_frame"):
        write_results_c3d(dest, fps=FPS, first_frame=-1, joints=joints, angles={})
    with pytest.raises(InputError, match="does not exist"):
        write_results_c3d(tmp_path / "no" / "t.c3d", fps=FPS, first_frame=0, joints=joints, angles={})
    assert dest.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["t.c3d"]


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="missing.c3d: no such file"):
        read_results_c3d(tmp_path / "missing.c3d")
    junk = tmp_path / "junk.c3d"
    junk.write_bytes(b"this is not a c3d file at all" * 40)
    with pytest.raises(InputError, match="junk.c3d") as exc:
        read_results_c3d(junk)
    assert "\n" not in str(exc.value)
    joints, angles, events = _trial(np.random.default_rng(4))
    good = write_results_c3d(tmp_path / "good.c3d", fps=FPS, first_frame=0, joints=joints, angles=angles)
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(good.read_bytes()[:700])
    with pytest.raises(InputError, match="cut.c3d"):
        read_results_c3d(cut)


def test_pig_angles_mapping():
    n = 4
    v = {
        "hip_flex_l": np.full(n, 30.0), "hip_add_l": np.full(n, 5.0), "knee_flex_l": np.full(n, 60.0),
        "ankle_flex_l": np.full(n, -10.0), "hip_flex_r": np.full(n, -10.0), "hip_add_r": np.full(n, -3.0),
        "knee_flex_r": np.full(n, 8.0), "ankle_flex_r": np.full(n, 12.0),
        # walking towards −x (the pelvis travels 1.2 m), heading 175°: the pelvis is turned 5°
        # clockwise from the progression, i.e. its left side forwards
        "pelvis_tx": np.linspace(0.0, -1.2, n), "pelvis_ty": np.zeros(n), "pelvis_rz": np.full(n, 175.0),
    }  # fmt: skip
    a = pig_angles(LEGS, v)
    assert list(a) == ["LPelvisAngles", "LHipAngles", "LKneeAngles", "LAnkleAngles",
                       "RPelvisAngles", "RHipAngles", "RKneeAngles", "RAnkleAngles"]  # fmt: skip
    np.testing.assert_allclose(a["LHipAngles"][0], [30, 5, 0])
    np.testing.assert_allclose(a["LKneeAngles"][0], [60, 0, 0])
    np.testing.assert_allclose(a["LAnkleAngles"][0], [-10, 0, 0])
    np.testing.assert_allclose(a["RHipAngles"][0], [-10, -3, 0])
    np.testing.assert_allclose(a["RAnkleAngles"][0], [12, 0, 0])
    np.testing.assert_allclose(a["LPelvisAngles"][0], [0, 0, 5.0])
    np.testing.assert_allclose(a["RPelvisAngles"][0], [0, 0, -5.0])
    # standing still: the heading fixes the progression; an explicit one overrides it
    still = {"pelvis_rz": np.array([-93.0, -95.0])}
    np.testing.assert_allclose(pig_angles(LEGS, still)["RPelvisAngles"][:, 2], [-3.0, -5.0])
    turned = pig_angles(LEGS, still, progression_deg=0.0)
    np.testing.assert_allclose(turned["RPelvisAngles"][:, 2], [-93, -95])
    # the wide model: obliquity + = left up, hip rotation + = internal, for each side
    wide = pig_angles(
        load_model("legs_obliquity"),
        {"pelvis_obliquity": [4.0], "hip_rot_l": [7.0], "hip_rot_r": [-2.0], "pelvis_rz": [0]},
    )
    np.testing.assert_allclose(wide["LPelvisAngles"][0], [0, 4, 0])
    np.testing.assert_allclose(wide["RPelvisAngles"][0], [0, -4, 0])
    np.testing.assert_allclose(wide["LHipAngles"][0], [0, 0, 7])
    np.testing.assert_allclose(wide["RHipAngles"][0], [0, 0, -2])


def test_pig_angles_nan_and_errors():
    a = pig_angles(LEGS, {"hip_flex_l": [1.0, np.nan], "hip_add_l": [2.0, 3.0], "knee_flex_l": [4.0, np.nan]})
    assert np.isnan(a["LHipAngles"][1]).all() and np.isnan(a["LKneeAngles"][1]).all()
    np.testing.assert_allclose(a["LHipAngles"][0], [1, 2, 0])
    assert pig_angles(LEGS, {}) == {}
    with pytest.raises(InputError, match="dof_values_deg"):
        pig_angles(LEGS, {"hip_flex_l": [1.0, 2.0], "knee_flex_l": [1.0]})


# ---------------------------------------------------------------------------------------------
# write_exports


def _states(model, rng, n):
    lo = np.where(np.isfinite(model.lower), model.lower, -1.0)
    hi = np.where(np.isfinite(model.upper), model.upper, 1.0)
    x = rng.uniform(lo, hi, (n, len(model.dofs)))
    x[:, model.dof_index("pelvis_tz")] = rng.uniform(0.85, 0.95, n)
    x[:, model.dof_index("pelvis_tx")] = np.linspace(0.0, 1.0, n)
    return x


def test_write_exports(tmp_path):
    model = load_model("legs")
    L = lengths_from_height(model, 1.75)
    rng = np.random.default_rng(5)
    frames = np.array([10, 11, 12, 14, 15, 16])  # frame 13 absent
    x = _states(model, rng, frames.size)
    x[1] = np.nan  # frame 11 failed
    joints = landmark_positions(model, x, L, JOINT_NAMES)
    events = [("l", "heel_strike", 12.25, 12.25 / FPS)]
    paths = write_exports(tmp_path, model=model, lengths=L, fps=FPS, frames=frames, x=x,
                          joints=joints, joint_names=JOINT_NAMES, events=events)  # fmt: skip
    assert [p.name for p in paths] == list(EXPORT_FILES)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(EXPORT_FILES)
    want_x = np.full((7, len(model.dofs)), np.nan)
    want_x[[0, 1, 2, 4, 5, 6]] = x
    want_j = landmark_positions(model, want_x, L, JOINT_NAMES)

    c = read_results_c3d(tmp_path / "trial.c3d")
    assert c["first_frame"] == 10 and c["fps"] == FPS
    got = np.stack([c["joints"][n] for n in JOINT_NAMES], axis=1)
    np.testing.assert_allclose(got, want_j, atol=1e-6, equal_nan=True)
    assert np.isnan(got[[1, 3]]).all()
    knee = c["angles"]["LKneeAngles"]
    np.testing.assert_allclose(knee[:, 0], np.degrees(want_x[:, model.dof_index("knee_flex_l")]),
                               atol=1e-4)  # fmt: skip
    assert c["events"][0][:2] == ("l", "heel_strike") and c["events"][0][2] == pytest.approx(12.25, abs=1e-3)

    trc = read_trc(tmp_path / "trial.trc")
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(11, 18))
    np.testing.assert_allclose(trc.time_s, np.arange(10, 17) / FPS)
    np.testing.assert_allclose(trc_to_z_up(trc.points), want_j, atol=1e-6, equal_nan=True)

    mot = read_mot(tmp_path / "trial.mot")  # the failed frames 11 and 13 are left out
    assert list(mot.columns) == list(model.dof_names) and mot.in_degrees
    np.testing.assert_allclose(mot.time_s, np.array([10, 12, 14, 15, 16]) / FPS)
    ok = [0, 2, 4, 5, 6]
    hip = np.degrees(want_x[ok, model.dof_index("hip_flex_r")])
    np.testing.assert_allclose(mot.columns["hip_flex_r"], hip)
    np.testing.assert_allclose(mot.columns["pelvis_tz"], want_x[ok, model.dof_index("pelvis_tz")])  # metres

    xb, fps = read_bvh_angles(tmp_path / "trial.bvh", model)
    assert fps == pytest.approx(FPS) and xb.shape == (7, len(model.dofs))
    np.testing.assert_allclose(xb, fill_gaps(want_x), atol=1e-6)
    np.testing.assert_allclose(xb[1], 0.5 * (x[0] + x[2]), atol=1e-6)  # interpolated


def test_write_exports_refuses_before_writing(tmp_path):
    model = load_model("legs")
    L = lengths_from_height(model, 1.75)
    x = np.full((3, len(model.dofs)), np.nan)
    kw = dict(model=model, lengths=L, fps=FPS, frames=np.arange(3), joints=np.full((3, 10, 3), np.nan),
              joint_names=JOINT_NAMES)  # fmt: skip
    with pytest.raises(InputError, match="every frame is nan"):
        write_exports(tmp_path, x=x, **kw)
    with pytest.raises(InputError, match="frames"):
        write_exports(tmp_path, x=_states(model, np.random.default_rng(0), 3), **{**kw, "frames": [0, 2, 1]})
    with pytest.raises(InputError, match="x: expected shape"):
        write_exports(tmp_path, x=np.zeros((3, 5)), **kw)
    odd = parse_model(
        '[model]\nname = "odd"\n[dofs]\na = { kind = "rotation" }\n'
        '[[bones]]\nname = "b"\nops = [{ op = "rz", dof = "a" }, { op = "tx", value = 1.0 }]\n'
    )
    with pytest.raises(InputError, match="translation after a rotation"):
        write_exports(tmp_path, **{**kw, "model": odd, "lengths": np.zeros(0), "x": np.zeros((3, 1))})
    assert list(tmp_path.iterdir()) == []


def test_fill_gaps():
    x = np.array([[np.nan, np.nan], [1.0, np.nan], [np.nan, np.nan], [3.0, np.nan]])
    np.testing.assert_array_equal(fill_gaps(x), [[1, 0], [1, 0], [2, 0], [3, 0]])
    with pytest.raises(InputError):
        fill_gaps(np.zeros(3))
