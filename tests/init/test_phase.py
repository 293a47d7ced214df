"""Gait phase from the legs' spread (ch. 9.4.3): spread, band-pass key frames, Gabor phase."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.camera import Camera
from gaitfit.init.phase import band_pass, gabor_phase, key_frames, leg_spread

FPS = 25.0


def test_band_pass_removes_what_is_outside_the_band():
    t = np.arange(200) / FPS
    step = np.cos(2 * np.pi * 1.8 * t)
    x = 3.0 + step + 0.8 * np.cos(2 * np.pi * 0.3 * t) + 0.5 * np.cos(2 * np.pi * 6.0 * t)
    y = band_pass(x, FPS)
    np.testing.assert_allclose(y[40:-40], step[40:-40], atol=0.06)  # 0.035; within 1.6 s of an end 0.1


def test_key_frames_are_the_sub_frame_maxima():
    f0, phi = 1.7, 0.9
    t = np.arange(150) / FPS
    k = key_frames(np.cos(2 * np.pi * f0 * t + phi))
    want = (2 * np.pi * np.arange(1, 6) - phi) / (2 * np.pi * f0) * FPS
    np.testing.assert_allclose(k[:5], want, atol=0.05)  # a parabola on a cosine sampled at 25 Hz


def test_gabor_phase_counts_steps_and_is_zero_at_the_maxima():
    rng = np.random.default_rng(1)
    t = np.arange(250) / FPS
    f0 = 1.85
    x = np.cos(2 * np.pi * f0 * t + 0.4) + 0.15 * rng.standard_normal(t.size)
    phase, f = gabor_phase(x, FPS)
    assert f == pytest.approx(f0, abs=0.03)
    err = (phase - (2 * np.pi * f0 * t + 0.4) + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(err[25:-25])) < 0.25  # rad, away from the edges
    slope = np.polyfit(t[25:-25], phase[25:-25], 1)[0] / (2 * np.pi)
    assert slope == pytest.approx(f0, rel=0.01)
    assert np.all(np.diff(phase) > 0)


def test_gabor_phase_needs_the_band_below_nyquist():
    with pytest.raises(ValueError, match="Nyquist"):
        gabor_phase(np.ones(40), 2.0)


def test_leg_spread_in_metres():
    """Two 'legs' as columns of a mask, 0.3 m apart at the subject: spread = half the distance."""
    cam = Camera.looking_at("side", [0.0, -4.0, 0.5], [0.0, 0.0, 0.5], 800.0, 640, 480)
    path = np.array([[0.0, 0.0]])
    masks = []
    for gap in (0.30,):
        m = np.zeros((480, 640), bool)
        for x in (-gap / 2, gap / 2):
            u = cam.project(np.array([x, 0.0, 0.25]))[0]
            m[:, int(round(u)) - 3 : int(round(u)) + 4] = True
        masks.append(m)
    s = leg_spread(masks, cam, path)
    assert s[0] == pytest.approx(0.15, rel=0.03)
    far = np.array([[0.0, 30.0]])  # the leg region at 34 m: a few rows, still measured
    assert np.isfinite(leg_spread([np.zeros((480, 640), bool)], cam, far)).sum() == 0


def test_best_leg_view_is_the_one_whose_spread_varies_most():
    t = np.arange(100) / FPS
    side = 0.15 + 0.12 * np.cos(2 * np.pi * 1.8 * t)
    front = 0.10 + 0.01 * np.cos(2 * np.pi * 1.8 * t)
    empty = np.full(100, np.nan)
    from gaitfit.init.phase import best_leg_view

    assert best_leg_view([front, empty, side]) == 2
    assert best_leg_view([empty, front]) == 1
