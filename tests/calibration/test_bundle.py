"""Bundle adjustment (app. G): Jacobians against central differences, recovery, σ̂ against scatter."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.calibration.bundle import (
    BoardObservations,
    PointObservations,
    _setup,
    bundle_adjust,
    camera_rows,
)
from gaitfit.camera import INTERIOR_NAMES, Camera
from gaitfit.estimation import RowBlock


def _rig(distortion=None) -> list[Camera]:
    target = np.array([0.0, 0.0, 0.9])
    spots = [(0.0, -5.0), (0.0, 5.0), (4.0, 3.0), (-4.0, -3.0)]
    return [
        Camera.looking_at(f"cam{k}", [x, y, 1.0], target, 800.0, 640, 480, distortion=distortion)
        for k, (x, y) in enumerate(spots)
    ]


def _points(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    gx, gy = np.meshgrid(np.arange(-1.5, 1.51, 0.5), [-1.5, -0.75, 0.0, 0.75, 1.5])
    floor = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    high = np.array([[x, 0.0, z] for x in (-1.0, 0.0, 1.0) for z in (0.5, 1.0, 1.5)])
    tie = np.c_[rng.uniform(-1.5, 1.5, 12), rng.uniform(-1.5, 1.5, 12), rng.uniform(0.1, 1.9, 12)]
    X = np.vstack([floor, high, tie])
    known = np.full_like(X, np.nan)
    known[: len(floor) + len(high)] = X[: len(floor) + len(high)]
    return X, known


def _observe(cams, X) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ci, pi, xy = [], [], []
    for k, c in enumerate(cams):
        p = c.project(X)
        ok = (
            c.in_front(X)
            & (p[:, 0] >= 0)
            & (p[:, 0] <= c.width - 1)
            & (p[:, 1] >= 0)
            & (p[:, 1] <= c.height - 1)
        )
        j = np.flatnonzero(ok)
        ci.append(np.full(j.size, k))
        pi.append(j)
        xy.append(p[j])
    return np.concatenate(ci), np.concatenate(pi), np.concatenate(xy)


def _dense(blocks: list[RowBlock], u: int) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((sum(b.n_rows for b in blocks), u))
    r = np.concatenate([b.r for b in blocks])
    row = 0
    for b in blocks:
        A[row : row + b.n_rows, b.cols] = b.J
        row += b.n_rows
    return A, r


def _check_problem_jacobian(prob, x: np.ndarray, rel: float = 1e-5) -> None:
    """Every column of the assembled Jacobian against central differences through ``update``."""
    A, _ = _dense(prob.evaluate(x), x.size)
    for j in range(x.size):
        h = 1e-6 if j not in prob.lay.rot_slots else 1e-7
        e = np.zeros(x.size)
        e[j] = h
        _, r_plus = _dense(prob.evaluate(prob.update(x, e)), x.size)
        _, r_minus = _dense(prob.evaluate(prob.update(x, -e)), x.size)
        numeric = (r_minus - r_plus) / (2 * h)  # r = observed − model, so ∂model/∂x = −∂r/∂x
        scale = max(np.abs(numeric).max(), np.abs(A[:, j]).max(), 1e-9)
        assert np.abs(numeric - A[:, j]).max() <= rel * scale + 1e-6, prob.names[j]


def test_interior_jacobian_matches_central_differences():
    cam = _rig([-0.2, 0.05, 0.001, -0.002, 0.01])[2]
    l_cam = cam.world_to_camera(np.array([[0.3, -0.4, 0.2], [-1.0, 0.5, 1.5]]))
    _, J = cam.interior_jacobian(l_cam)
    for i, name in enumerate(INTERIOR_NAMES):
        values = [cam.c, *cam.h, cam.s_y, *cam.distortion]

        def project(delta: float, i=i, values=values) -> np.ndarray:
            v = list(values)
            v[i] += delta
            other = cam.replace(c=v[0], h=np.array(v[1:3]), s_y=v[3], distortion=np.array(v[4:]))
            return other._project_cam(l_cam)[0]

        h = 1e-6
        numeric = (project(h) - project(-h)) / (2 * h)
        assert np.allclose(J[..., i], numeric, rtol=1e-6, atol=1e-5), name


def test_camera_rows_pose_and_point_derivatives():
    cam = _rig([-0.1, 0.02, 0.0, 0.0, 0.0])[3]
    X = np.array([[0.2, 0.1, 0.3], [-0.5, 0.8, 1.4]])
    p, Jc, Jw = camera_rows(cam, [0, 1, 2], X)
    h = 1e-6
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        num_w = (cam.project(X + e) - cam.project(X - e)) / (2 * h)
        assert np.allclose(Jw[..., i], num_w, rtol=1e-6, atol=1e-4)
        num_t = cam.replace(position=cam.position + e).project(X) - cam.replace(
            position=cam.position - e
        ).project(X)
        assert np.allclose(Jc[..., i], num_t / (2 * h), rtol=1e-6, atol=1e-4)
    assert np.allclose(p, cam.project(X))


def test_point_problem_jacobian_with_rotation_increments():
    rng = np.random.default_rng(3)
    cams = _rig([-0.05, 0.01, 0.0, 0.0, 0.0])
    X, known = _points(rng)
    X, known = X[::4], known[::4]  # floor, raised and tie points: every column is still checked
    ci, pi, xy = _observe(cams, X)
    obs = PointObservations(ci, pi, xy + rng.normal(0, 0.3, xy.shape))
    prob = _setup(cams, ["c", "hx", "hy", "s_y", "k1", "p2"], X + 0.01, None, obs, known, None, None, 0.5)
    x = prob.x0 + rng.normal(0, 1e-3, prob.x0.size)
    _check_problem_jacobian(prob, x)


def test_board_problem_jacobian():
    rng = np.random.default_rng(4)
    cams = _rig()[:2]
    grid = np.array([[i * 0.06, j * 0.06, 0.0] for j in range(4) for i in range(5)])
    poses = []
    for _ in range(3):
        T = np.eye(4)
        a = rng.normal(0, 0.3, 3)
        from scipy.spatial.transform import Rotation

        T[:3, :3] = Rotation.from_rotvec(a).as_matrix() @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3), rng.uniform(0.5, 1.2)]
        poses.append(T)
    poses = np.array(poses)
    cam_i, view_i, corner_i, xy = [], [], [], []
    for k, c in enumerate(cams):
        for v, T in enumerate(poses):
            w = grid @ T[:3, :3].T + T[:3, 3]
            cam_i += [k] * len(grid)
            view_i += [v] * len(grid)
            corner_i += list(range(len(grid)))
            xy.append(c.project(w))
    boards = BoardObservations(
        grid, np.array(cam_i), np.array(view_i), np.array(corner_i), np.vstack(xy), poses, 0
    )
    prob = _setup(cams, ["c", "hx", "hy", "k1"], None, None, None, None, None, boards, 0.5)
    assert prob.x0.size == 2 * 10 + 2 * 6  # the datum view is not an unknown
    x = prob.x0 + rng.normal(0, 1e-3, prob.x0.size)
    _check_problem_jacobian(prob, x)


def _rough(cams, rng):
    return [
        c.replace(position=c.position + rng.uniform(-0.2, 0.2, 3),
                  rotation=c.rotation + np.radians(rng.uniform(-5, 5, 3)), c=c.c * rng.uniform(0.95, 1.05))
        for c in cams
    ]  # fmt: skip


def test_led_bundle_recovers_the_rig_from_rough_poses():
    rng = np.random.default_rng(5)
    cams = _rig()
    X, known = _points(rng)
    ci, pi, xy = _observe(cams, X)
    obs = PointObservations(ci, pi, xy + rng.normal(0, 0.05, xy.shape))
    start = np.where(np.isfinite(known), known, X + rng.normal(0, 0.1, X.shape))
    res = bundle_adjust(
        _rough(cams, rng), points=start, point_observations=obs, known_xyz=known, sigma_px=0.05
    )
    assert res.adjustment.status == "converged"
    assert res.adjustment.redundancy == res.adjustment.n_observations - res.adjustment.n_unknowns
    for truth, got in zip(cams, res.cameras, strict=True):
        assert np.abs(got.position - truth.position).max() < 0.005
        dR = got.R_world_cam.T @ truth.R_world_cam
        assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.1
        assert abs(got.c - truth.c) < 1.0  # σ̂_c ≈ 0.35 px here; the bench checks the 0.5 px target
    assert np.abs(res.points - X).max() < 0.003
    assert 0.7 < res.adjustment.sigma0 < 1.3


def test_reported_sd_agrees_with_monte_carlo_scatter():
    rng = np.random.default_rng(6)
    cams = _rig()
    X, known = _points(rng)
    ci, pi, xy = _observe(cams, X)
    values, sds = [], []
    for _ in range(40):
        obs = PointObservations(ci, pi, xy + rng.normal(0, 0.2, xy.shape))
        noisy_known = known + rng.normal(0, 0.001, known.shape)
        start = np.where(np.isfinite(known), known, X)
        res = bundle_adjust(
            cams, points=start, point_observations=obs, known_xyz=noisy_known, sigma_px=0.2, robust=None
        )
        values.append([[p["position_y"][0], p["c"][0], p["omega"][0]] for p in res.parameters])
        sds.append([[p["position_y"][1], p["c"][1], p["omega"][1]] for p in res.parameters])
    ratio = np.sqrt(np.mean(np.array(sds) ** 2, axis=0)) / np.std(np.array(values), axis=0, ddof=1)
    # 40 repetitions estimate a standard deviation within about ±22 % (2σ); the bench uses 100
    assert np.all((ratio > 0.65) & (ratio < 1.45)), ratio
    assert 0.8 < np.median(ratio) < 1.2


def test_too_few_known_points_is_a_rank_defect_naming_parameters():
    rng = np.random.default_rng(7)
    cams = _rig()
    X, known = _points(rng)
    ci, pi, xy = _observe(cams, X)
    obs = PointObservations(ci, pi, xy + rng.normal(0, 0.1, xy.shape))
    # the datum's null space keeps the robust re-weighting creeping for the 300 default iterations;
    # the rank test at the end is what is checked here (calibrate refuses such a set up front)
    res = bundle_adjust(
        cams, points=X, point_observations=obs, known_xyz=np.full_like(X, np.nan), sigma_px=0.1,
        max_iterations=10,
    )  # fmt: skip
    assert res.adjustment.rank_defect >= 7  # at least the datum: 3 translations, 3 rotations, scale
    assert any(n.startswith("cam0.position") for n in res.adjustment.undetermined)


def test_bad_interior_name_is_an_input_error():
    with pytest.raises(ValueError, match="unknown parameter 'f'"):
        bundle_adjust(_rig(), interior=("f",))
