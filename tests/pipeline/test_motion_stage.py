"""Windows of strides for long trials (ch. 8.2.2) and their blending weights."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.pipeline.motion_fit import MotionModelOptions
from gaitfit.pipeline.motion_stage import _weights, windows


def test_short_trials_are_one_window():
    opts = MotionModelOptions()  # 5 strides per window
    assert windows(80, 25.0, 1.07, opts) == [(0, 80)]
    assert windows(200, 25.0, 1.07, opts) == [(0, 200)]  # 7.5 strides < 1.5 × 5
    assert windows(600, 50.0, 1.07, MotionModelOptions(window_strides=None)) == [(0, 600)]


@pytest.mark.parametrize(("n", "fps", "stride"), [(600, 50.0, 1.07), (1206, 100.0, 1.1), (300, 25.0, 0.9)])
def test_windows_cover_the_trial_with_overlaps(n, fps, stride):
    opts = MotionModelOptions(window_strides=4, window_overlap_strides=1.0)
    r = windows(n, fps, stride, opts)
    assert len(r) >= 2
    W = round(4 * stride * fps)
    assert r[0][0] == 0 and r[-1][1] == n
    for (a0, b0), (a1, b1) in zip(r, r[1:], strict=False):
        assert b0 - a0 == W and b1 - a1 == W
        assert a0 < a1 < b0  # neighbours overlap …
        assert b0 - a1 >= round(stride * fps)  # … by a stride at least
    w = _weights(r, n)
    total = w.sum(axis=0)
    assert np.all(total > 0)
    # weights ramp linearly across an overlap and sum to one there
    a1, b0 = r[1][0], r[0][1]
    np.testing.assert_allclose(total[a1:b0], 1.0)
    assert np.all(np.diff(w[0, a1:b0]) < 0) and np.all(np.diff(w[1, a1:b0]) > 0)
    assert np.all(w[0, :a1] == 1.0)


def test_window_options_are_checked():
    with pytest.raises(InputError, match="window"):
        MotionModelOptions(window_strides=1)
    with pytest.raises(InputError, match="window overlap"):
        MotionModelOptions(window_strides=3, window_overlap_strides=2.5)


def test_frame_disagreement_is_the_rms_over_the_frames_with_a_fit():
    from gaitfit.pipeline.motion_stage import frame_disagreement

    rng = np.random.default_rng(0)
    seq = rng.normal(size=(50, 3))
    d = np.array([0.01, 0.02, 0.0])
    frames = seq + d * rng.choice([-1.0, 1.0], size=(50, 3))
    frames[10:15, 0] = np.nan  # frames without a per-frame fit do not count
    frames[:, 2] = np.nan  # nor does a DOF never fitted
    got = frame_disagreement(frames, seq)
    np.testing.assert_allclose(got[:2], d[:2], rtol=1e-12)
    assert np.isnan(got[2])
