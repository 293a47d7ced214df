"""``gaitfit analyze --motion-model fourier`` on a small synthetic trial of more than one stride."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaitfit.body import load_model
from gaitfit.fit.model_error import model_error_sd
from gaitfit.io.results import read_angles_csv

REPO = Path(__file__).resolve().parents[2]
JOINTS = slice(4, 12)  # the eight joint angles


def gaitfit(*args: str, env_normative: str | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, GAITFIT_NORMATIVE=env_normative) if env_normative else None
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True, timeout=900, env=env
    )


@pytest.fixture(scope="module")
def runs(walk36, tmp_path_factory):
    """The shared 36-frame (1.4 s) walk analysed with the motion model, with the segment lengths
    in its adjustment, and frame by frame.

    The per-frame analysis is a forced re-run over a copy of the motion model's results with a
    stale report and scores beside them (what test_forced_rerun_leaves_nothing_of_the_earlier_analysis
    looks at).
    """
    root = tmp_path_factory.mktemp("motion")
    out = {}
    lengths = ("--sequence-lengths", "hip_half_width,thigh,shank,ankle_height")
    for name, extra in (("fourier", ()), ("lengths", lengths)):
        proc = gaitfit("analyze", str(walk36), "--out", str(root / name), *extra)
        assert proc.returncode == 0, proc.stderr
        out[name] = (root / name, proc.stdout)
    shutil.copytree(root / "fourier", root / "none")
    (root / "none" / "report.html").write_text("<html>old</html>")
    (root / "none" / "scores.json").write_text('{"stale": true}')
    proc = gaitfit("analyze", str(walk36), "--out", str(root / "none"), "--motion-model", "none", "--force")
    assert proc.returncode == 0, proc.stderr
    out["none"] = (root / "none", proc.stdout)
    return walk36, out


def truth_heel_strikes(trial: Path) -> np.ndarray:
    with (trial / "ground_truth" / "events.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return np.array([float(r["frame"]) for r in rows if r["side"] == "r" and r["event"] == "heel_strike"])


def test_motion_model_results_folder(runs):
    trial, out = runs
    res, stdout = out["fourier"]
    assert "motion model: K = " in stdout and "converged" in stdout
    checker = REPO.parent / "shared" / "tools" / "check_folder.py"
    if checker.exists():
        check = subprocess.run(
            [sys.executable, str(checker), "results", str(res)], capture_output=True, text=True
        )
        assert check.returncode == 0, check.stdout
    fit = json.loads((res / "fit.json").read_text())
    m = fit["motion"]
    assert fit["motion_model"] == "fourier" and m["status"] == "converged"
    assert m["cyclic"] == ["pelvis_tz", "hip_flex_l", "knee_flex_l", "ankle_flex_l", "hip_flex_r",
                           "knee_flex_r", "ankle_flex_r"]  # fmt: skip
    hs = truth_heel_strikes(trial)
    stride = float(np.mean(np.diff(hs))) / 25.0
    assert m["stride_period_s"] == pytest.approx(stride, rel=0.02)
    assert m["cadence_steps_per_min"] == pytest.approx(120.0 / stride, rel=0.02)
    # the motion model is surer than one frame on its own (R10.3, fig. 10.19)
    cmp = m["per_frame_vs_sequence"]
    for dof in ("hip_flex_l", "knee_flex_l", "hip_flex_r", "knee_flex_r", "pelvis_tz"):
        assert cmp[dof]["mean_sd_sequence"] < cmp[dof]["mean_sd_per_frame"]
    assert fit["uncertainty"]["sd_inflation"] > 1.0
    # the contour model's own error is in every σ̂ (gaitfit/fit/model_error.py)
    legs = load_model("legs")
    floor = model_error_sd(legs)
    assert fit["uncertainty"]["model_error_sd"] == {"pelvis_tx": 3.0, "pelvis_tz": 6.0, "pelvis_rz": 0.5,
        "hip_flex_l": 0.5, "hip_add_l": 0.5, "knee_flex_l": 0.5, "ankle_flex_l": 0.5, "hip_flex_r": 0.5,
        "hip_add_r": 0.5, "knee_flex_r": 0.5, "ankle_flex_r": 0.5}  # fmt: skip
    sd = read_angles_csv(res / "angles.csv", legs)["sd"]
    ok = np.isfinite(sd).all(axis=1)
    assert ok.any() and np.all(sd[ok] >= floor * (1 - 1e-6))


def test_motion_model_beats_per_frame_and_recovers_the_phase(runs):
    trial, out = runs
    legs = load_model("legs")
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    seq = read_angles_csv(out["fourier"][0] / "angles.csv", legs)
    per = read_angles_csv(out["none"][0] / "angles.csv", legs)
    assert np.all(np.isfinite(seq["x"])) and np.all(np.isfinite(seq["sd"]))
    rmse = lambda x: float(np.sqrt(np.nanmean(np.degrees(x[:, JOINTS] - truth[:, JOINTS]) ** 2)))  # noqa: E731
    assert rmse(seq["x"]) < rmse(per["x"])
    assert rmse(seq["x"]) < 3.0
    # phase: strides since a right heel strike; against the truth's (0 at each strike, linear
    # between) up to a constant — the origin's rule (heel furthest ahead) is about a frame early
    phase = seq["phase"]
    assert np.all(np.isfinite(phase)) and np.all(np.diff(phase) > 0)
    assert np.all(np.isnan(per["phase"]))
    hs = truth_heel_strikes(trial)
    frames = np.arange(len(phase))
    inside = (frames >= hs[0]) & (frames <= hs[-1])
    d = phase[inside] - np.interp(frames[inside], hs, np.arange(hs.size))
    d -= np.round(d)
    assert np.max(np.abs(d - np.median(d))) < 0.02
    assert abs(np.median(d)) < 0.08


def test_lengths_estimated_in_the_sequence_adjustment(runs):
    trial, out = runs
    fit = json.loads((out["lengths"][0] / "fit.json").read_text())
    held = json.loads((out["fourier"][0] / "fit.json").read_text())
    names = ["hip_half_width", "thigh", "shank", "ankle_height"]
    assert fit["motion"]["lengths_estimated"] == names and held["motion"]["lengths_estimated"] == []
    assert fit["motion"]["status"] == "converged"
    for nm in names:
        got, before = fit["segment_lengths_m"][nm], held["segment_lengths_m"][nm]
        assert got["estimated_in"] == "sequence adjustment" and before["estimated_in"] != got["estimated_in"]
        floor = got.get("model_error_sd", 0.0)  # the cone model's length error (gaitfit/fit/model_error.py)
        assert floor == {"hip_half_width": 0.002, "thigh": 0.014, "shank": 0.018}.get(nm, 0.0)
        assert 0 < np.sqrt(got["sd"] ** 2 - floor**2) < 0.01
        prior = fit["motion"]["length_priors_m"][nm]
        assert prior["value"] == before["value"]
        assert abs(got["value"] - before["value"]) < 0.03
    assert fit["segment_lengths_m"]["foot"] == held["segment_lengths_m"]["foot"]
    # the lengths' uncertainty reaches the states: the rows' σ̂ of the pelvis height grows (the
    # camera jackknife of the held lengths brings the shape fit's length errors in either way)
    rows = [f["uncertainty"]["camera_jackknife"]["pelvis_tz"]["rows_sd_m"] for f in (fit, held)]
    assert rows[0] > rows[1]
    legs = load_model("legs")
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    x = read_angles_csv(out["lengths"][0] / "angles.csv", legs)["x"]
    assert float(np.sqrt(np.nanmean(np.degrees(x[:, JOINTS] - truth[:, JOINTS]) ** 2))) < 3.0


LONG_FPS, LONG_FRAMES = 15, 54  # 3.6 s: 3.3 strides in windows of 2, at a low frame rate (R1.4)


def test_long_trial_in_windows(tmp_path):
    """3.6 s (3.3 strides) in windows of 2 strides: one continuous phase, no seam in the angles."""
    from gaitfit.pipeline.analyze import AnalyzeOptions, run_analyze
    from gaitfit.pipeline.motion_fit import MotionModelOptions

    trial = tmp_path / "walk"
    proc = gaitfit("synth", str(trial), "--frames", str(LONG_FRAMES), "--fps", str(LONG_FPS),
                   "--width", "320", "--height", "240", "--seed", "4", "--lossless")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    motion = MotionModelOptions(window_strides=2, window_overlap_strides=0.6)
    fit = run_analyze(trial, tmp_path / "res", AnalyzeOptions(overlay_frames=0, motion=motion))
    wins = fit["motion"]["windows"]
    assert len(wins) == 2 and wins[0]["frames"][0] == 0 and wins[-1]["frames"][1] == LONG_FRAMES
    assert wins[1]["frames"][0] < wins[0]["frames"][1]  # they overlap
    assert all(w["status"] == "converged" for w in wins)
    hs = truth_heel_strikes(trial)
    stride = float(np.mean(np.diff(hs))) / LONG_FPS
    assert fit["motion"]["cadence_steps_per_min"] == pytest.approx(120.0 / stride, rel=0.02)
    legs = load_model("legs")
    got = read_angles_csv(tmp_path / "res" / "angles.csv", legs)
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    phase = got["phase"]
    assert np.all(np.diff(phase) > 0)
    frames = np.arange(LONG_FRAMES)
    inside = (frames >= hs[0]) & (frames <= hs[-1])
    d = phase[inside] - np.interp(frames[inside], hs, np.arange(hs.size))
    d -= np.round(d)
    assert np.max(np.abs(d - np.median(d))) < 0.03
    err = np.degrees(got["x"][:, JOINTS] - truth[:, JOINTS])
    assert np.sqrt(np.mean(err**2)) < 4.0
    # no seam: the error does not jump between neighbouring frames more than elsewhere
    jumps = np.abs(np.diff(err, axis=0)).max(axis=1)
    at_seam = np.zeros(jumps.size, bool)
    at_seam[wins[1]["frames"][0] - 1 : wins[0]["frames"][1]] = True
    assert jumps[at_seam].max() <= 1.5 * jumps[~at_seam].max() + 1.0
    assert np.all(np.isfinite(got["sd"]))


def test_gait_outcomes_and_exports_of_the_analysis(runs):
    """analyze ends with events, spatio-temporal parameters, cycles and the export files."""
    from gaitfit.gait.events import compare_events
    from gaitfit.io.c3d import read_results_c3d
    from gaitfit.io.results import read_events_csv

    trial, out = runs
    res = out["fourier"][0]
    truth, got = read_events_csv(trial / "ground_truth" / "events.csv"), read_events_csv(res / "events.csv")
    cmp = compare_events(truth, got, tolerance_frames=1.5)
    assert cmp["all_matched"] and not cmp["unmatched_truth"], cmp
    assert np.mean(np.abs([p[4] for p in cmp["pairs"]])) < 1.0
    st = json.loads((res / "spatiotemporal.json").read_text())
    tt = json.loads((trial / "ground_truth" / "spatiotemporal.json").read_text())
    for key in ("cadence_steps_per_min", "speed_m_s"):
        assert st[key] == pytest.approx(tt[key], rel=0.03), key
    assert st["events_method"] == "contact"
    with (res / "cycles.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 202 and {r["side"] for r in rows} == {"l", "r"}
    c3d = read_results_c3d(res / "trial.c3d")
    assert c3d["fps"] == 25.0 and len(c3d["events"]) == len(got)
    for name in ("trial.trc", "trial.mot", "trial.bvh", "cameras.toml"):
        assert (res / name).stat().st_size > 0, name
    # the outcomes of the per-frame analysis are written too, and a re-run with --force replaces them
    assert (out["none"][0] / "events.csv").exists()


def test_forced_rerun_leaves_nothing_of_the_earlier_analysis(runs, tmp_path):
    """--force replaces the results; an outcome the new run lacks and the old report are removed."""
    trial, out = runs
    res = tmp_path / "res"
    shutil.copytree(out["fourier"][0], res)
    (res / "report.html").write_text("<html>old</html>")
    proc = gaitfit("analyze", str(trial), "--out", str(res), "--motion-model", "none", "--force",
                   env_normative="/dev/null/none.json")  # fmt: skip
    assert proc.returncode == 2 and "none.json" in proc.stderr  # a wrong normative file: refused first
    assert (res / "report.html").exists()  # … and nothing was touched
    # the fixture's per-frame run was forced over the motion model's results, a report and scores
    res = out["none"][0]
    assert not (res / "report.html").exists()
    assert json.loads((res / "fit.json").read_text())["motion_model"] == "none"
    scores = res / "scores.json"  # rewritten, or removed when this run has no scores
    assert not scores.exists() or "stale" not in scores.read_text()
