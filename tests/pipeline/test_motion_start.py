"""The motion model's start from per-frame fits that hold a gross outlier (a collapsed leg)."""

from __future__ import annotations

import numpy as np

from gaitfit.body import load_model
from gaitfit.pipeline.motion_fit import (
    CYCLIC,
    MotionModelOptions,
    initial_motion,
    outlier_frames,
    stride_period,
)
from gaitfit.synth import mean_gait

FPS = 25.0


def _fits(seed: int = 0) -> tuple[np.ndarray, list[str], list[str]]:
    """60 frames of the mean gait with 1° / 3 mm of per-frame fit noise."""
    model = load_model("legs_cones")
    x = mean_gait(60, FPS).x.copy()
    rng = np.random.default_rng(seed)
    kinds = [d.kind for d in model.dofs]
    x += rng.normal(0.0, 1.0, x.shape) * np.where(np.array(kinds) == "rotation", np.radians(1.0), 0.003)
    return x, list(model.dof_names), kinds


def test_outlier_frames_finds_a_collapsed_leg_and_nothing_in_clean_fits():
    x, names, kinds = _fits()
    cyc = [names.index(c) for c in CYCLIC]
    floor = np.array([np.radians(2.0) if kinds[i] == "rotation" else 0.01 for i in cyc])
    T = stride_period(x, FPS, names, MotionModelOptions())[0]  # as the motion model finds it
    theta = np.arange(60) / (FPS * T)
    assert outlier_frames(theta, x[:, cyc], 6, floor).size == 0
    bad = x.copy()
    k = names.index("knee_flex_l")
    bad[35, k] -= np.radians(50.0)  # the swinging knee pulled straight onto the standing leg
    bad[12, names.index("pelvis_tz")] += 0.08
    bad[20] = np.nan  # not fitted: not an outlier
    np.testing.assert_array_equal(outlier_frames(theta, bad[:, cyc], 6, floor), [12, 35])


def test_initial_motion_starts_outlier_frames_from_the_periodic_model():
    x, names, kinds = _fits(1)
    k = names.index("knee_flex_l")
    a = names.index("hip_add_l")
    bad = x.copy()
    bad[35, k] -= np.radians(50.0)
    bad[35, a] += np.radians(15.0)  # a sequence-variable DOF of the same fit
    opts = MotionModelOptions()  # K by BIC, as analyze does
    clean_layout, c0, _ = initial_motion(x, FPS, names, opts, dof_kinds=kinds)
    layout, v0, summary = initial_motion(bad, FPS, names, opts, dof_kinds=kinds)
    assert summary["start_outliers"] == [35]
    X = layout.states(v0)
    clean = clean_layout.states(c0)
    # the frame starts from the periodic model (no correction) and its neighbours' adduction …
    assert abs(np.degrees(X[35, k] - x[35, k])) < 4.0
    assert abs(np.degrees(X[35, a] - 0.5 * (x[34, a] + x[36, a]))) < 1e-9
    assert np.all(layout.corrections(v0)[35] == 0.0)
    # … and the coefficients are those of the clean fits but for frame 35's share
    others = np.delete(np.arange(60), 35)
    np.testing.assert_allclose(np.delete(X, 35, axis=0)[:, k], clean[others, k], atol=np.radians(0.2))
    # without the kinds the per-frame fit is taken as it is (the old behaviour, for the API)
    plain_layout, w0, plain = initial_motion(bad, FPS, names, opts)
    assert plain["start_outliers"] == []
    assert abs(np.degrees(plain_layout.states(w0)[35, k] - bad[35, k])) < 1e-6

