"""A rig no lab can have is refused before any work: impossible constants, upside down, in the way."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.camera import Camera, read_cameras, write_cameras_toml
from gaitfit.camera.checks import (
    TURN_Z_DOWN_TO_UP,
    check_cameras_clear_of_path,
    check_plausible,
    check_upright,
    rotate_world,
)
from gaitfit.errors import CalibrationError
from gaitfit.synth.scene import default_rig

PATH = np.c_[np.linspace(-1.5, 1.5, 31), np.zeros(31), np.full(31, 0.9)]


def _rig() -> list[Camera]:
    return default_rig(PATH[:, :2], 4, width=320, height=240)


def test_the_default_rig_passes_every_check():
    rig = _rig()
    check_plausible(rig, "rig")
    check_upright(rig, "rig")
    check_cameras_clear_of_path(rig, PATH, "rig")


def test_a_camera_constant_no_camera_has_is_refused_when_read(tmp_path):
    rig = {c.name: c for c in _rig()}
    rig["cam1"] = rig["cam1"].replace(c=-1e300)
    write_cameras_toml(tmp_path / "cameras.toml", rig)
    with pytest.raises(CalibrationError) as exc:
        read_cameras(tmp_path / "cameras.toml")
    assert str(exc.value) == (
        f"{tmp_path / 'cameras.toml'}: camera cam1: camera constant c = -1e+300 px is no camera's "
        "(|c| between 1 and 1e+06 px)"
    )


def test_a_positive_c_or_a_world_with_z_into_the_floor_is_upside_down():
    rig = _rig()
    flipped = [rig[0], rig[1].replace(c=-rig[1].c), *rig[2:]]
    with pytest.raises(CalibrationError, match=r"rig: camera cam1 sees the world upside down: .* c < 0 "
                                               r"\(it has c = 800"):  # fmt: skip
        check_upright(flipped, "rig")
    # the same rig in a world whose z points down (turned 180° about x): every camera below the floor
    down = rotate_world(rig, TURN_Z_DOWN_TO_UP)
    why = r"rig: every camera sits below the floor \(z = -[\d.]+, .* m\): the calibration's z axis"
    with pytest.raises(CalibrationError, match=why):
        check_upright(down, "rig")
    # a rig seen upside down with its cameras above the floor: a world turned 180° about z and x
    # is z up again; about y by 180° and the cameras rolled: each camera sees it upside down
    rolled = [c.replace(c=-c.c, s_y=c.s_y) for c in rig]
    with pytest.raises(CalibrationError, match=r"camera cam0 \(and cam1, cam2, cam3\) sees the world upside"):
        check_upright(rolled, "rig")


def test_turning_the_world_keeps_every_image_point():
    rig = _rig()
    X = np.random.default_rng(0).uniform([-2, -1, 0], [2, 1, 1.8], (50, 3))
    for R in (TURN_Z_DOWN_TO_UP, np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])):  # z-down; y-up to z-up
        for old, new in zip(rig, rotate_world(rig, R), strict=True):
            np.testing.assert_allclose(new.project(X @ R.T), old.project(X), atol=1e-9)
    with pytest.raises(ValueError, match="proper rotation"):
        rotate_world(rig, np.diag([1.0, 1.0, -1.0]))  # a mirror


def test_a_camera_in_the_walkway_is_refused():
    rig = _rig()
    inside = Camera.looking_at("cam9", np.array([0.2, 0.1, 1.0]), np.array([3.0, 0.1, 0.9]), 800.0, 320, 240)
    with pytest.raises(CalibrationError, match=r"rig: camera cam9 stands in the walkway, 0\.10 m from the"):
        check_cameras_clear_of_path([*rig, inside], PATH, "rig")
    high = inside.replace(position=np.array([0.2, 0.1, 2.8]))  # on the ceiling: may look down on the path
    check_cameras_clear_of_path([*rig, high], PATH, "rig")


@pytest.mark.parametrize(
    ("rotation", "K", "why"),
    [  # found by bench/bench_fuzz.py: overflow warnings in the norm, the orthonormality test, fy / fx
        ([1.5, 0.0, -1e308], None, r"Rodrigues vector .* is not a rotation"),
        ([[1e300, 0, 0], [0, 1, 0], [0, 0, 1]], None, r"not a rotation matrix \(entries beyond \+-1\)"),
        ([0.1, 0.2, 0.3], [[1e-320, 0, 160], [0, 650, 120], [0, 0, 1]], "focal lengths fx = 9.99989e-321"),
    ],
)
def test_opencv_numbers_no_calibration_holds(rotation, K, why):
    K = np.array(K if K is not None else [[650.0, 0, 160], [0, 650, 120], [0, 0, 1]])
    with pytest.raises(ValueError, match=why):
        Camera.from_opencv("cam0", 320, 240, K, None, np.array(rotation, float), np.zeros(3))
