"""Gait outcomes of a fitted trial: computation, the files written, re-derivation from a results folder."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from gaitfit.body import landmark_positions, load_model
from gaitfit.errors import InputError
from gaitfit.gait.events import detect_events
from gaitfit.io.results import JOINT_NAMES, write_angles_csv, write_joints_csv, write_json
from gaitfit.pipeline.outcomes import OUTCOME_FILES, compute_outcomes, outcomes_from_results, write_outcomes
from gaitfit.synth.mean_gait import fourier_curve, mean_gait, mean_gait_coefficients

MODEL = load_model("legs")
FPS = 100.0
N = 600
SD_SI = 0.01  # σ̂ of every DOF: 0.01 m or 0.01 rad
CLASSES = ("VerySlow", "Slow", "Free", "Fast", "VeryFast")


@pytest.fixture(scope="module")
def trial():
    m = mean_gait(N, FPS, seed=0, variation=0.0)
    joints = landmark_positions(MODEL, m.x, m.lengths, JOINT_NAMES)
    return m.x, m.lengths, joints


@pytest.fixture(scope="module")
def norm_path(tmp_path_factory) -> Path:
    """A normative file in the Schwartz layout whose knee band is 40 ± 5° everywhere (no hip channel)."""
    rows = [[float(p), 35.0, 45.0] for p in range(0, 101, 2)]
    doc = {"Flat": {c: {"KneeAngles": {"X": rows, "Y": rows, "Z": rows}} for c in CLASSES}}
    p = tmp_path_factory.mktemp("norm") / "flat.json"
    p.write_text(json.dumps(doc))
    return p


def _compute(trial, norm_path, frames=None, phase=None, **kw):
    x, lengths, joints = trial
    frames = np.arange(N) if frames is None else frames
    phase = np.full(N, np.nan) if phase is None else phase
    return compute_outcomes(MODEL, lengths, frames, FPS, x, np.full_like(x, SD_SI), phase, joints,
                            normative_path=kw.pop("normative_path", norm_path), **kw)


@pytest.fixture(scope="module")
def outcomes(trial, norm_path):
    return _compute(trial, norm_path)


def test_events_are_those_of_detect_events(trial, outcomes):
    ev, info = detect_events(trial[2], JOINT_NAMES, FPS)
    assert outcomes.events == ev
    assert outcomes.event_info["method"] == info["method"] == "contact"
    assert outcomes.event_info["phase_consistency"] is None  # no θ
    assert outcomes.spatiotemporal["events_method"] == "contact"
    assert outcomes.spatiotemporal["speed_m_s"] == pytest.approx(1.3, rel=0.05)


def test_mean_knee_curve_is_the_mean_gait_knee_curve(outcomes):
    coef = mean_gait_coefficients()["dofs"]
    assert outcomes.dof_names == list(MODEL.dof_names)
    for s in "lr":
        c = outcomes.cycles[s]
        assert c.side == s and c.n_strides >= 4
        j = MODEL.dof_index(f"knee_flex_{s}")
        want = fourier_curve(coef["knee_flex"], c.percent / 100.0)  # degrees, φ = 0 at heel strike
        # the detected heel strike lies within ≈ 0.5 % of the cycle of φ = 0: ≤ 1.7° where the
        # knee curve is steepest
        assert np.max(np.abs(c.mean[:, j] - want)) < 2.5
        assert np.sqrt(np.mean((c.mean[:, j] - want) ** 2)) < 1.0
        assert np.nanmax(c.sd[:, j]) < 1.0  # identical strides (variation 0)


def test_cycles_are_in_degrees_and_metres_with_the_given_sd(outcomes):
    scale = np.array([math.degrees(1.0) if d.kind == "rotation" else 1.0 for d in MODEL.dofs])
    np.testing.assert_allclose(outcomes.dof_units, scale)
    for s in "lr":
        np.testing.assert_allclose(outcomes.cycles[s].meas_sd, np.broadcast_to(SD_SI * scale, (101, 12)),
                                   rtol=1e-12)
    c = outcomes.cycles["l"]
    assert 50.0 < c.mean[:, MODEL.dof_index("knee_flex_l")].max() < 70.0  # degrees, not radians
    assert 0.8 < c.mean[:, MODEL.dof_index("pelvis_tz")].mean() < 1.0  # metres


def test_frames_not_starting_at_zero(trial, norm_path, outcomes):
    o = _compute(trial, norm_path, frames=np.arange(N) + 500)
    assert [e[:2] for e in o.events] == [e[:2] for e in outcomes.events]
    for a, b in zip(o.events, outcomes.events, strict=True):
        assert a[2] == pytest.approx(b[2] + 500, abs=1e-9)
        assert a[3] == pytest.approx(a[2] / FPS)  # time_s = frame / fps (DESIGN §3)
    for s in "lr":
        np.testing.assert_allclose(o.cycles[s].mean, outcomes.cycles[s].mean, atol=1e-9)
        assert o.cycles[s].strides[0][0] == pytest.approx(outcomes.cycles[s].strides[0][0] + 500)
    for k in ("cadence_steps_per_min", "speed_m_s", "stride_length_m", "stance_pct"):
        assert o.spatiotemporal[k] == pytest.approx(outcomes.spatiotemporal[k], rel=1e-9)


def test_phase_consistency_of_a_phase_through_the_right_heel_strikes(trial, norm_path, outcomes):
    r = [e[2] for e in outcomes.events if e[0] == "r" and e[1] == "heel_strike"]
    frames = np.arange(N) + 500
    k = np.arange(len(r), dtype=float)
    theta = np.polyval(np.polyfit(r, k, 1), frames - 500.0) + 0.1  # equal strides (variation 0)
    o = _compute(trial, norm_path, frames=frames, phase=theta)
    pc = o.event_info["phase_consistency"]
    assert pc["r"]["offset_cycles"] == pytest.approx(0.1, abs=0.01)  # θ per frame, sub-frame strikes
    assert pc["r"]["rms_cycles"] < 0.01
    assert pc["r"]["n"] == len(r)
    assert pc["l"]["offset_cycles"] == pytest.approx(0.1, abs=0.02)  # left half a cycle later


def test_unfitted_frames_leave_their_strides_out(trial, norm_path, outcomes):
    x, lengths, joints = trial
    x, joints = x.copy(), joints.copy()
    hs = [e[2] for e in outcomes.events if e[0] == "l" and e[1] == "heel_strike"]
    bad = int(0.5 * (hs[1] + hs[2]))
    x[bad] = np.nan
    joints[bad] = np.nan  # bridged for the events
    o = compute_outcomes(MODEL, lengths, np.arange(N), FPS, x, np.full_like(x, SD_SI), np.full(N, np.nan),
                         joints, normative_path=norm_path)
    assert o.event_info["bridged_frames"] == [bad]
    assert o.cycles["l"].n_strides == outcomes.cycles["l"].n_strides - 1
    assert not any(abs(a - hs[1]) < 1e-6 and abs(b - hs[2]) < 1e-6 for a, b in o.cycles["l"].strides)
    assert np.isfinite(o.cycles["l"].mean).all()


def test_scores_with_a_normative_file(trial, outcomes, norm_path):
    sc = outcomes.scores
    lengths = trial[1]
    leg = sum(float(lengths[MODEL.length_index(n)]) for n in ("thigh", "shank", "ankle_height"))
    assert sc["normative"] == "Flat" and sc["normative_file"] == str(norm_path)
    assert sc["leg_length_m"] == pytest.approx(leg)
    v = outcomes.spatiotemporal["speed_m_s"]
    assert sc["dimensionless_speed"] == pytest.approx(v / math.sqrt(9.81 * leg))
    assert sc["speed_class"] == "Free"
    assert sc["variables"] == ["knee_flex_l", "knee_flex_r"]  # the only channel of the file
    for s in "lr":
        knee = outcomes.cycles[s].mean[::2, MODEL.dof_index(f"knee_flex_{s}")]  # at 0, 2, …, 100 %
        gvs = np.sqrt(np.mean((knee - 40.0) ** 2))
        assert sc["gvs_deg"][f"knee_flex_{s}"] == pytest.approx(gvs, rel=1e-9)
        assert sc["gps_deg"][s] == pytest.approx(sc["gvs_deg"][f"knee_flex_{s}"])


def test_scores_with_the_real_normative_file(trial, shared_data):
    path = shared_data / "normative" / "Schwartz2008.json"
    if not path.is_file():
        pytest.skip(f"normative file not found at {path}")
    o = _compute(trial, None, normative_path=path)
    sc = o.scores
    assert sc["speed_class"] == "Free" and sc["normative"] == "Schwartz2008"
    assert set(sc["variables"]) == {f"{d}_{s}" for d in ("hip_flex", "hip_add", "knee_flex", "ankle_flex")
                                    for s in "lr"}
    # the mean gait is the Schwartz free-speed mean: the thigh and knee curves agree to < 1° (hip
    # flexion only because the band is PiG hip flexion minus the ≈ 23° pelvic tilt)
    for s in "lr":
        assert sc["gvs_deg"][f"hip_flex_{s}"] < 1.0
        assert sc["gvs_deg"][f"knee_flex_{s}"] < 1.0
    assert sc["gps_deg"]["overall"] < 5.0


def test_an_explicit_missing_normative_file_raises(trial, tmp_path, monkeypatch):
    with pytest.raises(InputError, match="nothere.json"):
        _compute(trial, tmp_path / "nothere.json")
    # a wrong GAITFIT_NORMATIVE is an explicit path too: no silent fallback to another file
    monkeypatch.setenv("GAITFIT_NORMATIVE", str(tmp_path / "envmissing.json"))
    with pytest.raises(InputError, match="envmissing.json"):
        _compute(trial, None, normative_path=None)


def test_no_scores_without_strides(trial, norm_path):
    x, lengths, joints = trial
    n = 60  # 0.6 s: less than a stride on each side
    o = compute_outcomes(MODEL, lengths, np.arange(n), FPS, x[:n], np.full_like(x[:n], SD_SI),
                         np.full(n, np.nan), joints[:n], normative_path=norm_path)
    assert all(c.n_strides == 0 for c in o.cycles.values())
    assert o.scores is None


# --- files --------------------------------------------------------------------------------------------


def test_write_outcomes_files_round_trip(tmp_path, outcomes):
    written = write_outcomes(tmp_path, outcomes)
    assert [p.name for p in written] == list(OUTCOME_FILES)
    assert all(p.is_file() and p.parent == tmp_path for p in written)

    with open(tmp_path / "events.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["side", "event", "frame", "time_s"]
    back = [(s, e, float(fr), float(t)) for s, e, fr, t in rows[1:]]
    assert back == outcomes.events  # repr: exact

    st = json.loads((tmp_path / "spatiotemporal.json").read_text())
    for k in ("cadence_steps_per_min", "speed_m_s", "stride_length_m", "step_width_m", "stance_pct",
              "swing_pct", "treadmill_belt_speed_m_s", "events_method"):
        assert st[k] == pytest.approx(outcomes.spatiotemporal[k]), k
    assert st["step_length_m"] == pytest.approx(outcomes.spatiotemporal["step_length_m"])
    assert st["events"]["method"] == "contact" and st["events"]["parts"] == [[0, N - 1]]
    assert "events" not in outcomes.spatiotemporal  # the outcome itself is not changed

    with open(tmp_path / "cycles.csv", newline="") as f:
        rows = list(csv.reader(f))
    names = MODEL.dof_names
    assert len(names) == 12
    stats = [f"{n}_{k}" for n in names for k in ("mean", "sd", "meas_sd")]
    assert rows[0] == ["side", "percent", "n_strides", *stats]
    body = rows[1:]
    assert len(body) == 202
    for s in "lr":
        mine = [r for r in body if r[0] == s]
        assert len(mine) == 101
        c = outcomes.cycles[s]
        assert [float(r[1]) for r in mine] == list(c.percent)
        assert {int(r[2]) for r in mine} == {c.n_strides}
        vals = np.array([[float(v) for v in r[3:]] for r in mine]).reshape(101, 12, 3)
        np.testing.assert_array_equal(vals[..., 0], c.mean)
        np.testing.assert_array_equal(vals[..., 1], c.sd)
        np.testing.assert_array_equal(vals[..., 2], c.meas_sd)

    sc = json.loads((tmp_path / "scores.json").read_text())
    assert sc["gps_deg"] == pytest.approx(outcomes.scores["gps_deg"])
    assert sc["speed_class"] == outcomes.scores["speed_class"]


def test_nan_is_written_as_empty_fields_and_null(tmp_path, trial, norm_path):
    x, lengths, joints = trial
    n = 60
    o = compute_outcomes(MODEL, lengths, np.arange(n), FPS, x[:n], np.full_like(x[:n], SD_SI),
                         np.full(n, np.nan), joints[:n], normative_path=norm_path)
    write_outcomes(tmp_path, o)
    with open(tmp_path / "cycles.csv", newline="") as f:
        rows = list(csv.reader(f))[1:]
    assert len(rows) == 202 and all(r[2] == "0" and all(v == "" for v in r[3:]) for r in rows)
    st = json.loads((tmp_path / "spatiotemporal.json").read_text())
    assert st["stride_length_m"] is None  # no complete stride


def test_scores_json_of_an_earlier_run_is_removed(tmp_path, outcomes):
    write_outcomes(tmp_path, outcomes)
    assert (tmp_path / "scores.json").is_file()
    written = write_outcomes(tmp_path, dataclasses.replace(outcomes, scores=None))
    assert not (tmp_path / "scores.json").exists()
    assert [p.name for p in written] == ["events.csv", "spatiotemporal.json", "cycles.csv"]
    write_outcomes(tmp_path, dataclasses.replace(outcomes, scores=None))  # nothing to remove: fine


# --- re-derivation from a results folder ---------------------------------------------------------------


def _results_folder(folder: Path, trial, frames=None) -> Path:
    x, lengths, joints = trial
    frames = np.arange(N) if frames is None else frames
    folder.mkdir(parents=True, exist_ok=True)
    write_angles_csv(folder / "angles.csv", MODEL, frames, FPS, x, np.full_like(x, SD_SI))
    write_joints_csv(folder / "joints.csv", frames, FPS, joints)
    write_json(folder / "fit.json", {"fps": FPS, "segment_lengths_m": {
        n: {"value": float(lengths[i]), "sd": 0.001} for i, n in enumerate(MODEL.length_names)}})
    return folder


def test_outcomes_from_results_rederive_the_outcomes(tmp_path, trial, norm_path, outcomes):
    folder = _results_folder(tmp_path / "res", trial)
    o = outcomes_from_results(folder, normative_path=str(norm_path))
    assert [e[:2] for e in o.events] == [e[:2] for e in outcomes.events]
    np.testing.assert_allclose([e[2] for e in o.events], [e[2] for e in outcomes.events], atol=1e-6)
    for s in "lr":
        np.testing.assert_allclose(o.cycles[s].mean, outcomes.cycles[s].mean, atol=1e-9)
        np.testing.assert_allclose(o.cycles[s].meas_sd, outcomes.cycles[s].meas_sd, rtol=1e-9)
    assert o.scores["gps_deg"] == pytest.approx(outcomes.scores["gps_deg"])
    assert o.event_info["phase_consistency"] is None  # empty phase column


def test_outcomes_from_results_keeps_frame_numbers(tmp_path, trial, norm_path, outcomes):
    folder = _results_folder(tmp_path / "res", trial, frames=np.arange(N) + 200)
    o = outcomes_from_results(folder, normative_path=str(norm_path))
    np.testing.assert_allclose([e[2] for e in o.events], [e[2] + 200 for e in outcomes.events], atol=1e-6)


@pytest.mark.parametrize("missing", ["angles.csv", "joints.csv", "fit.json"])
def test_outcomes_from_results_names_the_missing_file(tmp_path, trial, missing):
    folder = _results_folder(tmp_path / "res", trial)
    (folder / missing).unlink()
    with pytest.raises(InputError, match=missing):
        outcomes_from_results(folder)


@pytest.mark.parametrize("content", ["{broken", '{"segment_lengths_m": {}}', '{"fps": 100}',
                                     '{"fps": "fast", "segment_lengths_m": {}}'])
def test_outcomes_from_results_bad_fit_json(tmp_path, trial, content):
    folder = _results_folder(tmp_path / "res", trial)
    (folder / "fit.json").write_text(content)
    with pytest.raises(InputError, match="fit.json"):
        outcomes_from_results(folder)
