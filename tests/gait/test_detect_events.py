"""Events of fitted motions (gaps, Zeni fallback, treadmill), phase consistency and symmetry indices."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, load_model
from gaitfit.gait.events import contact_events, detect_events, phase_consistency, spatiotemporal
from gaitfit.io.results import JOINT_NAMES
from gaitfit.synth.mean_gait import mean_gait

MODEL = load_model("legs")
FPS = 100.0
N = 600
SOLE = [JOINT_NAMES.index(n) for n in ("heel_l", "toe_l", "heel_r", "toe_r")]


@pytest.fixture(scope="module")
def walk():
    m = mean_gait(N, FPS, speed_m_s=1.2, cadence_steps_per_min=105.0, seed=0)
    P = landmark_positions(MODEL, m.x, m.lengths, JOINT_NAMES)
    return P, contact_events(MODEL, m.x, m.lengths, FPS)


def _kinds(events):
    return [(e[0], e[1]) for e in events]


def _frames(events, side=None, kind=None):
    return np.array([e[2] for e in events if side in (None, e[0]) and kind in (None, e[1])])


def _hs(events, side):
    return _frames(events, side, "heel_strike")


# --- contact rule on joints ----------------------------------------------------------------------------


def test_same_events_as_contact_events(walk):
    P, ev = walk
    got, info = detect_events(P, JOINT_NAMES, FPS)
    assert info == {"method": "contact", "parts": [[0, N - 1]], "bridged_frames": []}
    assert got == ev
    assert len(ev) >= 16


def test_joint_order_does_not_matter(walk):
    P, ev = walk
    order = np.random.default_rng(1).permutation(len(JOINT_NAMES))
    got, _ = detect_events(P[:, order], [JOINT_NAMES[i] for i in order], FPS)
    assert got == ev


def test_a_constant_height_offset_does_not_change_the_contact_events(walk):
    # the stance level is found from the data (a floor calibrated 30 cm off still gives the events)
    P, ev = walk
    Q = P.copy()
    Q[:, SOLE, 2] += 0.3
    got, info = detect_events(Q, JOINT_NAMES, FPS)
    assert info["method"] == "contact"
    assert _kinds(got) == _kinds(ev)
    np.testing.assert_allclose(_frames(got), _frames(ev), atol=1e-9)


# --- gaps ------------------------------------------------------------------------------------------------


def test_a_two_frame_gap_is_bridged_without_changing_the_events(walk):
    P, ev = walk
    assert not any(95 < e[2] < 106 for e in ev)  # no event near the gap
    Q = P.copy()
    Q[100:102] = np.nan
    got, info = detect_events(Q, JOINT_NAMES, FPS)
    assert info["bridged_frames"] == [100, 101] and info["parts"] == [[0, N - 1]]
    assert info["method"] == "contact"
    assert _kinds(got) == _kinds(ev)
    np.testing.assert_allclose(_frames(got), _frames(ev), atol=1e-9)


def test_a_two_frame_gap_over_a_toe_off_moves_it_by_less_than_the_gap(walk):
    # the toe's lift-off lies inside the gap, so where its speed crosses the limit is only
    # interpolated: every toe off moves by less than the gap + 1 frame, most by under 1.5 frames
    P, ev = walk
    toe_offs = [e for e in ev if e[1] == "toe_off"]
    assert len(toe_offs) >= 8
    moved = []
    for side, _, frame, _ in toe_offs:
        f = int(np.floor(frame))
        Q = P.copy()
        Q[f : f + 2, JOINT_NAMES.index(f"toe_{side}")] = np.nan  # one joint missing counts as a missing frame
        got, info = detect_events(Q, JOINT_NAMES, FPS)
        assert info["bridged_frames"] == [f, f + 1]
        assert _kinds(got) == _kinds(ev)
        d = np.abs(_frames(got) - _frames(ev))
        assert np.all(d[np.abs(_frames(ev) - f - 0.5) > 5] < 1e-9)  # the others are untouched
        moved.append(d.max())
    assert max(moved) < 3.0 and np.median(moved) < 1.5, moved


@pytest.mark.parametrize(("gap", "bridged"), [(20, True), (21, False)])
def test_gaps_up_to_max_gap_s_are_bridged(walk, gap, bridged):
    P, _ = walk
    Q = P.copy()
    Q[300 : 300 + gap] = np.nan
    _, info = detect_events(Q, JOINT_NAMES, FPS, max_gap_s=0.2)
    if bridged:
        assert info["parts"] == [[0, N - 1]] and info["bridged_frames"] == list(range(300, 300 + gap))
    else:
        assert info["parts"] == [[0, 299], [300 + gap, N - 1]] and info["bridged_frames"] == []


def test_a_one_second_gap_splits_the_trial(walk):
    P, ev = walk
    Q = P.copy()
    Q[210:310] = np.nan
    got, info = detect_events(Q, JOINT_NAMES, FPS)
    assert info["parts"] == [[0, 209], [310, N - 1]] and info["bridged_frames"] == []
    assert got and not any(209 < e[2] < 310 for e in got)
    assert all(e[3] == pytest.approx(e[2] / FPS) for e in got)  # frames of the trial, not of the part


def test_a_one_second_gap_keeps_the_contact_events_of_each_part(walk):
    # The alternation check runs per part: when the last event before a gap and the first after
    # it are of the same kind on one side (gap 210-309: left toe off 186.2, then left toe off 313.2
    # just after the part starts), each part's contact events still alternate. Each part has its
    # own stance level and floor velocity, so its events move by up to a frame (10 ms): most by a
    # fraction, toe offs more, since the synthetic toe drags over the floor near the speed limit.
    P, ev = walk
    zeni = []
    for start in range(200, 320, 10):
        Q = P.copy()
        Q[start : start + 100] = np.nan
        got, info = detect_events(Q, JOINT_NAMES, FPS)
        if info["method"] != "contact":
            zeni.append(start)
            continue
        # away from the part ends (10 frames) the events are those of the whole trial
        lo, hi = start - 10, start + 110
        want = [e for e in ev if e[2] < lo or e[2] > hi]
        kept = [e for e in got if e[2] < lo or e[2] > hi]
        assert _kinds(kept) == _kinds(want), start
        np.testing.assert_allclose(_frames(kept), _frames(want), atol=1.0)
    assert zeni == [], f"gaps starting at these frames switched the whole trial to Zeni: {zeni}"


def test_missing_start_and_short_fragments(walk):
    P, _ = walk
    Q = P.copy()
    Q[:10] = np.nan  # not bridged: there is nothing before it
    Q[100:130] = np.nan
    Q[132:160] = np.nan  # leaves a 2-frame fragment 130-131, too short to search
    got, info = detect_events(Q, JOINT_NAMES, FPS)
    assert info["parts"] == [[10, 99], [160, N - 1]]
    assert info["bridged_frames"] == []
    assert all(10 <= e[2] <= 99 or 160 <= e[2] <= N - 1 for e in got)


def test_no_fitted_frame_gives_no_events(walk):
    P, _ = walk
    got, info = detect_events(np.full_like(P, np.nan), JOINT_NAMES, FPS)
    assert got == [] and info["parts"] == []


# --- Zeni fallback ---------------------------------------------------------------------------------------
#
# The contact rule always yields alternating events within one part (each contact run gives a heel
# strike and a toe off), and its stance level and belt velocity are estimated from the data, so
# scrambled heights (+0.3 m, heights inverted, heights lifted while the foot is slow, random
# heights) still give "contact" — with wrong events. What reliably makes it fail is a side
# without heel strike: here the left foot is frozen (a fit that lost it and left it planted), so
# it is "in contact" throughout. Zeni uses only horizontal positions, so its right-side events
# can be compared with the contact rule's on the intact motion.

HEEL_L, TOE_L = JOINT_NAMES.index("heel_l"), JOINT_NAMES.index("toe_l")


def _freeze_left_foot(P: np.ndarray, belt: float = 0.0) -> np.ndarray:
    Q = P.copy()
    t = np.arange(len(P)) / FPS
    for j in (HEEL_L, TOE_L):
        Q[:, j] = P[0, j]
        Q[:, j, 0] -= belt * t  # planted on the belt
    return Q


def test_zeni_when_a_side_has_no_heel_strike(walk):
    P, ev = walk
    got, info = detect_events(_freeze_left_foot(P), JOINT_NAMES, FPS)
    assert info["method"] == "zeni"
    kinds = [e[1] for e in got if e[0] == "r"]
    assert all(a != b for a, b in zip(kinds[:-1], kinds[1:], strict=False))
    hs, ref = _hs(got, "r"), _hs(ev, "r")
    assert hs.size == ref.size
    # The heel is most forward relative to the pelvis shortly before it touches: Zeni's heel
    # strikes are 2.4-4.0 frames (24-40 ms) early on this motion at 100 Hz, on every stride and
    # seed tried, so "within 2 frames" is not achievable. Bound: early by less than 50 ms.
    d = (hs - ref) / FPS
    assert np.all(d < 0.0) and np.all(d > -0.05), d
    assert all(e[3] == pytest.approx(e[2] / FPS) for e in got)


def _zeni_on_belt(P, belt):
    over_ground, info = detect_events(_freeze_left_foot(P), JOINT_NAMES, FPS)
    assert info["method"] == "zeni"
    Q = P.copy()
    Q[..., 0] -= belt * (np.arange(N) / FPS)[:, None]
    on_belt, info = detect_events(_freeze_left_foot(Q, belt), JOINT_NAMES, FPS)
    assert info["method"] == "zeni"
    a, b = _hs(over_ground, "r"), _hs(on_belt, "r")
    assert a.size == b.size, (a, b)
    # positions relative to the pelvis are the same; the direction (median pelvis velocity) turns a
    # little when the belt takes off part of x
    np.testing.assert_allclose(a, b, atol=0.05)


def test_zeni_on_a_slow_belt(walk):
    _zeni_on_belt(walk[0], 0.8)  # the pelvis still moves forwards at ≈ 0.4 m/s


def test_zeni_on_a_treadmill_with_the_pelvis_in_place(walk):
    # With the pelvis (nearly) in place the walking direction comes from the feet, which move
    # backwards in stance; the median pelvis velocity (≈ −3e-4 m/frame here) would point backwards.
    _zeni_on_belt(walk[0], 1.2)


# --- treadmill -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("belt", [1.2, 0.8])
def test_treadmill_gives_the_over_ground_events_and_parameters(walk, belt):
    P, ev = walk
    Q = P.copy()
    Q[..., 0] -= belt * (np.arange(N) / FPS)[:, None]  # every point moves with the belt
    if belt == 1.2:  # sanity of the construction: the pelvis stays (nearly) in place
        hips = 0.5 * (Q[:, JOINT_NAMES.index("hip_l"), 0] + Q[:, JOINT_NAMES.index("hip_r"), 0])
        assert np.ptp(hips) < 0.25
    got, info = detect_events(Q, JOINT_NAMES, FPS)
    assert info["method"] == "contact"
    assert _kinds(got) == _kinds(ev)
    np.testing.assert_allclose(_frames(got), _frames(ev), atol=1e-6)
    ground = spatiotemporal(ev, P, JOINT_NAMES, FPS)
    tread = spatiotemporal(got, Q, JOINT_NAMES, FPS)
    assert ground["treadmill_belt_speed_m_s"] == 0.0
    assert tread["treadmill_belt_speed_m_s"] == pytest.approx(belt, rel=0.01)
    for k in ("cadence_steps_per_min", "stride_length_m", "speed_m_s", "step_width_m", "stance_pct"):
        assert tread[k] == pytest.approx(ground[k], rel=0.01), k
    for s in "lr":
        assert tread["step_length_m"][s] == pytest.approx(ground["step_length_m"][s], rel=0.01)
    assert ground["speed_m_s"] == pytest.approx(1.2, rel=0.05)


# --- phase consistency ------------------------------------------------------------------------------------

# unequal strides; θ is sampled per frame, so its kinks sit on whole frames to be interpolated exactly
R_HS = [10.0, 121.0, 233.0, 342.0]
L_HS = [0.5 * (a + b) for a, b in zip(R_HS[:-1], R_HS[1:], strict=True)]  # 65.5, 177, 287.5
EVENTS = sorted(
    [("r", "heel_strike", f, f / FPS) for f in R_HS] + [("l", "heel_strike", f, f / FPS) for f in L_HS]
    + [("r", "toe_off", 80.0, 0.8), ("l", "toe_off", 140.0, 1.4)],
    key=lambda e: e[2],
)


def _theta(frames: np.ndarray, shift: float = 0.0) -> np.ndarray:
    """θ linear through the right heel strikes (θ = 0, 1, 2 … there), extrapolated at the ends."""
    k = np.arange(len(R_HS), dtype=float)
    th = np.interp(frames, R_HS, k)
    th = np.where(frames < R_HS[0], (frames - R_HS[0]) / (R_HS[1] - R_HS[0]), th)
    th = np.where(frames > R_HS[-1], k[-1] + (frames - R_HS[-1]) / (R_HS[-1] - R_HS[-2]), th)
    return th + shift


def test_phase_through_the_right_heel_strikes_is_consistent():
    f = np.arange(400, dtype=float)
    pc = phase_consistency(EVENTS, f, _theta(f))
    assert set(pc) == {"l", "r"}
    assert pc["r"]["n"] == 4 and pc["l"]["n"] == 3
    for s in "lr":
        assert pc[s]["offset_cycles"] == pytest.approx(0.0, abs=1e-9)
        assert pc[s]["rms_cycles"] == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(("shift", "offset"), [(0.1, 0.1), (-0.2, -0.2), (0.7, -0.3), (3.1, 0.1)])
def test_a_shifted_phase_gives_the_shift_as_offset(shift, offset):
    f = np.arange(400, dtype=float)
    pc = phase_consistency(EVENTS, f, _theta(f, shift))
    for s in "lr":
        assert pc[s]["offset_cycles"] == pytest.approx(offset, abs=1e-9)
        assert pc[s]["rms_cycles"] == pytest.approx(0.0, abs=1e-9)


def test_rms_is_the_spread_of_single_strikes():
    f = np.arange(400, dtype=float)
    th = _theta(f)
    jitter = [("r", "heel_strike", R_HS[0] + 0.05 * 111.0, 0.0), ("r", "heel_strike", R_HS[1], 0.0)]
    pc = phase_consistency(jitter, f, th)  # frac θ = 0.05 and 0.0: mean 0.025, deviations ±0.025
    assert pc["r"]["offset_cycles"] == pytest.approx(0.025, abs=1e-9)
    assert pc["r"]["rms_cycles"] == pytest.approx(0.025, abs=1e-9)
    assert "l" not in pc


def test_phase_consistency_without_phase_or_heel_strikes_is_none():
    f = np.arange(400, dtype=float)
    assert phase_consistency(EVENTS, f, np.full(400, np.nan)) is None
    assert phase_consistency([("r", "toe_off", 80.0, 0.8)], f, _theta(f)) is None
    # heel strikes outside the frames with a phase are not used
    th = _theta(f)
    th[:200] = np.nan
    pc = phase_consistency(EVENTS, f, th)
    assert pc["r"]["n"] == 2 and pc["l"]["n"] == 1


def test_phase_consistency_uses_frame_numbers():
    f = np.arange(400, dtype=float) + 1000
    shifted = [(s, e, fr + 1000, t) for s, e, fr, t in EVENTS]
    pc = phase_consistency(shifted, f, _theta(f - 1000, 0.1))
    assert pc["r"]["offset_cycles"] == pytest.approx(0.1, abs=1e-9)


# --- symmetry index ---------------------------------------------------------------------------------------


def _stepping(stance_l: float, stance_r: float, right_offset: float, stride_m: float = 1.4):
    """Heels that rest in stance and move linearly in swing; events by hand (100 Hz, stride 110 frames)."""
    T = 110.0
    hs = {"l": [10.0 + k * T for k in range(4)], "r": [65.0 + k * T - T for k in range(4)]}
    stance = {"l": stance_l, "r": stance_r}
    start = {"l": 0.0, "r": right_offset - stride_m}
    F = 400
    f = np.arange(F, dtype=float)
    joints = np.zeros((F, 2, 3))
    events = []
    for j, s in enumerate("lr"):
        kx, ky = [], []
        for k, h in enumerate(hs[s]):
            kx += [h, h + stance[s]]
            ky += [start[s] + k * stride_m] * 2
            if 0 <= h < F:
                events.append((s, "heel_strike", h, h / FPS))
            if 0 <= h + stance[s] < F:
                events.append((s, "toe_off", h + stance[s], (h + stance[s]) / FPS))
        joints[:, j, 0] = np.interp(f, kx, ky)
        joints[:, j, 1] = 0.05 if s == "l" else -0.05
    return sorted(events, key=lambda e: e[2]), joints, ["heel_l", "heel_r"]


def test_symmetry_index_is_zero_for_a_symmetric_gait():
    ev, joints, names = _stepping(66.0, 66.0, 0.7)
    st = spatiotemporal(ev, joints, names, FPS)
    assert st["treadmill_belt_speed_m_s"] == 0.0
    assert st["step_length_m"]["l"] == pytest.approx(0.7) and st["step_length_m"]["r"] == pytest.approx(0.7)
    assert st["double_support_pct"] == {"l": pytest.approx(20.0), "r": pytest.approx(20.0)}
    si = st["symmetry_index_pct"]
    assert set(si) == {"step_length", "stride_time_s", "stride_length_m", "stance_pct", "swing_pct",
                       "double_support_pct"}
    for k, v in si.items():
        assert v == pytest.approx(0.0, abs=1e-9), k


def test_symmetry_index_sign_left_longer_is_positive():
    ev, joints, names = _stepping(70.0, 62.0, 0.56)  # left: longer stance, longer step (0.84 vs 0.56)
    st = spatiotemporal(ev, joints, names, FPS)
    si = st["symmetry_index_pct"]
    assert st["step_length_m"]["l"] == pytest.approx(0.84) and st["step_length_m"]["r"] == pytest.approx(0.56)
    assert si["step_length"] == pytest.approx(100.0 * (0.84 - 0.56) / 0.7)  # +40 %
    L, R = 100 * 70 / 110, 100 * 62 / 110
    assert si["stance_pct"] == pytest.approx(100.0 * (L - R) / (0.5 * (L + R)))
    assert si["stance_pct"] > 0 and si["swing_pct"] < 0
    assert si["stride_time_s"] == pytest.approx(0.0, abs=1e-9)


def test_symmetry_index_of_the_mean_gait_without_variation():
    m = mean_gait(N, FPS, seed=0, variation=0.0)
    P = landmark_positions(MODEL, m.x, m.lengths, JOINT_NAMES)
    ev, _ = detect_events(P, JOINT_NAMES, FPS)
    si = spatiotemporal(ev, P, JOINT_NAMES, FPS)["symmetry_index_pct"]
    for k in ("stride_time_s", "stride_length_m", "step_length"):
        assert abs(si[k]) < 0.5, (k, si[k])
    # Stance, swing and double support are *not* ≈ 0 here (stance SI 6.6 %, swing −10 % for seed 0):
    # the contact rule's toe off of identical strides jumps between ≈ 62.4 and 70.4 frames after
    # the heel strike with the sub-frame sampling phase (the mean gait's toe brushes the floor in
    # early swing, the margin hovers near 0), so those are not asserted.


def test_symmetry_index_is_nan_without_values():
    st = spatiotemporal([], np.zeros((50, 2, 3)), ["heel_l", "heel_r"], FPS)
    assert all(np.isnan(v) for v in st["symmetry_index_pct"].values())


def test_not_a_walk_names_what_gives_it_away():
    from gaitfit.gait.events import not_a_walk

    assert not_a_walk({"stance_pct": 62.0, "step_width_m": 0.10}) is None  # a walk
    assert not_a_walk({"stance_pct": 48.0, "step_width_m": 0.33}) is None  # slow-ish, wide-based: still one
    assert not_a_walk({"stance_pct": float("nan"), "step_width_m": float("nan")}) is None  # nothing known
    # the UU rig's seated subject, measured as if walking
    why = not_a_walk({"stance_pct": 16.8, "step_width_m": 0.743})
    assert why == ("this does not look like walking: stance 17 % of the stride (a walk: 45–90 %), step width "
                   "0.74 m (a walk: under 0.45 m); the gait outcomes (events, spatio-temporal parameters, "
                   "scores) are not a gait's")  # fmt: skip
    assert "stance 35 %" in not_a_walk({"stance_pct": 35.0, "step_width_m": 0.1})  # running
