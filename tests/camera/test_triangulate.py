from __future__ import annotations

import numpy as np
import pytest

from gaitfit.camera import Camera, distort, distort_jacobian, triangulate, undistort
from gaitfit.camera.triangulate import triangulate_frames


def rig(distorted: bool = True) -> list[Camera]:
    dist = [-0.2, 0.05, 1e-3, -5e-4, 0.0] if distorted else None
    positions = [[4, 0, 1.5], [0, 4, 2.0], [-4, 0, 1.2], [0, -4, 1.8]]
    return [
        Camera.looking_at(f"cam{i}", p, [0, 0, 1], 1000.0, 1280, 720, distortion=dist)
        for i, p in enumerate(positions)
    ]


def project_all(cameras: list[Camera], points: np.ndarray) -> np.ndarray:
    return np.stack([c.project(points) for c in cameras], axis=-2)


@pytest.mark.parametrize("distorted", [False, True])
def test_exact_recovery_without_noise(distorted: bool) -> None:
    rng = np.random.default_rng(10)
    cams = rig(distorted)
    X = rng.uniform([-1, -1, 0], [1, 1, 2], (200, 3))
    res = triangulate(cams, project_all(cams, X))
    assert np.max(np.abs(res.points - X)) < 1e-9
    assert np.all(res.n_views == 4)
    assert np.nanmax(res.reprojection_px) < 1e-6
    assert res.covariance.shape == (200, 3, 3)
    # the linear solution alone is exact too (undistortion by Newton's method)
    lin = triangulate(cams, project_all(cams, X), refine=False)
    assert np.max(np.abs(lin.points - X)) < 1e-8


def test_noisy_recovery_and_batch_shape() -> None:
    rng = np.random.default_rng(11)
    cams = rig()
    X = rng.uniform([-1, -1, 0], [1, 1, 2], (10, 30, 3))
    obs = project_all(cams, X) + rng.normal(0, 1.0, (10, 30, 4, 2))
    res = triangulate(cams, obs)
    assert res.points.shape == (10, 30, 3)
    assert res.reprojection_px.shape == (10, 30, 4)
    err = np.linalg.norm(res.points - X, axis=-1)
    assert np.median(err) < 0.005  # 1 px at 4 m with f = 1000 px is 4 mm
    assert np.max(err) < 0.02


def test_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(12)
    cams = rig()
    X = np.array([0.3, -0.2, 1.1])
    weights = np.array([1.0, 2.0, 0.5, 1.0])  # σ = 1 px / weight
    clean = project_all(cams, X)
    n = 4000
    noise = rng.normal(0, 1.0, (n, 4, 2)) / weights[:, None]
    res = triangulate(cams, clean + noise, np.broadcast_to(weights, (n, 4)))
    scatter = np.cov((res.points - X).T)
    predicted = res.covariance.mean(axis=0)
    sd_ratio = np.sqrt(np.diag(scatter) / np.diag(predicted))
    assert np.all(np.abs(sd_ratio - 1) < 0.15), sd_ratio
    # the whole matrix agrees in the predicted metric
    W = np.linalg.cholesky(np.linalg.inv(predicted))
    whitened = W.T @ scatter @ W
    assert np.max(np.abs(whitened - np.eye(3))) < 0.15


def test_missing_views() -> None:
    cams = rig()
    X = np.array([[0.0, 0.0, 1.0], [0.5, 0.5, 0.5], [0.1, 0.2, 0.3], [0.2, 0.1, 1.5]])
    obs = project_all(cams, X)
    w = np.ones((4, 4))
    w[0, 1:] = 0.0  # seen by one camera only
    obs[1, 1:] = np.nan  # nan coordinates: one camera only
    w[2, 2:] = 0.0  # two cameras: still triangulated
    w[3, 0] = np.nan  # nan weight is ignored
    res = triangulate(cams, obs, w)
    assert np.all(np.isnan(res.points[:2])) and np.all(np.isnan(res.covariance[:2]))
    assert res.n_views.tolist() == [1, 1, 2, 3]
    np.testing.assert_allclose(res.points[2:], X[2:], atol=1e-9)
    assert np.isnan(res.reprojection_px[2, 2:]).all() and np.isfinite(res.reprojection_px[2, :2]).all()
    assert np.isnan(res.reprojection_px[3, 0])


def test_bad_shapes() -> None:
    cams = rig()
    with pytest.raises(ValueError, match="points_2d"):
        triangulate(cams, np.zeros((5, 3, 2)))
    with pytest.raises(ValueError, match="weights"):
        triangulate(cams, np.zeros((5, 4, 2)), np.ones((5, 3)))


@pytest.mark.parametrize("distorted", [False, True])
def test_frames_at_once_equal_frame_by_frame(distorted: bool) -> None:
    """triangulate_frames stops each frame's iterations by its own test: the same numbers."""
    rng = np.random.default_rng(13)
    cams = rig(distorted)
    X = rng.uniform([-1, -1, 0], [1, 1, 2], (6, 10, 3))
    obs = project_all(cams, X) + rng.normal(0, 2.0, (6, 10, 4, 2)) * rng.uniform(0, 3, (6, 1, 1, 1))
    w = rng.uniform(0.3, 1.0, (6, 10, 4))
    w[0, :, 2:] = 0.0  # a frame seen by two cameras
    w[1, 3] = 0.0  # a point seen by none
    obs[2, 4, 1] = np.nan
    together = triangulate_frames(cams, obs, w)
    for f in range(6):
        alone = triangulate(cams, obs[f], w[f])
        for name in ("points", "covariance", "n_views", "reprojection_px"):
            np.testing.assert_array_equal(getattr(together, name)[f], getattr(alone, name))
    with pytest.raises(ValueError, match=r"\(F, \.\.\., K, 2\)"):
        triangulate_frames(cams, obs[0, 0])


def test_undistort_stops_when_converged() -> None:
    """The early stop leaves the fixed 20 Newton steps' result within rounding."""
    dist = np.array([-0.2, 0.05, 1e-3, -5e-4, 0.01])
    rng = np.random.default_rng(14)
    uv = rng.uniform(-0.6, 0.6, (500, 2))
    target = distort(uv, dist)
    fixed = target.copy()
    for _ in range(20):  # the former loop, without the stop
        r = distort(fixed, dist) - target
        J = distort_jacobian(fixed, dist)
        fixed = fixed - np.linalg.solve(J, r[..., None])[..., 0]
    np.testing.assert_allclose(undistort(target, dist), fixed, rtol=0, atol=1e-15)
    np.testing.assert_allclose(undistort(target, dist), uv, rtol=0, atol=1e-13)
