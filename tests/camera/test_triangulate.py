from __future__ import annotations

import numpy as np
import pytest

from gaitfit.camera import Camera, triangulate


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
