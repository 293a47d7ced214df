"""Blinking-LED detection (G.2) and the synchronisation check by the sign of F."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.calibration.led import LedPosition, band_pass_sum, detect_led, locate_led, sync_check


def _frames(rng, xy, n=10, shift=0, H=90, W=120, amplitude=150.0, sigma=0.8, second=None):
    bg = rng.uniform(30, 200, (H, W))
    yy, xx = np.mgrid[0:H, 0:W]
    spot = amplitude * np.exp(-((xx - xy[0]) ** 2 + (yy - xy[1]) ** 2) / (2 * sigma**2))
    if second is not None:
        spot += amplitude * np.exp(-((xx - second[0]) ** 2 + (yy - second[1]) ** 2) / (2 * sigma**2))
    out = []
    for t in range(n):
        on = (t - shift) % 2 == 0
        img = bg + (spot if on else 0.0) + rng.normal(0, 2.0, (H, W))
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def test_led_position_is_sub_pixel_accurate():
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(20):
        xy = rng.uniform(20, 70, 2)
        F = band_pass_sum(enumerate(_frames(rng, xy)))
        got, snr, sign, reason = locate_led(F)
        assert reason == "" and sign == 1 and snr > 20
        errors.append(got - xy)
    errors = np.array(errors)
    assert np.abs(errors).max() < 0.1
    assert np.abs(errors.mean(axis=0)).max() < 0.03


def test_static_scene_cancels_and_an_odd_range_drops_its_last_frame():
    rng = np.random.default_rng(1)
    frames = _frames(rng, (50.0, 40.0), n=9, amplitude=0.0)  # no LED: only the room and noise
    F = band_pass_sum(enumerate(frames))
    assert np.abs(F).max() < 60  # 8 frames of noise σ 2, not 9 frames' room brightness (up to 200)
    _, _, sign, reason = locate_led(F)
    assert sign == 0 and reason.startswith("too weak")


def test_a_second_light_is_ambiguous():
    rng = np.random.default_rng(2)
    F = band_pass_sum(enumerate(_frames(rng, (30.0, 30.0), second=(80.0, 60.0))))
    xy, _, _, reason = locate_led(F)
    assert np.isnan(xy).all() and reason.startswith("ambiguous")


def test_detect_led_over_positions_in_one_pass():
    rng = np.random.default_rng(3)
    a, b = np.array([40.3, 30.6]), np.array([80.7, 55.2])
    frames = _frames(rng, a, n=10) + _frames(rng, b, n=12)
    # the second position starts at frame 10 (even), so its LED is on in even global frames too
    det = detect_led("cam0", frames, [LedPosition("A", 0, 9), LedPosition("B", 10, 21)])
    assert np.allclose(det.xy_px, [a, b], atol=0.1)
    assert det.sign.tolist() == [1, 1] and det.seen.all()


def test_a_camera_one_frame_late_has_the_other_sign():
    rng = np.random.default_rng(4)
    positions = [LedPosition("A", 0, 9)]
    dets = {
        cam: detect_led(cam, _frames(rng, (50.0, 40.0), shift=shift), positions)
        for cam, shift in (("cam0", 0), ("cam1", 0), ("cam2", 1))
    }
    assert dets["cam2"].sign[0] == -1
    report = sync_check(dets)
    assert report.delayed == ("cam2",)
    assert report.reference == 1 and report.sign == {"cam0": 1, "cam1": 1, "cam2": -1}


def test_band_pass_needs_two_frames():
    with pytest.raises(ValueError, match="two frames"):
        band_pass_sum([(0, np.zeros((4, 4), np.uint8))])


def test_codec_flat_areas_do_not_make_any_peak_significant():
    # a codec leaves F exactly 0 over flat areas (MAD 0): a 3-level flicker must still be noise
    frames = [np.full((60, 80), 100, np.uint8) for _ in range(10)]
    for t in range(0, 10, 2):
        frames[t][30, 40] += 3
    xy, snr, sign, reason = locate_led(band_pass_sum(enumerate(frames)), 10)
    assert np.isnan(xy).all() and sign == 0 and reason.startswith("too weak (peak 4.7× noise")
    # over 100 frames the same flicker is far above the noise floor, but its contrast is 3 levels
    frames = [np.full((60, 80), 100, np.uint8) for _ in range(100)]
    for t in range(0, 100, 2):
        frames[t][30, 40] += 3
    xy, snr, sign, reason = locate_led(band_pass_sum(enumerate(frames)), 100)
    assert snr > 8 and np.isnan(xy).all()
    assert reason.startswith("too weak (on–off contrast 3.0 grey levels")


def test_a_spot_cut_by_the_image_edge_is_rejected():
    rng = np.random.default_rng(5)
    F = band_pass_sum(enumerate(_frames(rng, (0.6, 40.0))))
    xy, _, _, reason = locate_led(F, 10)
    assert np.isnan(xy).all() and reason.startswith("at the image edge")
