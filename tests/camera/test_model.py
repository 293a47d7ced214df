from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaitfit.camera import Camera, euler_from_rotation, rotation_from_euler, undistort
from gaitfit.camera.model import distort


def random_camera(rng: np.random.Generator, distorted: bool, name: str = "cam") -> Camera:
    """A camera ~4 m from the origin looking roughly at it, with random intrinsics."""
    az = rng.uniform(-np.pi, np.pi)
    position = np.array([4 * np.cos(az), 4 * np.sin(az), rng.uniform(0.5, 2.5)])
    cam = Camera.looking_at(name, position, rng.normal(0, 0.3, 3) + [0, 0, 1], 1000.0, 640, 480)
    dist = None
    if distorted:
        dist = np.array([rng.uniform(-0.3, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-2e-3, 2e-3),
                         rng.uniform(-2e-3, 2e-3), rng.uniform(-0.02, 0.02)])  # fmt: skip
    return cam.replace(
        c=-rng.uniform(600, 1600),
        s_y=rng.uniform(0.95, 1.05),
        h=np.array([rng.uniform(300, 340), rng.uniform(220, 260)]),
        rotation=cam.rotation + rng.normal(0, 0.05, 3),
        distortion=dist,
    )


def points_in_view(rng: np.random.Generator, n: int = 50) -> np.ndarray:
    return rng.uniform([-0.8, -0.8, 0.2], [0.8, 0.8, 1.8], size=(n, 3))


@pytest.mark.parametrize("distorted", [False, True])
def test_project_matches_opencv(distorted: bool) -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        cam = random_camera(rng, distorted)
        w = points_in_view(rng)
        K, dist, R, t = cam.to_opencv()
        ref = cv2.projectPoints(w, cv2.Rodrigues(R)[0], t, K, dist)[0][:, 0]
        assert np.max(np.abs(cam.project(w) - ref)) < 1e-9


def test_project_without_distortion_is_equation_5_3() -> None:
    rng = np.random.default_rng(2)
    cam = random_camera(rng, False)
    w = points_in_view(rng)
    l_cam = cam.world_to_camera(w)
    expected = cam.h + cam.c / l_cam[:, 2:3] * np.stack([l_cam[:, 0], cam.s_y * l_cam[:, 1]], axis=-1)
    np.testing.assert_allclose(cam.project(w), expected, rtol=0, atol=1e-10)


def test_pose_is_equation_5_1() -> None:
    from gaitfit.geometry.transforms import elementary as E

    cam = Camera("c", 10, 10, -5.0, [4.5, 4.5], 1.0, [1.0, -2.0, 3.0], [0.1, -0.2, 0.3])
    T = E("tx", 1.0) @ E("ty", -2.0) @ E("tz", 3.0) @ E("rz", 0.3) @ E("ry", -0.2)
    T = T @ E("rx", 0.1) @ E("rx", np.pi / 2)
    np.testing.assert_array_equal(cam.T_world_cam, T)
    np.testing.assert_allclose(cam.T_cam_world @ cam.T_world_cam, np.eye(4), atol=1e-15)
    # All angles 0: looks along world −y with l_y up.
    cam0 = cam.replace(rotation=np.zeros(3))
    np.testing.assert_allclose(cam0.R_world_cam[:, 2], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(cam0.R_world_cam[:, 1], [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize("distorted", [False, True])
def test_opencv_round_trip(distorted: bool) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        cam = random_camera(rng, distorted)
        K, dist, R, t = cam.to_opencv()
        for rot in (R, cv2.Rodrigues(R)[0].ravel()):
            back = Camera.from_opencv(cam.name, cam.width, cam.height, K, dist, rot, t)
            np.testing.assert_allclose(back.R_world_cam, cam.R_world_cam, rtol=0, atol=1e-12)
            np.testing.assert_allclose(back.position, cam.position, rtol=0, atol=1e-12)
            np.testing.assert_allclose(back.rotation, cam.rotation, rtol=0, atol=1e-12)
            assert back.c == pytest.approx(cam.c, abs=1e-9)
            assert back.s_y == pytest.approx(cam.s_y, abs=1e-12)
            np.testing.assert_array_equal(back.h, cam.h)
            if distorted:
                np.testing.assert_array_equal(back.distortion, cam.distortion)
            else:
                assert back.distortion is None


def test_from_opencv_rejects_bad_input() -> None:
    K = np.array([[1000.0, 0.0, 320.0], [0.0, 1000.0, 240.0], [0.0, 0.0, 1.0]])
    t = np.array([0.0, 0.0, 3.0])
    with pytest.raises(ValueError, match="skew"):
        Camera.from_opencv("a", 640, 480, K + [[0, 0.5, 0], [0, 0, 0], [0, 0, 0]], None, np.zeros(3), t)
    with pytest.raises(ValueError, match="7 non-zero"):
        Camera.from_opencv("a", 640, 480, K, [0.1, 0.1, 0.01, 0.01, 0.1, 0.2, 0.3, 0], np.zeros(3), t)
    cam4 = Camera.from_opencv("a", 640, 480, K, [0.1, 0.01, 0.001, 0.002], np.zeros(3), t)
    np.testing.assert_array_equal(cam4.distortion, [0.1, 0.01, 0.001, 0.002, 0.0])
    cam8 = Camera.from_opencv("a", 640, 480, K, [0.1, 0.01, 0.001, 0.002, 0.3, 0, 0, 0], np.zeros(3), t)
    np.testing.assert_array_equal(cam8.distortion, [0.1, 0.01, 0.001, 0.002, 0.3])
    with pytest.raises(ValueError, match="rotation"):
        Camera.from_opencv("a", 640, 480, K, None, np.ones((3, 3)), t)


def test_validation_and_immutability() -> None:
    cam = Camera("a", 640, 480, -1000.0, [320, 240], 1.0, [0, -3, 1], [0, 0, 0])
    assert cam.h.dtype == np.float64 and not cam.h.flags.writeable
    with pytest.raises(ValueError):
        cam.position[0] = 1.0
    with pytest.raises(AttributeError):
        cam.c = 3.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="position"):
        cam.replace(position=[0, 0])
    with pytest.raises(ValueError, match="rotation"):
        cam.replace(rotation=[0, np.nan, 0])
    with pytest.raises(ValueError, match="distortion"):
        cam.replace(distortion=[0.1, 0.2])
    with pytest.raises(ValueError, match="width"):
        cam.replace(width=0)
    moved = cam.replace(position=[1, 2, 3])
    assert moved != cam and moved.replace(position=cam.position) == cam
    assert hash(moved.replace(position=cam.position)) == hash(cam)


def _central_difference(f, x: np.ndarray, step: float) -> np.ndarray:
    """Jacobian (..., m, n) of f: (..., n) → (..., m) by central differences (F.3)."""
    cols = []
    for i in range(x.shape[-1]):
        dx = np.zeros(x.shape[-1])
        dx[i] = step
        cols.append((f(x + dx) - f(x - dx)) / (2 * step))
    return np.stack(cols, axis=-1)


def _rel_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("distorted", [False, True])
def test_jacobians_against_central_differences(distorted: bool) -> None:
    rng = np.random.default_rng(4)
    for _ in range(5):
        cam = random_camera(rng, distorted)
        w = points_in_view(rng, 20)
        p, J = cam.project_jacobian(w)
        np.testing.assert_array_equal(p, cam.project(w))
        assert J.shape == (20, 2, 3)
        for i in range(20):
            num = _central_difference(cam.project, w[i], 1e-6)
            assert _rel_error(J[i], num) < 1e-6
            l_cam = cam.world_to_camera(w[i])
            num_l = _central_difference(lambda x, c=cam: c._project_cam(x)[0], l_cam, 1e-6)
            assert _rel_error(cam.dp_dl(l_cam), num_l) < 1e-6


def test_dp_dl_without_distortion_is_equation_5_10() -> None:
    rng = np.random.default_rng(5)
    cam = random_camera(rng, False)
    l_cam = cam.world_to_camera(points_in_view(rng, 5))
    c, s, (x, y, z) = cam.c, cam.s_y, l_cam.T
    zero = np.zeros_like(x)
    expected = np.stack(
        [
            np.stack([c / z, zero, -c * x / z**2], -1),
            np.stack([zero, c * s / z, -c * s * y / z**2], -1),
        ],
        axis=-2,
    )
    np.testing.assert_allclose(cam.dp_dl(l_cam), expected, rtol=1e-14)


def test_undistort_inverts_distort() -> None:
    rng = np.random.default_rng(6)
    dist = np.array([-0.25, 0.08, 1e-3, -1e-3, -0.01])
    uv = rng.uniform(-0.5, 0.5, (100, 2))
    np.testing.assert_allclose(undistort(distort(uv, dist), dist), uv, atol=1e-13)


def test_in_front() -> None:
    cam = Camera.looking_at("a", [0, -4, 1], [0, 0, 1], 800, 640, 480)
    assert cam.in_front([[0, 0, 1], [0, -8, 1]]).tolist() == [True, False]


def test_looking_at_geometry() -> None:
    cam = Camera.looking_at("a", [0.0, -5.0, 1.2], [0.0, 0.0, 1.2], 900.0, 641, 481)
    assert cam.c == -900.0 and cam.s_y == 1.0
    np.testing.assert_allclose(cam.project([0.0, 0.0, 1.2]), [320.0, 240.0], atol=1e-9)
    up = cam.project([0.0, 0.0, 1.7])
    right = cam.project([0.5, 0.0, 1.2])
    assert up[1] < 240.0 and abs(up[0] - 320.0) < 1e-9
    assert right[0] > 320.0 and abs(right[1] - 240.0) < 1e-9  # not mirrored
    rng = np.random.default_rng(7)
    for _ in range(20):
        pos = rng.uniform(-5, 5, 3)
        target = rng.uniform(-1, 1, 3)
        cam = Camera.looking_at("b", pos, target, 700.0, 640, 480)
        np.testing.assert_allclose(cam.project(target), cam.h, atol=1e-9)
        assert cam.in_front(target)
        # world +z is above the target in the image whenever the target is in front
        assert cam.project(target + [0, 0, 0.01])[1] < cam.h[1]


angles = st.floats(-np.pi + 1e-6, np.pi - 1e-6)


@settings(max_examples=200, deadline=None)
@given(omega=angles, phi=st.floats(-np.pi / 2 + 1e-4, np.pi / 2 - 1e-4), kappa=angles)
def test_euler_round_trip(omega: float, phi: float, kappa: float) -> None:
    R = rotation_from_euler([omega, phi, kappa])
    back = euler_from_rotation(R)
    np.testing.assert_allclose(back, [omega, phi, kappa], atol=1e-9)
    np.testing.assert_allclose(rotation_from_euler(back), R, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(omega=angles, sign=st.sampled_from([-1.0, 1.0]), eps=st.floats(0, 1e-10), kappa=angles)
def test_euler_near_gimbal_lock_reproduces_matrix(omega, sign, eps, kappa) -> None:
    R = rotation_from_euler([omega, sign * (np.pi / 2 - eps), kappa])
    back = euler_from_rotation(R)
    np.testing.assert_allclose(rotation_from_euler(back), R, atol=1e-9)
