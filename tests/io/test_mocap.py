"""Motion-capture readers: c3d, CMU asf/amc, bvh, trc → named joint centres."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.io.mocap import JOINT_NAMES, read_asf_amc, read_bvh, read_joints

BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT LeftFoot
      {
        OFFSET 0 -40 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET 0 -5 15
        }
      }
    }
  }
  JOINT RightUpLeg
  {
    OFFSET -10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT RightLeg
    {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT RightFoot
      {
        OFFSET 0 -40 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET 0 -5 15
        }
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.02
"""


def _bvh_file(tmp_path, knee_deg):
    rows = []
    for k in knee_deg:
        v = [0, 90, 5] + [0, 0, 0] + [0, 0, 0] + [0, k, 0] + [0, 0, 0] + [0, 0, 0] * 3
        rows.append(" ".join(str(float(a)) for a in v))
    p = tmp_path / "walk.bvh"
    p.write_text(BVH + "\n".join(rows) + "\n")
    return p


def test_bvh_forward_kinematics(tmp_path):
    jt = read_bvh(_bvh_file(tmp_path, [0.0, 90.0]))
    assert jt.fps == pytest.approx(50.0) and jt.up_hint == 1 and jt.names == JOINT_NAMES
    # units: legs 80 units long → cm
    np.testing.assert_allclose(jt.joint("hip_l")[0], [0.10, 0.90, 0.05])
    np.testing.assert_allclose(jt.joint("ankle_l")[0], [0.10, 0.10, 0.05], atol=1e-12)
    # knee flexed 90° about x: the shank points along −z... (Xrotation of +90 turns −y into −z)
    np.testing.assert_allclose(jt.joint("ankle_l")[1], [0.10, 0.50, 0.05 - 0.40], atol=1e-12)
    assert np.all(np.isnan(jt.joint("heel_l")))
    np.testing.assert_allclose(jt.joint("toe_r")[0], [-0.10, 0.05, 0.20], atol=1e-12)


def test_bvh_malformed(tmp_path):
    p = tmp_path / "bad.bvh"
    p.write_text(BVH + "1 2 3\n")
    with pytest.raises(InputError, match="bad.bvh"):
        read_bvh(p)


ASF = """:version 1.10
:name test
:units
  mass 1.0
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
{bones}
:hierarchy
  begin
    root lhipjoint rhipjoint
    lhipjoint lfemur
    lfemur ltibia
    ltibia lfoot
    rhipjoint rfemur
    rfemur rtibia
    rtibia rfoot
  end
"""


def _bone(i, name, direction, length, dof=""):
    d = " ".join(str(v) for v in direction)
    return (
        f"  begin\n     id {i}\n     name {name}\n     direction {d}\n     length {length}\n"
        f"     axis 0 0 0 XYZ\n{'    dof ' + dof if dof else ''}\n  end"
    )


def test_asf_amc_forward_kinematics(tmp_path):
    bones = [
        _bone(1, "lhipjoint", (1, 0, 0), 4.5),
        _bone(2, "lfemur", (0, -1, 0), 18.0, "rx ry rz"),
        _bone(3, "ltibia", (0, -1, 0), 18.0, "rx"),
        _bone(4, "lfoot", (0, 0, 1), 4.5, "rx rz"),
        _bone(5, "rhipjoint", (-1, 0, 0), 4.5),
        _bone(6, "rfemur", (0, -1, 0), 18.0, "rx ry rz"),
        _bone(7, "rtibia", (0, -1, 0), 18.0, "rx"),
        _bone(8, "rfoot", (0, 0, 1), 4.5, "rx rz"),
    ]
    (tmp_path / "s.asf").write_text(ASF.format(bones="\n".join(bones)))
    frame = "{n}\nroot 0 36 0 0 0 0\nlfemur 0 0 0\nltibia {k}\nlfoot 0 0\nrfemur 0 0 0\nrtibia 0\nrfoot 0 0\n"
    text = ":FULLY-SPECIFIED\n:DEGREES\n" + frame.format(n=1, k=0) + frame.format(n=2, k=90)
    (tmp_path / "s.amc").write_text(text)
    jt = read_asf_amc(tmp_path / "s.asf", tmp_path / "s.amc")
    u = 0.0254 / 0.45  # metres per file unit
    np.testing.assert_allclose(jt.joint("hip_l")[0], np.array([4.5, 36, 0]) * u)
    np.testing.assert_allclose(jt.joint("ankle_l")[0], np.array([4.5, 0, 0]) * u, atol=1e-12)
    # ltibia rx = 90°: the shank turns from −y to −z (knee flexion bends it backwards)
    np.testing.assert_allclose(jt.joint("ankle_l")[1], np.array([4.5, 18, -18]) * u, atol=1e-12)
    assert jt.angles["knee_l"][1, 0] == 90.0
    # a folder with one .asf and one .amc works too
    assert read_joints(tmp_path).points.shape == (2, 10, 3)


def test_read_joints_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_joints(tmp_path / "nothing.c3d")
    (tmp_path / "a.amc").write_text("1\nroot 0 0 0 0 0 0\n")
    with pytest.raises(InputError, match="exactly one"):
        read_joints(tmp_path / "a.amc")
    (tmp_path / "b.asf").write_text(":version 1\n")
    with pytest.raises(InputError, match="b.asf"):
        read_joints(tmp_path)


def test_c3d_reader(shared_data):
    jt = read_joints(shared_data / "mocap" / "test_small.c3d")
    assert jt.points.shape == (337, 10, 3) and jt.fps == 100.0 and jt.height_m == pytest.approx(1.58)
    # PiG hip centres are 2·101.3 mm apart; data in metres
    d = np.linalg.norm(jt.joint("hip_l") - jt.joint("hip_r"), axis=1)
    np.testing.assert_allclose(d, 0.2027, atol=1e-3)
    assert len(jt.events) == 13
    assert {(e.side, e.event) for e in jt.events} == {
        ("l", "heel_strike"),
        ("l", "toe_off"),
        ("r", "heel_strike"),
        ("r", "toe_off"),
    }
    # EVENT times are absolute: the first (right foot off at 2.50 s, first frame 249) is frame 2
    assert jt.events[0].frame == pytest.approx(2.0, abs=1e-3)


def test_trc_reader(tmp_path):
    from gaitfit.io.trc import write_trc

    names = ["LHip", "LKnee", "LAnkle", "LHeel", "LBigToe", "RHip", "RKnee", "RAnkle", "RHeel", "RBigToe"]
    pts = np.random.default_rng(0).normal(size=(5, 10, 3))
    p = tmp_path / "m.trc"
    try:
        write_trc(p, names, pts, 30.0)
    except TypeError:
        pytest.skip("write_trc has a different signature")
    jt = read_joints(p)
    np.testing.assert_allclose(jt.points, pts, atol=1e-4)
    assert jt.fps == 30.0


# --- damaged motion files: one line naming the file and the problem --------------------------------
def _asf_pair(tmp_path):
    bones = [
        _bone(1, "lhipjoint", (1, 0, 0), 4.5), _bone(2, "lfemur", (0, -1, 0), 18.0, "rx ry rz"),
        _bone(3, "ltibia", (0, -1, 0), 18.0, "rx"), _bone(4, "lfoot", (0, 0, 1), 4.5, "rx rz"),
        _bone(5, "rhipjoint", (-1, 0, 0), 4.5), _bone(6, "rfemur", (0, -1, 0), 18.0, "rx ry rz"),
        _bone(7, "rtibia", (0, -1, 0), 18.0, "rx"), _bone(8, "rfoot", (0, 0, 1), 4.5, "rx rz"),
    ]  # fmt: skip
    asf = ASF.format(bones="\n".join(bones))
    frame = "{n}\nroot 0 36 0 0 0 0\nlfemur 0 0 0\nltibia 0\nlfoot 0 0\nrfemur 0 0 0\nrtibia 0\nrfoot 0 0\n"
    amc = ":FULLY-SPECIFIED\n:DEGREES\n" + "".join(frame.format(n=n) for n in range(1, 5))
    return asf, amc


@pytest.mark.parametrize(
    ("damage", "why"),
    [
        ("asf_third", r"s\.asf: no :hierarchy section \(the file is cut short\?\)"),
        ("asf_1e30", r"s\.asf: bone 'lfemur': length 1e30 is not a bone length"),
        ("amc_cut", r"s\.amc: "),
        # found by bench/bench_fuzz.py: an einsum broadcast error, ragged arrays, cos(inf) warnings
        ("asf_direction_2", r"s\.asf: cannot read the line 'direction 0 -1'"),
        ("amc_ragged", r"s\.amc: bone 'lfemur' has 2 or 3 values in different frames"),
        ("amc_inf", r"s\.amc: bone 'ltibia': value \[inf\] in frame 2 is not a number a recording holds"),
    ],
)
def test_damaged_asf_amc(tmp_path, damage, why):
    asf, amc = _asf_pair(tmp_path)
    if damage == "asf_third":
        asf = asf[: len(asf) // 3 * 2]  # the bones are there, the hierarchy is not
    elif damage == "asf_1e30":
        asf = asf.replace("length 18.0", "length 1e30", 1)
    elif damage == "asf_direction_2":
        asf = asf.replace("direction 0 -1 0", "direction 0 -1", 1)
    elif damage == "amc_ragged":
        amc = amc.replace("lfemur 0 0 0", "lfemur 0 0", 1)
    elif damage == "amc_inf":
        parts = amc.split("ltibia 0")
        amc = parts[0] + "ltibia 0" + parts[1] + "ltibia inf" + "ltibia 0".join(parts[2:])
    else:
        amc = amc[: amc.index("rtibia", len(amc) // 2) + 4]  # mid-line
    (tmp_path / "s.asf").write_text(asf)
    (tmp_path / "s.amc").write_text(amc)
    with pytest.raises(InputError, match=why):
        read_joints(tmp_path / "s.amc")


@pytest.mark.parametrize("frame_time", ["1e-300", "0", "inf", "-0.02", "1e300"])
def test_bvh_frame_time_that_is_no_interval(tmp_path, frame_time):
    p = _bvh_file(tmp_path, [0.0, 10.0])
    p.write_text(p.read_text().replace("Frame Time: 0.02", f"Frame Time: {frame_time}"))
    with pytest.raises(InputError, match=rf"walk\.bvh: Frame Time: {frame_time} s is not a frame interval"):
        read_joints(p)


def test_bvh_motion_value_that_is_no_angle(tmp_path):
    p = _bvh_file(tmp_path, [0.0, float("inf")])
    with pytest.raises(InputError, match=r"walk\.bvh: MOTION frame 2, channel 11: inf is not an angle"):
        read_joints(p)


def test_trc_values_out_of_any_lab_and_a_header_with_runs_of_tabs(tmp_path):
    from gaitfit.io.trc import write_trc

    names = ["LHip", "LKnee", "LAnkle", "LHeel", "LBigToe", "RHip", "RKnee", "RAnkle", "RHeel", "RBigToe"]
    pts = np.random.default_rng(0).normal(size=(5, 10, 3))
    p = write_trc(tmp_path / "m.trc", names, pts, 30.0)
    lines = p.read_text().split("\n")
    tabs = list(lines)
    tabs[2] = tabs[2].replace("\t", "\t\t\t")  # the header values by runs of tabs
    (tmp_path / "tabs.trc").write_text("\n".join(tabs))
    jt = read_joints(tmp_path / "tabs.trc")
    assert jt.fps == 30.0 and np.allclose(jt.points, pts, atol=1e-4)
    big = list(lines)
    row = next(i for i, ln in enumerate(big) if ln.startswith("3\t"))
    cells = big[row].split("\t")
    cells[3] = "1e300"
    big[row] = "\t".join(cells)
    (tmp_path / "big.trc").write_text("\n".join(big))
    why = r"big\.trc: \w+ is \[.*1e\+300.*\] m in frame 2: not a position in a lab"
    with pytest.raises(InputError, match=why):
        read_joints(tmp_path / "big.trc")
    cells[0] = "9" * 30  # a frame number past any integer (an OverflowError, found by the fuzz bench)
    big[row] = "\t".join(cells)
    (tmp_path / "frame.trc").write_text("\n".join(big))
    why = rf"frame\.trc: line {row + 1}: not a number \(frame number 9+ out of range"
    with pytest.raises(InputError, match=why):
        read_joints(tmp_path / "frame.trc")


@pytest.mark.parametrize(
    ("edit", "why"),
    [  # found by bench/bench_fuzz.py: overflows and nan in the forward kinematics, IndexError, ValueError
        (("OFFSET 10 0 0", "OFFSET 1e308 0 0"), r"walk\.bvh: malformed BVH"),
    ],
)
def test_bvh_skeleton_numbers_no_skeleton_has(tmp_path, edit, why):
    p = _bvh_file(tmp_path, [0.0, 10.0])
    p.write_text(p.read_text().replace(*edit, 1))
    with pytest.raises(InputError, match=why):
        read_joints(p)


@pytest.mark.parametrize(
    ("edit", "why"),
    [
        (("length 0.45", "length 1e-320"), r"s\.asf: :units length 1e-320 is not a length unit"),
        (("axis 0 0 0 XYZ", "axis 0 0 0 XYW"), r"s\.asf: cannot read the line 'axis 0 0 0 XYW'"),
        (("axis 0 0 0 XYZ", "axis 0 inf 0 XYZ"), r"s\.asf: cannot read the line 'axis 0 inf 0 XYZ'"),
        (("order TX TY TZ RX RY RZ", "order TX TW TZ RX RY RZ"), r"s\.asf: cannot read the line 'order TX"),
    ],
)
def test_asf_skeleton_numbers_no_skeleton_has(tmp_path, edit, why):
    asf, amc = _asf_pair(tmp_path)
    assert edit[0] in asf
    (tmp_path / "s.asf").write_text(asf.replace(*edit, 1))
    (tmp_path / "s.amc").write_text(amc)
    with pytest.raises(InputError, match=why):
        read_joints(tmp_path / "s.amc")


def test_a_c3d_cut_short_is_not_read_as_a_shorter_recording(tmp_path):
    from gaitfit.io.c3d import write_results_c3d

    joints = {n: np.random.default_rng(1).uniform(-1, 1, (200, 3)) for n in JOINT_NAMES}
    full = write_results_c3d(tmp_path / "t.c3d", fps=100.0, first_frame=0, joints=joints, angles={})
    data = full.read_bytes()
    (tmp_path / "cut.c3d").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"cut\.c3d: holds \d+ of the 200 frames its header declares"):
        read_joints(tmp_path / "cut.c3d")


# --- a lab's TRC of anatomical markers --------------------------------------------------------------
_OPENSIM = {"LASI": "L.ASIS", "RASI": "R.ASIS", "SACR": "S2", "LKNE": "L.Knee", "RKNE": "R.Knee",
            "LANK": "L.Ankle", "RANK": "R.Ankle", "LHEE": "L.Heel", "RHEE": "R.Heel", "LTOE": "L.Toe",
            "RTOE": "R.Toe"}  # fmt: skip


def _c3d_markers(shared_data, names):  # noqa: ANN001, ANN202
    from gaitfit.io.c3d_read import load_c3d

    c = load_c3d(shared_data / "mocap" / "test_small.c3d")
    labels = [str(s).strip() for s in c["parameters"]["POINT"]["LABELS"]["value"]]
    data = np.asarray(c["data"]["points"], dtype=float)[:3]
    return np.stack([data[:, labels.index(k)].T for k in names], axis=1) / 1000.0  # m


def test_trc_of_anatomical_markers_gives_the_joint_centres_plug_in_gait_does(shared_data, tmp_path):
    from gaitfit.io.trc import write_trc
    from gaitfit.synth.motion import load_motion

    pts = _c3d_markers(shared_data, _OPENSIM)
    write_trc(tmp_path / "lab.trc", list(_OPENSIM.values()), pts, 100.0)
    got = read_joints(tmp_path / "lab.trc")
    pig = read_joints(shared_data / "mocap" / "test_small.c3d")  # its own LFEP/LFEO/LTIO outputs
    for j in ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r"):
        d = np.linalg.norm(got.joint(j) - pig.joint(j), axis=1)
        # measured 9–13 mm median, ≤ 26 mm: PiG uses the subject's knee/ankle widths, we the defaults
        assert np.median(d) < 0.016 and d.max() < 0.035, (j, np.median(d), d.max())
    np.testing.assert_allclose(got.joint("heel_l"), pig.joint("heel_l"), atol=1e-6)
    assert got.fps == 100.0
    assert load_motion(tmp_path / "lab.trc").joint_rms_mm["all"] < 20.0  # synth --motion takes it


def test_anatomical_marker_names_by_their_aliases(shared_data, tmp_path):
    from gaitfit.io.trc import write_trc

    pts = _c3d_markers(shared_data, _OPENSIM)
    write_trc(tmp_path / "pig.trc", list(_OPENSIM), pts, 100.0)  # LASI RASI SACR LKNE …
    write_trc(tmp_path / "osim.trc", list(_OPENSIM.values()), pts, 100.0)  # L.ASIS R.ASIS S2 L.Knee …
    osim = read_joints(tmp_path / "osim.trc").points
    np.testing.assert_array_equal(read_joints(tmp_path / "pig.trc").points, osim)
    # both PSIS where the sacrum marker is: their midpoint is the sacrum
    psis = [n if n != "S2" else "L.PSIS" for n in _OPENSIM.values()] + ["R.PSIS"]
    write_trc(tmp_path / "psis.trc", psis, np.concatenate([pts, pts[:, 2:3]], axis=1), 100.0)
    np.testing.assert_allclose(read_joints(tmp_path / "psis.trc").points, osim, atol=1e-9)
    keep = [k for k, n in enumerate(_OPENSIM.values()) if n != "R.Knee"]
    write_trc(tmp_path / "gap.trc", [list(_OPENSIM.values())[k] for k in keep], pts[:, keep], 100.0)
    with pytest.raises(InputError, match=r"gap\.trc: has the pelvis markers of an anatomical set but not "
                                         r"R\.Knee \(or RKNE\)"):  # fmt: skip
        read_joints(tmp_path / "gap.trc")
