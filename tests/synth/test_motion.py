"""Motion sources: real recordings fitted with the leg model, and the normative mean gait."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, load_model
from gaitfit.errors import InputError
from gaitfit.gait.events import compare_events, contact_events
from gaitfit.io.mocap import read_joints
from gaitfit.synth.mean_gait import fourier_curve, mean_gait, mean_gait_coefficients
from gaitfit.synth.motion import clamp_feet_to_floor, load_motion

MODEL = load_model("legs")


@pytest.fixture(scope="module")
def small(shared_data):
    path = shared_data / "mocap" / "test_small.c3d"
    return path, load_motion(path)


@pytest.fixture(scope="module")
def cmu(shared_data):
    path = shared_data / "mocap" / "cmu_02_01"
    return path, load_motion(path)


def _knee_r(track, ref_l, ref_r):
    n = track.n_frames
    out = []
    for s, ref in (("l", ref_l), ("r", ref_r)):
        k = np.degrees(track.x[:, MODEL.dof_index(f"knee_flex_{s}")])
        out.append(np.corrcoef(k, ref[:n])[0, 1])
    return out


def test_c3d_joint_rms_and_knee(small):
    path, m = small
    assert m.x.shape == (337, 12) and m.fps == 100.0
    # measured 5–16 mm; includes the lift of the body onto a flat stance foot (≤ 7 mm, a few frames)
    for j in ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r"):
        assert m.joint_rms_mm[j] < 18.0, (j, m.joint_rms_mm)
    jt = read_joints(path)
    r = _knee_r(m, jt.angles["LKneeAngles"][:, 0], jt.angles["RKneeAngles"][:, 0])
    assert min(r) > 0.95, r


def test_c3d_world_frame(small):
    _, m = small
    ix = MODEL.dof_index("pelvis_tx")
    assert m.x[-1, ix] - m.x[0, ix] > 3.0  # walks ≈3.6 m along +x
    P = landmark_positions(MODEL, m.x, m.lengths, ("hip_l", "hip_r", "heel_l", "toe_l", "heel_r", "toe_r"))
    assert np.all(P[:, 0, 1] > P[:, 1, 1])  # left stays left (+y when walking along +x)
    sole = P[:, 2:, 2].min(axis=1)
    assert abs(np.median(sole)) < 0.01 and sole.min() > -1e-9  # no foot through the floor
    assert not m.treadmill


def test_c3d_events_agree_with_recorded(small):
    _, m = small
    truth = contact_events(MODEL, m.x, m.lengths, m.fps)
    cmp = compare_events(truth, m.recorded_events, tolerance_frames=10)
    # measured: see the report; at least half the recorded events are found within 10 frames
    assert len(cmp["pairs"]) >= len(m.recorded_events) // 2, cmp
    assert cmp["max_abs_diff"] <= 10


def test_c3d_start_and_frames(shared_data, small):
    path, full = small
    m = load_motion(path, start=100, n_frames=50)
    assert m.n_frames == 50
    # frame 0 is recording frame 100: same joint configuration as the full fit's frame 100
    sagittal = [MODEL.dof_index(d) for d in ("hip_flex_l", "knee_flex_l", "hip_flex_r", "knee_flex_r")]
    np.testing.assert_allclose(m.x[0, sagittal], full.x[100, sagittal], atol=np.deg2rad(3))
    with pytest.raises(InputError, match="at most 237"):
        load_motion(path, start=100, n_frames=238)


def test_c3d_direction_minus_x(small):
    path, _ = small
    m = load_motion(path, n_frames=60, direction=-1)
    ix = MODEL.dof_index("pelvis_tx")
    assert m.x[-1, ix] < m.x[0, ix]
    P = landmark_positions(MODEL, m.x, m.lengths, ("hip_l", "hip_r"))
    assert np.all(P[:, 0, 1] < P[:, 1, 1])  # left hip at −y when walking towards −x


def test_cmu_asf_amc(cmu):
    path, m = cmu
    assert m.x.shape[0] == 343 and m.fps == 120.0
    for j in ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r"):
        assert m.joint_rms_mm[j] < 15.0, (j, m.joint_rms_mm)
    jt = read_joints(path)
    r = _knee_r(m, jt.angles["knee_l"][:, 0], jt.angles["knee_r"][:, 0])
    assert min(r) > 0.95, r
    ix = MODEL.dof_index("pelvis_tx")
    assert m.x[-1, ix] - m.x[0, ix] > 2.5  # Y-up file walking along its z: now +x
    P = landmark_positions(MODEL, m.x, m.lengths, ("heel_l", "toe_l", "heel_r", "toe_r"))
    assert P[..., 2].min() > -1e-9


def test_clamp_feet_to_floor_turns_ankles_and_lifts_a_body_whose_ankle_is_too_low():
    gait = mean_gait(60, 50.0, variation=0.0)
    x, lengths = gait.x.copy(), gait.lengths
    iz, ia = MODEL.dof_index("pelvis_tz"), MODEL.dof_index("ankle_flex_l")
    sole = ("heel_l", "toe_l", "heel_r", "toe_r")
    P = landmark_positions(MODEL, x, lengths, sole)[..., 2]
    f = int(np.argmax(P[:, 2:].min(axis=1) - P[:, :2].max(axis=1)))
    assert P[f, :2].max() < 1e-3 and P[f, 2:].min() > 0.011  # left foot flat, the right one in swing
    g = (f + 20) % 60  # left foot in the air, not touched
    x[f, iz] -= 0.010  # the body 10 mm too low: the left foot into the floor at any ankle angle
    x[f, ia] += np.radians(3.0)  # toe up: the heel the lowest point
    before = x.copy()
    out = clamp_feet_to_floor(MODEL, x, lengths)
    Q = landmark_positions(MODEL, out, lengths, sole)[..., 2]
    assert Q.min() > -1e-9  # no sole point below the floor in any frame
    np.testing.assert_allclose(Q[f, 0], Q[f, 1], atol=1e-9)  # that foot put flat ...
    np.testing.assert_allclose(Q[f, :2].min(), 0.0, atol=1e-9)  # ... on the floor
    np.testing.assert_allclose(out[f, iz] - before[f, iz], 0.010, atol=1e-3)  # lifted back onto it
    np.testing.assert_array_equal(out[g], before[g])


def test_treadmill_detected(shared_data):
    m = load_motion(shared_data / "mocap" / "treadmill_events.c3d", n_frames=400)
    assert m.treadmill
    ix = MODEL.dof_index("pelvis_tx")
    assert np.ptp(m.x[:, ix]) < 0.3
    og = load_motion(shared_data / "mocap" / "treadmill_events.c3d", n_frames=400, overground=True)
    assert not og.treadmill
    speed = (og.x[-1, ix] - og.x[0, ix]) / (og.n_frames / og.fps)
    assert 0.5 < speed < 2.0


def test_missing_markers_named(tmp_path, shared_data):
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d(str(shared_data / "mocap" / "test_small.c3d"))
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])
    drop = {"LHEE", "LFEP", "LASI"}
    keep = [i for i, n in enumerate(labels) if n not in drop]
    new = ezc3d.c3d()
    new["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    new["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels[i] for i in keep)
    new["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    new["data"]["points"] = c["data"]["points"][:, keep, :50]
    out = tmp_path / "bad.c3d"
    new.write(str(out))
    with pytest.raises(InputError) as e:
        load_motion(out)
    msg = str(e.value)
    assert "bad.c3d" in msg and "LHEE" in msg and "LASI" in msg


def test_unreadable_file(tmp_path):
    bad = tmp_path / "x.c3d"
    bad.write_bytes(b"not a c3d file at all")
    with pytest.raises(InputError, match="x.c3d"):
        load_motion(bad)
    with pytest.raises(InputError, match="unknown motion format"):
        (tmp_path / "x.xyz").write_text("1")
        load_motion(tmp_path / "x.xyz")


# ---------------------------------------------------------------------------------------------
# mean gait


@pytest.fixture(scope="module")
def gait():
    return mean_gait(300, 50.0, seed=1)


def test_mean_gait_coefficients_embedded():
    c = mean_gait_coefficients()
    assert "CC-BY-SA" in c["licence"] and "Schwartz" in c["source"]
    knee = fourier_curve(c["dofs"]["knee_flex"], np.linspace(0, 1, 101))
    assert 50 < knee.max() < 70 and -2 < knee.min() < 10  # normal knee: ≈ 0–5° to ≈ 60°


def test_mean_gait_periodic_and_phase_shift():
    m = mean_gait(400, 100.0, variation=0.0, cadence_steps_per_min=120.0, speed_m_s=1.3)
    kl = m.x[:, MODEL.dof_index("knee_flex_l")]
    kr = m.x[:, MODEL.dof_index("knee_flex_r")]
    T = 100  # one stride = 1 s at 120 steps/min
    np.testing.assert_allclose(kl[T:], kl[:-T], atol=1e-9)  # periodic
    np.testing.assert_allclose(kr[: -T // 2], kl[T // 2 :], atol=1e-9)  # right = left shifted by 50 %


def test_mean_gait_speed_width_floor(gait):
    P = landmark_positions(MODEL, gait.x, gait.lengths, ("heel_l", "toe_l", "heel_r", "toe_r"))
    sole = P[..., 2].min(axis=1)
    assert np.all(np.abs(sole) < 1e-6)  # the lowest foot point touches z = 0 each frame
    ix = MODEL.dof_index("pelvis_tx")
    speed = (gait.x[-1, ix] - gait.x[0, ix]) / ((gait.n_frames - 1) / gait.fps)
    assert abs(speed - 1.3) < 0.1


def test_mean_gait_events_every_stride(gait):
    ev = contact_events(MODEL, gait.x, gait.lengths, gait.fps)
    for s in "lr":
        hs = [e[2] for e in ev if e[0] == s and e[1] == "heel_strike"]
        assert len(hs) >= 4
        np.testing.assert_allclose(np.diff(hs) / gait.fps, 120 / 110, rtol=0.1)


def test_mean_gait_no_stance_foot_sliding(gait):
    """The supporting foot's contact point (lower of heel/toe) stays put: < 2 cm per stance."""
    P = landmark_positions(MODEL, gait.x, gait.lengths, ("heel_l", "toe_l", "heel_r", "toe_r"))
    ev = contact_events(MODEL, gait.x, gait.lengths, gait.fps)
    hs = sorted((e[2], e[0]) for e in ev if e[1] == "heel_strike")
    slides = []
    for (a, s), (b, _) in zip(hs[:-1], hs[1:], strict=False):  # from heel strike to the other's
        k = 0 if s == "l" else 2
        fr = np.arange(int(np.ceil(a)), int(np.floor(b)) + 1)
        pts = P[fr, k : k + 2]
        low = np.argmin(pts[..., 2], axis=1)[:-1]
        i = np.arange(fr.size - 1)
        slides.append(np.linalg.norm(pts[1:][i, low, :2] - pts[:-1][i, low, :2], axis=1).sum())
    assert max(slides) < 0.02, slides


def test_mean_gait_direction_and_seed():
    a = mean_gait(100, 50.0, seed=3, direction=-1)
    b = mean_gait(100, 50.0, seed=3, direction=-1)
    np.testing.assert_array_equal(a.x, b.x)
    ix = MODEL.dof_index("pelvis_tx")
    assert a.x[-1, ix] < a.x[0, ix]
    P = landmark_positions(MODEL, a.x, a.lengths, ("hip_l", "hip_r"))
    assert np.all(P[:, 0, 1] < P[:, 1, 1])


def test_synth_renders_a_recording_as_tall_as_its_subject(shared_data):
    """test_small.c3d states 1.58 m; synth rendered it 1.75 m tall (legs 15 % short for that height)."""
    from gaitfit.synth.trial import SynthOptions, _motion

    path = shared_data / "mocap" / "test_small.c3d"
    assert _motion(SynthOptions(motion=path, frames=10)).height_m == pytest.approx(1.58)
    assert _motion(SynthOptions(motion=path, frames=10, subject_height_m=1.70)).height_m == 1.70
    assert _motion(SynthOptions(frames=10)).height_m == 1.75  # the mean gait's subject
