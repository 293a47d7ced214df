"""The stacked projection of K cameras (camera/stack.py) against each camera's own (5.12)."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.camera import Camera, undistort
from gaitfit.camera.stack import CameraStack, camera_stack
from gaitfit.estimation.numdiff import check_jacobian


def mixed_rig() -> list[Camera]:
    """Four cameras around the origin, two with lens distortion and two without."""
    dist = [[-0.2, 0.05, 1e-3, -5e-4, 0.01], None, [0.1, -0.02, 0.0, 2e-4, 0.0], None]
    positions = [[4, 0, 1.5], [0, 4, 2.0], [-4, 0, 1.2], [0, -4, 1.8]]
    return [
        Camera.looking_at(f"cam{i}", p, [0, 0, 1], 900.0 + 50 * i, 1280, 720, distortion=d)
        for i, (p, d) in enumerate(zip(positions, dist, strict=True))
    ]


@pytest.mark.parametrize("shape", [(3,), (7, 3), (4, 5, 3)])
@pytest.mark.parametrize("distorted", [True, False])
def test_equal_to_every_camera_of_its_own(shape: tuple[int, ...], distorted: bool) -> None:
    cams = mixed_rig() if distorted else [c.replace(distortion=None) for c in mixed_rig()]
    rng = np.random.default_rng(0)
    w = rng.uniform([-1, -1, 0], [1, 1, 2], shape)
    w[..., 0] *= 4 if len(shape) > 1 else 1  # some points behind a camera
    stack = CameraStack.from_cameras(cams)
    p, dp_dw, front = stack.project_jacobian(w)
    assert p.shape == (4,) + shape[:-1] + (2,) and dp_dw.shape == (4,) + shape[:-1] + (2, 3)
    for k, cam in enumerate(cams):
        p_k, dp_k = cam.project_jacobian(w)
        np.testing.assert_array_equal(p[k], p_k)  # the same expressions
        scale = np.max(np.abs(dp_k), axis=(-1, -2), keepdims=True)  # the Jacobian's, regrouped
        np.testing.assert_allclose(dp_dw[k] / scale, dp_k / scale, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(front[k], cam.in_front(w))
        np.testing.assert_array_equal(stack.project(w)[k], cam.project(w))
        np.testing.assert_array_equal(stack.world_to_camera(w)[k], cam.world_to_camera(w))


def test_jacobian_matches_central_differences() -> None:
    stack = CameraStack.from_cameras(mixed_rig())
    w0 = np.array([0.3, -0.2, 1.1])
    assert check_jacobian(stack.project, lambda w: stack.project_jacobian(w)[1], w0) < 1e-6


def test_undistort_equals_every_camera_of_its_own() -> None:
    cams = mixed_rig()
    rng = np.random.default_rng(3)
    uv = rng.uniform(-0.6, 0.6, (4, 50, 2))
    uv[1, 3] = np.nan
    got = CameraStack.from_cameras(cams).undistort(uv)
    for k, cam in enumerate(cams):
        np.testing.assert_array_equal(got[k], undistort(uv[k], cam.distortion))


def test_stack_is_built_once_per_rig_and_checks_its_input() -> None:
    cams = mixed_rig()
    assert camera_stack(cams) is camera_stack(tuple(cams))
    assert camera_stack(cams[:2]) is not camera_stack(cams)
    assert len(camera_stack(cams[:2])) == 2
    assert CameraStack.from_cameras([c.replace(distortion=None) for c in cams]).distortion is None
    with pytest.raises(ValueError, match="at least one camera"):
        CameraStack.from_cameras([])
    with pytest.raises(ValueError, match="points_world"):
        camera_stack(cams).project(np.zeros((4, 2)))


@pytest.mark.parametrize("shape", [(3,), (7, 3), (4, 5, 3)])
@pytest.mark.parametrize("distorted", [True, False])
def test_each_camera_its_own_points(shape: tuple[int, ...], distorted: bool) -> None:
    cams = mixed_rig() if distorted else [c.replace(distortion=None) for c in mixed_rig()]
    rng = np.random.default_rng(5)
    w = rng.uniform([-1, -1, 0], [1, 1, 2], (4,) + shape)
    w[..., 0] *= 4  # some points behind a camera
    stack = CameraStack.from_cameras(cams)
    p, dp_dw, l_z = stack.project_jacobian_each(w)
    assert p.shape == (4,) + shape[:-1] + (2,) and dp_dw.shape == (4,) + shape[:-1] + (2, 3)
    for k, cam in enumerate(cams):
        p_k, dp_k = cam.project_jacobian(w[k])
        np.testing.assert_array_equal(p[k], p_k)
        scale = np.max(np.abs(dp_k), axis=(-1, -2), keepdims=True)
        np.testing.assert_allclose(dp_dw[k] / scale, dp_k / scale, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(l_z[k], cam.world_to_camera(w[k])[..., 2])
        np.testing.assert_array_equal(stack.position[k], cam.position)
    same = stack.project_jacobian(w[0])
    each = stack.project_jacobian_each(np.broadcast_to(w[0], w.shape))
    np.testing.assert_array_equal(each[0], same[0])
    np.testing.assert_array_equal(each[2] > 0, same[2])
    with pytest.raises(ValueError, match="one set per camera"):
        stack.project_jacobian_each(w[:3])
    with pytest.raises(ValueError, match="one set per camera"):
        stack.project_jacobian_each(np.zeros(3))
