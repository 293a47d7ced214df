"""The mean gait of the leg model (R8.1, R9.6): Fourier series, angles, pelvis placement, calibration."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.body.mean_gait import (
    STANCE_FRACTION,
    calibrate,
    fourier_curve,
    mean_gait_angles,
    mean_gait_coefficients,
    place_pelvis,
)

SOLE = ("heel_l", "toe_l", "heel_r", "toe_r")
ANGLES = ("hip_flex", "hip_add", "knee_flex", "ankle_flex")


@pytest.fixture(scope="module")
def model():  # noqa: ANN201
    return load_model("legs_cones")


def _walk(model, lengths, scale, offset, per_stride, strides, start=0.0):  # noqa: ANN001, ANN202
    """A regular walk (left phase ``ph``, right half a stride on) placed by place_pelvis."""
    ph = np.arange(per_stride * strides) / per_stride + start
    x = place_pelvis(model, mean_gait_angles(model, ph, ph + 0.5, scale, offset), lengths, ph, ph + 0.5)
    return ph, x


def _supporting_foot(phase_l, phase_r):  # noqa: ANN001, ANN202
    """0 (left) or 1 (right): the foot in stance that struck last."""
    w = np.stack([np.mod(phase_l, 1.0), np.mod(phase_r, 1.0)], axis=1)
    return np.argmin(np.where(w < STANCE_FRACTION, w, np.inf), axis=1)


def test_fourier_curve_is_the_series_evaluated_by_hand():
    coef = {"a0": 2.0, "a": [1.0, 0.5], "b": [0.25, -1.0]}
    # x(φ) = 1 + cos 2πφ + 0.5 cos 4πφ + 0.25 sin 2πφ − sin 4πφ
    phase = np.array([0.0, 0.25, 0.125, 0.5, 1.25])
    want = [
        1 + 1 + 0.5,
        1 + 0 - 0.5 + 0.25 - 0,
        1 + np.sqrt(0.5) + 0 + 0.25 * np.sqrt(0.5) - 1,
        1 - 1 + 0.5 + 0 - 0,
        1 + 0 - 0.5 + 0.25 - 0,  # periodic in the phase
    ]
    np.testing.assert_allclose(fourier_curve(coef, phase), want, atol=1e-12)
    assert fourier_curve(coef, np.zeros((2, 3))).shape == (2, 3)


def test_embedded_mean_gait_is_a_plausible_walk():
    data = mean_gait_coefficients()
    assert "CC-BY-SA" in data["licence"]
    c = data["dofs"]
    ph = np.linspace(0.0, 1.0, 401)[:-1]
    knee, hip = fourier_curve(c["knee_flex"], ph), fourier_curve(c["hip_flex"], ph)
    assert 55.0 < knee.max() < 70.0 and 0.6 < ph[np.argmax(knee)] < 0.8  # swing-phase knee flexion
    assert knee[0] < 15.0  # nearly straight at the heel strike
    assert 15.0 < hip[0] < 35.0 and -25.0 < hip.min() < -5.0  # flexed at heel strike, extended at push-off
    for name in (*ANGLES, "pelvis_rotation"):  # the mean over a cycle is a0/2
        assert fourier_curve(c[name], ph).mean() == pytest.approx(c[name]["a0"] / 2, abs=1e-9)


def test_right_side_is_the_left_shifted_by_half_a_stride(model):
    ph = np.arange(100) / 50.0  # 50 samples per stride: frame i + 25 is half a stride on
    x = mean_gait_angles(model, ph, ph + 0.5, hip_scale=0.9, add_offset=0.03)
    for a in ANGLES:
        r, left = x[:, model.dof_index(f"{a}_r")], x[:, model.dof_index(f"{a}_l")]
        np.testing.assert_allclose(r[:75], left[25:], atol=1e-12)
        assert np.ptp(r) > np.radians(2.0)  # not trivially constant
    rz = x[:, model.dof_index("pelvis_rz")]
    np.testing.assert_allclose(rz[25:], -rz[:75], atol=1e-12)  # the pelvis turns back and forth
    assert np.ptp(rz) > np.radians(4.0)
    for t in ("pelvis_tx", "pelvis_ty", "pelvis_tz"):
        np.testing.assert_array_equal(x[:, model.dof_index(t)], 0.0)


def test_angles_follow_the_series_with_scale_and_offset(model):
    c = mean_gait_coefficients()["dofs"]
    ph_l = np.array([0.0, 0.1, 0.37, 0.8])
    ph_r = ph_l + 0.43
    x = mean_gait_angles(model, ph_l, ph_r, hip_scale=1.4, add_offset=0.05)
    mean_hf = c["hip_flex"]["a0"] / 2
    for s, ph in (("l", ph_l), ("r", ph_r)):
        hf = fourier_curve(c["hip_flex"], ph)
        np.testing.assert_allclose(np.degrees(x[:, model.dof_index(f"hip_flex_{s}")]),
                                   mean_hf + 1.4 * (hf - mean_hf), atol=1e-9)  # fmt: skip
        add = np.radians(fourier_curve(c["hip_add"], ph)) + 0.05
        np.testing.assert_allclose(x[:, model.dof_index(f"hip_add_{s}")], add, atol=1e-12)
        for a in ("knee_flex", "ankle_flex"):
            np.testing.assert_allclose(np.degrees(x[:, model.dof_index(f"{a}_{s}")]),
                                       fourier_curve(c[a], ph), atol=1e-9)  # fmt: skip


def test_heading_adds_to_the_pelvis_rotation(model):
    ph = np.linspace(0.0, 2.0, 37)
    base = mean_gait_angles(model, ph, ph + 0.5)
    iz = model.dof_index("pelvis_rz")
    for heading in (np.pi, -0.4, np.linspace(0.0, 1.0, ph.size)):
        x = mean_gait_angles(model, ph, ph + 0.5, heading=heading)
        np.testing.assert_allclose(x[:, iz] - base[:, iz], np.broadcast_to(heading, ph.shape), atol=1e-12)
        np.testing.assert_array_equal(np.delete(x, iz, axis=1), np.delete(base, iz, axis=1))


@pytest.mark.parametrize("start", [0.0, 0.31])
def test_place_pelvis_puts_the_supporting_sole_on_the_floor_without_sliding(model, start):
    L = lengths_from_height(model, 1.75)
    angles = mean_gait_angles(model, *(np.arange(200) / 50.0 + start + d for d in (0.0, 0.5)))
    ph, x = _walk(model, L, 1.0, 0.0, 50, 4, start)
    np.testing.assert_array_equal(angles[:, 3:], x[:, 3:])  # only the pelvis translations are set
    ix, iy = model.dof_index("pelvis_tx"), model.dof_index("pelvis_ty")
    assert x[0, ix] == 0.0 and x[0, iy] == 0.0  # from the origin
    assert x[-1, ix] > 4.0  # walks towards +x: about 1.4 m a stride
    P = landmark_positions(model, x, L, SOLE)  # (F, 4, 3)
    foot = _supporting_foot(ph, ph + 0.5)
    lowest = P[np.arange(ph.size)[:, None], 2 * foot[:, None] + np.arange(2), 2].min(axis=1)
    np.testing.assert_allclose(lowest, 0.0, atol=1e-9)
    tz = x[:, model.dof_index("pelvis_tz")]
    assert np.all((tz > 0.8) & (tz < 0.95))
    # the contact point (the lower of heel and toe) stays where it is while the foot carries the body
    for side in (0, 1):
        phs = ph + 0.5 * side
        stride = np.floor(phs).astype(int)
        for k in np.unique(stride)[1:-1]:  # complete stances only
            held = np.flatnonzero((foot == side) & (stride == k))
            assert held.size >= 20
            pts = P[held, 2 * side : 2 * side + 2]
            heel_low = pts[:, 0, 2] <= pts[:, 1, 2]
            for j, when in ((0, heel_low), (1, ~heel_low)):
                if when.sum() > 1:
                    assert np.ptp(pts[when, j, :2], axis=0).max() < 1e-3
            assert heel_low[0] and not heel_low[-1]  # heel strike, then the roll onto the toe


def test_place_pelvis_with_the_feet_swapped_walks_the_same(model):
    """Swapping which side is half a stride on mirrors the feet but not the travel."""
    L = lengths_from_height(model, 1.75)
    ph = np.arange(150) / 50.0
    a = place_pelvis(model, mean_gait_angles(model, ph, ph + 0.5), L, ph, ph + 0.5)
    b = place_pelvis(model, mean_gait_angles(model, ph + 0.5, ph), L, ph + 0.5, ph)
    ix = model.dof_index("pelvis_tx")
    np.testing.assert_allclose(a[-1, ix] - a[0, ix], b[-1, ix] - b[0, ix], rtol=1e-6)


@pytest.mark.parametrize(("height", "stride_m", "width_m"), [(1.75, 1.30, 0.10), (1.60, 1.05, 0.16)])
def test_calibrate_gives_the_stride_length_and_step_width(model, height, stride_m, width_m):
    L = lengths_from_height(model, height)
    scale, offset = calibrate(model, L, stride_m, width_m)
    assert 0.5 < scale < 1.5 and abs(offset) < 0.1
    ix = model.dof_index("pelvis_tx")
    # the calibration's own sampling (50 a stride from a heel strike) and a finer one between heel strikes
    for per_stride, start in ((50, 0.0), (200, 0.5 / 200)):
        ph, x = _walk(model, L, scale, offset, per_stride, 6, start)
        travel = x[per_stride:, ix] - x[:-per_stride, ix]  # over every stride of the walk
        np.testing.assert_allclose(travel, stride_m, rtol=0.01)
    ph, x = _walk(model, L, scale, offset, 50, 6)
    P = landmark_positions(model, x, L, ("heel_l", "heel_r"))
    at_strike = np.flatnonzero(np.isclose(np.mod(ph + 0.25, 0.5), 0.25))  # phases 0 and ½: either heel
    assert at_strike.size == 12
    np.testing.assert_allclose(np.abs(P[at_strike, 0, 1] - P[at_strike, 1, 1]), width_m, atol=3e-3)


def test_calibrate_orders_targets(model):
    """A longer stride needs a larger hip amplitude, a wider step less adduction (more abduction)."""
    L = lengths_from_height(model, 1.75)
    s1, o1 = calibrate(model, L, 1.1, 0.10)
    s2, o2 = calibrate(model, L, 1.5, 0.10)
    s3, o3 = calibrate(model, L, 1.1, 0.20)
    assert s2 > s1 * 1.2
    assert o3 < o1 - 0.03  # rad: 10 cm wider over both legs (≈ 0.86 m each) is ≈ 0.058 rad
    assert s3 == pytest.approx(s1, rel=0.05)
