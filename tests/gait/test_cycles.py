"""Normalisation of strides to the gait cycle: mean, stride-to-stride SD and measurement σ̂."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.gait.cycles import PERCENT, normalise

# sub-frame heel strikes with unequal stride times (frames)
HS = np.array([7.3, 98.65, 192.1, 281.4, 374.95, 466.2])
OFFSETS = np.array([0.3, -0.2, 0.5, 0.0, -0.4])  # one per stride
N_FRAMES = 480
# linear interpolation error ≤ h²/8 · max|y''| with h = 1 frame, strides ≥ 89 frames:
# (2π/89)² · (1 + 2·0.5) / 8 ≈ 1.3e-3
TOL = 2e-3


def _signal(frames: np.ndarray) -> np.ndarray:
    """y = sin 2πφ + c_k sin² πφ in stride k (φ: fraction of the stride), continued periodically.

    Continuous at the heel strikes, so stride-specific offsets do not leak into neighbours; the
    stride-to-stride SD at percent p is SD(c)·sin²(πp/100).
    """
    y = np.zeros((frames.size, 2))
    for k, (a, b) in enumerate(zip(HS[:-1], HS[1:], strict=True)):
        inside = (frames >= (a if k else -np.inf)) & (frames < (b if k < len(HS) - 2 else np.inf))
        ph = (frames[inside] - a) / (b - a)
        y[inside, 0] = np.sin(2 * np.pi * ph) + OFFSETS[k] * np.sin(np.pi * ph) ** 2
        y[inside, 1] = 10.0 * np.cos(2 * np.pi * ph)
    return y


@pytest.fixture(scope="module")
def signal():
    f = np.arange(N_FRAMES, dtype=float)
    return _signal(f), np.full((N_FRAMES, 2), 0.25)


def test_known_periodic_signal_is_recovered_at_every_percent(signal):
    y, sd = signal
    c = normalise(y, sd, HS, "l")
    assert c.side == "l" and c.n_strides == len(HS) - 1
    assert c.strides == list(zip(HS[:-1], HS[1:], strict=True))
    np.testing.assert_array_equal(c.percent, PERCENT)
    p = PERCENT / 100.0
    assert c.curves.shape == (5, 101, 2) and c.mean.shape == c.sd.shape == c.meas_sd.shape == (101, 2)
    for k in range(5):
        want = np.sin(2 * np.pi * p) + OFFSETS[k] * np.sin(np.pi * p) ** 2
        np.testing.assert_allclose(c.curves[k, :, 0], want, atol=TOL)
        np.testing.assert_allclose(c.curves[k, :, 1], 10.0 * np.cos(2 * np.pi * p), atol=10 * TOL)
    np.testing.assert_allclose(c.mean[:, 0], np.sin(2 * np.pi * p) + OFFSETS.mean() * np.sin(np.pi * p) ** 2,
                               atol=TOL)


def test_sd_over_strides_is_the_sd_of_the_offsets(signal):
    y, sd = signal
    c = normalise(y, sd, HS, "r")
    p = PERCENT / 100.0
    want = OFFSETS.std(ddof=1) * np.sin(np.pi * p) ** 2  # ddof = 1, not the population SD
    np.testing.assert_allclose(c.sd[:, 0], want, atol=TOL)
    assert c.sd[50, 0] == pytest.approx(OFFSETS.std(ddof=1), abs=TOL)
    assert abs(c.sd[50, 0] - OFFSETS.std(ddof=0)) > 10 * TOL
    # the second column has no stride-specific part
    np.testing.assert_allclose(c.sd[:, 1], 0.0, atol=10 * TOL)


def test_constant_measurement_sd_is_carried_through_unchanged(signal):
    y, sd = signal
    c = normalise(y, sd, HS, "l")
    np.testing.assert_allclose(c.meas_sd, 0.25, rtol=1e-12)


def test_meas_sd_is_the_rms_over_strides_of_the_interpolated_sd(signal):
    y, _ = signal
    f = np.arange(N_FRAMES, dtype=float)
    sd = np.stack([0.1 + 0.002 * f, np.full(N_FRAMES, 3.0)], axis=1)  # linear: interpolated exactly
    c = normalise(y, sd, HS, "l")
    p = PERCENT / 100.0
    t = HS[:-1, None] + p[None, :] * np.diff(HS)[:, None]  # (strides, percent) instants
    want = np.sqrt(np.mean((0.1 + 0.002 * t) ** 2, axis=0))
    np.testing.assert_allclose(c.meas_sd[:, 0], want, rtol=1e-12)
    np.testing.assert_allclose(c.meas_sd[:, 1], 3.0, rtol=1e-12)
    # RMS, not the mean σ̂ and not σ̂/√n
    assert not np.allclose(c.meas_sd[:, 0], np.mean(0.1 + 0.002 * t, axis=0), rtol=1e-6)


def test_a_stride_touching_a_nan_frame_is_left_out(signal):
    y, sd = signal
    y = y.copy()
    y[150, 1] = np.nan  # inside the second stride (98.65 … 192.1), one column only
    c = normalise(y, sd, HS, "l")
    assert c.n_strides == 4
    assert (98.65, 192.1) not in c.strides
    assert np.isfinite(c.mean).all() and np.isfinite(c.sd).all()
    p = PERCENT / 100.0
    kept = np.delete(OFFSETS, 1)
    np.testing.assert_allclose(c.mean[:, 0], np.sin(2 * np.pi * p) + kept.mean() * np.sin(np.pi * p) ** 2,
                               atol=TOL)
    np.testing.assert_allclose(c.sd[:, 0], kept.std(ddof=1) * np.sin(np.pi * p) ** 2, atol=TOL)


def test_a_nan_frame_next_to_a_subframe_heel_strike_removes_both_neighbouring_strides(signal):
    y, sd = signal
    y = y.copy()
    y[192] = np.nan  # frame 192 is needed to interpolate at heel strike 192.1 (both strides end/start there)
    c = normalise(y, sd, HS, "l")
    assert c.strides == [(7.3, 98.65), (281.4, 374.95), (374.95, 466.2)]


def test_nan_in_sd_alone_only_affects_meas_sd(signal):
    y, sd = signal
    sd = sd.copy()
    sd[150] = np.nan
    c = normalise(y, sd, HS, "l")
    assert c.n_strides == 5 and np.isfinite(c.mean).all()
    assert np.isnan(c.meas_sd).any()


def test_strides_beyond_the_data_are_left_out(signal):
    y, sd = signal
    c = normalise(y[:400], sd[:400], HS, "l")  # last stride ends at 466.2 > 399
    assert c.strides == list(zip(HS[:-2], HS[1:-1], strict=True))
    c = normalise(y, sd, [-3.0, *HS], "l")  # a stride starting before frame 0
    assert c.n_strides == 5 and c.strides[0] == (7.3, 98.65)


def test_unsorted_heel_strikes_are_sorted(signal):
    y, sd = signal
    a = normalise(y, sd, HS, "l")
    b = normalise(y, sd, HS[::-1].tolist(), "l")
    assert a.strides == b.strides
    np.testing.assert_array_equal(a.mean, b.mean)


@pytest.mark.parametrize("hs", [[], [100.2]])
def test_fewer_than_two_heel_strikes_give_no_stride_and_nan_stats(signal, hs):
    y, sd = signal
    c = normalise(y, sd, hs, "r")
    assert c.n_strides == 0 and c.strides == []
    assert c.curves.shape == (0, 101, 2)
    for a in (c.mean, c.sd, c.meas_sd):
        assert a.shape == (101, 2) and np.isnan(a).all()


def test_one_stride_has_a_mean_but_no_sd(signal):
    y, sd = signal
    c = normalise(y, sd, HS[:2], "l")
    assert c.n_strides == 1
    np.testing.assert_array_equal(c.mean, c.curves[0])
    assert np.isnan(c.sd).all()
    np.testing.assert_allclose(c.meas_sd, 0.25, rtol=1e-12)


def test_frames_not_starting_at_zero(signal):
    y, sd = signal
    f0 = 1234
    frames = np.arange(N_FRAMES) + f0
    a = normalise(y, sd, HS, "l")
    b = normalise(y, sd, HS + f0, "l", frames=frames)
    assert b.strides == [(a0 + f0, b0 + f0) for a0, b0 in a.strides]
    np.testing.assert_allclose(b.curves, a.curves, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.sd, a.sd, atol=1e-12)
    # heel strikes in 0-based numbers do not lie in these frames' range: no stride is found
    assert normalise(y, sd, HS, "l", frames=frames).n_strides == 0


def test_custom_percent_grid(signal):
    y, sd = signal
    pc = [0.0, 25.0, 50.0, 75.0, 100.0]
    c = normalise(y, sd, HS, "l", percent=pc)
    assert c.mean.shape == (5, 2)
    np.testing.assert_allclose(c.mean[:, 1], [10.0, 0.0, -10.0, 0.0, 10.0], atol=10 * TOL)
    # at 0 % and 100 % the curves sit on the heel strikes themselves
    np.testing.assert_allclose(c.curves[:, 0, 0], 0.0, atol=TOL)
    np.testing.assert_allclose(c.curves[:, -1, 0], 0.0, atol=TOL)


def test_result_is_frozen(signal):
    y, sd = signal
    c = normalise(y, sd, HS, "l")
    with pytest.raises(AttributeError):
        c.side = "r"  # type: ignore[misc]
