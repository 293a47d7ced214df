import numpy as np
import pytest

from gaitfit.body import lengths_from_height, load_model
from gaitfit.camera import Camera
from gaitfit.errors import InputError
from gaitfit.io.keypoints import BODY_25
from gaitfit.synth.detector import DetectorErrors, body25_points, detect
from gaitfit.synth.scene import (
    LIGHT_DIR,
    Room,
    SensorSettings,
    apply_sensor,
    background_image,
    check_rig_sees_walkway,
    default_rig,
    shadow_vertices,
)

PATH = np.c_[np.linspace(-1.5, 1.5, 40), np.zeros(40)]


def test_default_rig_side_views_face_each_other_and_see_the_walk():
    cams = default_rig(PATH, 4)
    assert [c.name for c in cams] == ["cam0", "cam1", "cam2", "cam3"]
    assert cams[0].position[1] < 0 < cams[1].position[1]
    assert all(abs(c.position[2] - 1.0) < 1e-12 and c.c == -800.0 for c in cams)
    pelvis = np.c_[PATH, np.full(40, 0.9)]
    for c in cams[:2]:  # the whole path fits into each side view
        p = c.project(pelvis)
        assert np.all((p[:, 0] > 0) & (p[:, 0] < c.width - 1))
    check_rig_sees_walkway(cams, pelvis, "rig")
    assert len(default_rig(PATH, 6)) == 6


def test_a_rig_looking_elsewhere_is_refused():
    away = [
        Camera.looking_at(
            f"c{i}", np.array([20.0 + i, 20.0, 1.0]), np.array([40.0, 40.0, 1.0]), 800, 640, 480
        )
        for i in range(3)
    ]
    with pytest.raises(InputError, match="rig.toml: the cameras see nothing of the walkway"):
        check_rig_sees_walkway(away, np.c_[PATH, np.full(40, 0.9)], "rig.toml")


def test_background_is_deterministic_and_shows_floor_below_the_horizon():
    cam = default_rig(PATH, 1)[0]
    room = Room.around([cam], PATH)
    (a, belt), (b, _) = background_image(cam, room, seed=3), background_image(cam, room, seed=3)
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8 and np.array_equal(a, b)
    assert not np.array_equal(a, background_image(cam, room, seed=4)[0])
    assert np.all(np.isnan(belt))  # no treadmill in this room
    # a horizontal camera at 1 m: the bottom row is floor (tiles vary), the top rows are wall/ceiling
    assert a[-1].std() > 3 and a[0].mean() > a[-1].mean() - 60


def test_shadow_lies_on_the_floor_along_the_light():
    v = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 0.5], [0.0, 0.0, 0.0]])
    s = shadow_vertices(v)
    assert np.allclose(s[:, 2], 1e-4)
    moved = v - s
    moved[:, 2] = v[:, 2]  # the horizontal shift is along the light's horizontal direction
    for m, z in zip(moved, v[:, 2], strict=True):
        np.testing.assert_allclose(m[:2], z * LIGHT_DIR[:2] / LIGHT_DIR[2], atol=1e-12)


def test_sensor_noise_and_vignetting():
    img = np.full((40, 60, 3), 128, np.uint8)
    out = apply_sensor(img, SensorSettings(noise_dn=2.0, vignetting=0.2), np.random.default_rng(0))
    assert out.dtype == np.uint8 and abs(out[20, 30].astype(float).mean() - 128) < 8
    assert out[0, 0].astype(float).mean() < out[20, 30].astype(float).mean()
    assert np.array_equal(
        apply_sensor(img, SensorSettings(noise_dn=0.0, vignetting=0.0), np.random.default_rng(0)), img
    )


def test_detector_errors_follow_their_parameters():
    full = load_model("full_body")
    L = lengths_from_height(full, 1.75)
    x = np.tile(full.default_state(), (400, 1))
    x[:, full.dof_index("pelvis_tz")] = 0.93
    cam = Camera.looking_at("c", np.array([0.0, -4.0, 1.0]), np.array([0.0, 0.0, 0.9]), 800, 640, 480)
    true = body25_points(full, x, L)
    shifted = body25_points(full, x, L, hip_offset_m=0.04)
    hip = BODY_25["hip_l"]
    assert np.linalg.norm(shifted[0, hip] - true[0, hip]) == pytest.approx(0.04)
    errors = DetectorErrors(noise_px=4.0, miss_rate=0.02, swap_rate=0.0)
    det = detect(cam, true, errors, np.random.default_rng(1))
    seen = det[..., 2] > 0
    assert 0.95 < seen.mean() < 0.995
    resid = det[..., :2][seen] - cam.project(true)[seen]
    assert resid.std() == pytest.approx(4.0, rel=0.1)
    assert det[..., 2][seen].min() >= 0.5 and det[..., 2][seen].max() <= 0.95
    swapped = detect(
        cam, true, DetectorErrors(noise_px=0.0, miss_rate=0.0, swap_rate=1.0), np.random.default_rng(2)
    )
    np.testing.assert_allclose(swapped[:, BODY_25["knee_l"], :2], cam.project(true)[:, BODY_25["knee_r"]])


def test_hidden_keypoints_are_guessed_with_less_confidence():
    from gaitfit.synth.detector import visible_points

    cam = Camera.looking_at("c", np.array([0.0, -4.0, 1.0]), np.array([0.0, 0.0, 1.0]), 800, 640, 480)
    pts = np.array([[0.0, 0.0, 1.0], [0.0, 0.5, 1.0]])  # the second is 0.5 m behind the first
    depth = np.full((480, 640), np.inf, np.float32)
    depth[230:250, 310:330] = 3.95  # a surface 5 cm in front of the first point, hiding the second
    seen = visible_points(cam, pts, depth)
    assert seen.tolist() == [True, False]
    errors = DetectorErrors(
        noise_px=1.0, miss_rate=0.0, swap_rate=0.0, confidence=(0.8, 0.9), occluded_factor=0.5
    )
    det = detect(
        cam,
        np.repeat(pts[None], 200, axis=0),
        errors,
        np.random.default_rng(0),
        visible=np.tile(seen, (200, 1)),
    )
    assert np.all((det[:, 0, 2] >= 0.8) & (det[:, 1, 2] <= 0.45))
    spread = det[:, :, :2].std(axis=0).mean(axis=1)
    assert spread[1] == pytest.approx(2 * spread[0], rel=0.25)


def test_treadmill_belt_moves_and_nothing_else_does():
    from gaitfit.synth.scene import paint_belt

    cam = default_rig(PATH[:1], 1)[0]
    room = Room.around([cam], PATH[:1], treadmill=True)
    img, belt = background_image(cam, room)
    on = np.isfinite(belt)
    assert on.mean() > 0.005  # the belt is in view
    moved = paint_belt(img, belt, 0.3)
    assert not np.array_equal(moved[on], paint_belt(img, belt, 0.0)[on])
    assert np.array_equal(moved[~on], img[~on])
    np.testing.assert_array_equal(paint_belt(img, belt, 0.6), paint_belt(img, belt, 0.0))  # the seams repeat
