"""What the cameras saw of the fitted subject: its image height, the feet in view, the warnings."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera
from gaitfit.pipeline.views import SMALL_SUBJECT_PX, accuracy_over_bounds, view_coverage

MODEL = load_model("legs")
H = 1.75
LENGTHS = lengths_from_height(MODEL, H)


def _walk(n: int = 20) -> np.ndarray:
    x = np.zeros((n, len(MODEL.dofs)))
    x[:, MODEL.dof_index("pelvis_tx")] = np.linspace(-1.0, 1.0, n)
    x[:, MODEL.dof_index("pelvis_tz")] = 0.93  # standing: the soles near the floor
    return x


def _side(name: str, distance: float, focal: float, x0: float = 0.0, aim_z: float = H / 2) -> Camera:
    return Camera.looking_at(name, [x0, -distance, H / 2], [x0, 0.0, aim_z], focal, 640, 480)


def test_subject_height_is_the_pinhole_projection_of_the_body_height():
    # a fronto-parallel segment centred on the optical axis: c·H/d exactly, here 800·1.75/5 = 280 px
    x = np.zeros((1, len(MODEL.dofs)))
    x[0, MODEL.dof_index("pelvis_tz")] = 0.93
    cov = view_coverage(MODEL, [_side("a", 5.0, 800.0)], x, LENGTHS, H)
    assert cov.subject_px[0, 0] == pytest.approx(800.0 * H / 5.0, rel=1e-9)
    # twice as far, half as tall
    cov2 = view_coverage(MODEL, [_side("a", 10.0, 800.0)], x, LENGTHS, H)
    assert cov2.subject_px[0, 0] == pytest.approx(0.5 * cov.subject_px[0, 0], rel=1e-9)


def test_feet_in_view_follow_the_image_edges():
    x = _walk()
    # aimed at the head from 2 m with a long lens: the feet fall below the image's bottom edge
    high = _side("high", 2.0, 900.0, aim_z=1.6)
    wide = _side("wide", 5.0, 400.0)
    cov = view_coverage(MODEL, [high, wide], x, LENGTHS, H)
    P = landmark_positions(MODEL, x, LENGTHS, ("heel_l", "toe_l", "heel_r", "toe_r"))
    q = high.project(P)
    expected = np.all((q[..., 1] >= 0) & (q[..., 1] < 480) & (q[..., 0] >= 0) & (q[..., 0] < 640), axis=1)
    assert not expected.all()  # the geometry does what the test says
    np.testing.assert_array_equal(cov.feet_in_view[:, 0], expected)
    assert cov.feet_in_view[:, 1].all()
    s = cov.summary()
    assert s["per_camera"]["wide"]["feet_in_view_share"] == 1.0
    assert s["frames_feet_in_fewer_than_two_cameras"] == [int(f) for f in np.flatnonzero(~expected)]
    w = cov.feet_warning()
    assert f"in {int((~expected).sum())} of 20 frames" in w and "high 0 %" in w and "wide 100 %" in w


def test_a_camera_behind_which_the_subject_walks_sees_nothing():
    x = _walk()
    cam = Camera.looking_at("away", [0.0, -5.0, 1.0], [0.0, -10.0, 1.0], 500.0, 640, 480)
    cov = view_coverage(MODEL, [cam], x, LENGTHS, H)
    assert np.isnan(cov.subject_px).all() and not cov.feet_in_view.any()
    assert cov.summary()["subject_px_median"] is None


def _sd(deg: float, mm: float, n: int = 20) -> np.ndarray:
    sd = np.full((n, len(MODEL.dofs)), np.radians(deg))
    for i, d in enumerate(MODEL.dofs):
        if d.kind == "translation":
            sd[:, i] = mm / 1000.0
    return sd


def test_wide_sd_are_warned_of_with_the_causes_the_views_show():
    x = _walk()
    good = [_side(f"c{k}", 4.0, 700.0, x0=x0) for k, x0 in enumerate((-1.0, 0.0, 1.0))]
    cov = view_coverage(MODEL, good, x, LENGTHS, H)
    assert cov.causes() == [] and cov.warnings(MODEL, _sd(1.0, 5.0)) == []
    # σ̂ over the bounds on a good rig: said, with no cause in the views
    (w,) = cov.warnings(MODEL, _sd(2.8, 5.0))
    assert w.startswith("σ̂ above what a gait analysis needs: hip_flex_l 2.8°")
    assert "ankle_flex_l" not in w and "pelvis" not in w.split("(")[0]  # 2.8° is within the ankle's 3°
    assert "no cause in the views" in w
    # a far rig of two cameras: both causes named
    far = [_side(f"f{k}", 6.0, 500.0, x0=x0) for k, x0 in enumerate((-1.0, 1.0))]
    cov = view_coverage(MODEL, far, x, LENGTHS, H)
    assert cov.summary()["subject_px_median"] < SMALL_SUBJECT_PX
    (w,) = cov.warnings(MODEL, _sd(1.0, 25.0))
    assert "pelvis_tx 25 mm" in w and "2 cameras only" in w and "the subject small in the images" in w
    assert "f0 " in w and "f1 " in w
    # NaN frames (no fit) do not count
    sd = _sd(1.0, 5.0)
    sd[:5] = np.nan
    assert accuracy_over_bounds(MODEL, sd) == {}


def test_frames_without_a_fit_are_left_out():
    x = _walk()
    x[3:6] = np.nan
    cov = view_coverage(MODEL, [_side("a", 5.0, 600.0)], x, LENGTHS, H)
    np.testing.assert_array_equal(cov.frames, np.r_[0:3, 6:20])
    assert cov.subject_px.shape == (17, 1)
