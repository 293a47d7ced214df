"""Contact events, spatio-temporal parameters and event comparison."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, load_model
from gaitfit.gait.events import compare_events, contact_events, spatiotemporal
from gaitfit.io.mocap import JOINT_NAMES
from gaitfit.synth.mean_gait import mean_gait

MODEL = load_model("legs")
KEYS = ["cadence_steps_per_min", "speed_m_s", "stride_length_m", "step_length_m", "step_width_m",
        "stance_pct", "swing_pct", "double_support_pct"]  # fmt: skip


@pytest.fixture(scope="module")
def walk():
    m = mean_gait(400, 100.0, speed_m_s=1.2, cadence_steps_per_min=105.0, step_width_m=0.12, seed=2)
    P = landmark_positions(MODEL, m.x, m.lengths, JOINT_NAMES)
    return m, P, contact_events(MODEL, m.x, m.lengths, m.fps)


def test_events_alternate_and_subframe(walk):
    m, _, ev = walk
    assert all(e[0] in "lr" and e[1] in ("heel_strike", "toe_off") for e in ev)
    assert any(abs(e[2] - round(e[2])) > 1e-6 for e in ev)  # sub-frame
    for e in ev:
        assert e[3] == pytest.approx(e[2] / m.fps)
    for s in "lr":
        kinds = [e[1] for e in ev if e[0] == s]
        assert all(a != b for a, b in zip(kinds[:-1], kinds[1:], strict=False))  # HS, TO alternate


def test_spatiotemporal_matches_requested(walk):
    m, P, ev = walk
    st = spatiotemporal(ev, P, JOINT_NAMES, m.fps)
    assert all(k in st for k in KEYS)
    assert set(st["step_length_m"]) == {"l", "r"} and set(st["double_support_pct"]) == {"l", "r"}
    assert st["cadence_steps_per_min"] == pytest.approx(105.0, rel=0.05)
    assert st["speed_m_s"] == pytest.approx(1.2, rel=0.08)
    assert st["stride_length_m"] == pytest.approx(1.2 / (105 / 120), rel=0.08)
    assert st["step_width_m"] == pytest.approx(0.12, abs=0.02)
    steps = st["step_length_m"]["l"] + st["step_length_m"]["r"]
    assert steps == pytest.approx(st["stride_length_m"], rel=0.1)
    # stance from foot contact; nominal 60 %, the rigid toe brushing the floor in early swing
    # makes the contact-based value longer (measured ≈ 65-75 %)
    assert 55.0 < st["stance_pct"] < 80.0
    assert st["stance_pct"] + st["swing_pct"] == pytest.approx(100.0)


def test_compare_events():
    truth = [("l", "heel_strike", 10.2, 0.1), ("r", "toe_off", 20.0, 0.2), ("l", "toe_off", 70.0, 0.7)]
    rec = [("l", "heel_strike", 11.0, 0.11), ("r", "toe_off", 19.0, 0.19), ("r", "heel_strike", 50.0, 0.5)]
    c = compare_events(truth, rec, tolerance_frames=3)
    assert [(p[0], p[1]) for p in c["pairs"]] == [("l", "heel_strike"), ("r", "toe_off")]
    assert c["pairs"][0][4] == pytest.approx(-0.8)
    assert c["max_abs_diff"] == pytest.approx(1.0)
    assert c["unmatched_recorded"] == [("r", "heel_strike", 50.0, 0.5)]
    assert len(c["unmatched_truth"]) == 1 and not c["all_matched"]


def test_no_events_when_standing():
    x = np.tile(MODEL.default_state(), (50, 1))
    x[:, MODEL.dof_index("knee_flex_l")] = x[:, MODEL.dof_index("knee_flex_r")] = 0.0
    L = np.asarray(__import__("gaitfit.body", fromlist=["x"]).lengths_from_height(MODEL, 1.75))
    x[:, MODEL.dof_index("pelvis_tz")] = (
        L[MODEL.length_index("thigh")]
        + L[MODEL.length_index("shank")]
        + L[MODEL.length_index("ankle_height")]
    )
    assert contact_events(MODEL, x, L, 50.0) == []
    st = spatiotemporal([], landmark_positions(MODEL, x, L, JOINT_NAMES), JOINT_NAMES, 50.0)
    assert np.isnan(st["cadence_steps_per_min"])


def test_a_trial_shorter_than_a_stride_still_has_cadence_and_speed():
    from gaitfit.body import landmark_positions, load_model
    from gaitfit.gait.events import contact_events, spatiotemporal
    from gaitfit.io.results import JOINT_NAMES
    from gaitfit.synth.mean_gait import mean_gait

    model = load_model("legs")
    figures = []
    for n in (60, 400):  # 1.2 s (one step pair) and 8 s at 50 Hz
        t = mean_gait(n, 50.0, seed=1)
        ev = contact_events(model, t.x, t.lengths, 50.0)
        st = spatiotemporal(ev, landmark_positions(model, t.x, t.lengths, JOINT_NAMES), JOINT_NAMES, 50.0)
        figures.append((st["cadence_steps_per_min"], st["speed_m_s"]))
    (c_short, v_short), (c_long, v_long) = figures
    assert c_short == pytest.approx(c_long, rel=0.05) and v_short == pytest.approx(v_long, rel=0.05)


def test_walking_towards_minus_x_with_a_failed_frame_at_the_first_heel_strike(walk):
    # the walking direction came from the heels at the first and last heel strike: one nan there
    # made it +x, and every step length of a walk towards −x negative
    m, P, ev = walk
    P = P * np.array([-1.0, -1.0, 1.0])  # turned by 180° about z: walking towards −x
    first = min(e[2] for e in ev if e[1] == "heel_strike")
    P[int(np.floor(first)) : int(np.floor(first)) + 2] = np.nan
    st = spatiotemporal(ev, P, JOINT_NAMES, m.fps)
    ref = spatiotemporal(ev, walk[1], JOINT_NAMES, m.fps)
    for s in "lr":
        assert st["step_length_m"][s] == pytest.approx(ref["step_length_m"][s], rel=0.05)
        assert st["step_length_m"][s] > 0.5
