import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.motion import FourierFit, basis, basis_derivative, choose_harmonics, fit_series, period_search

C3 = np.array([0.2, 0.5, -0.3, 0.15, 0.1, -0.08, 0.05])  # K = 3: c0, a1, b1, a2, b2, a3, b3


def series(theta, c):
    """x(θ) = c0 + Σ a_k cos 2πkθ + b_k sin 2πkθ written out term by term."""
    th = np.asarray(theta, dtype=float)
    out = np.full(th.shape, c[0], dtype=float)
    for k in range(1, (len(c) - 1) // 2 + 1):
        out += c[2 * k - 1] * np.cos(2 * np.pi * k * th) + c[2 * k] * np.sin(2 * np.pi * k * th)
    return out


# --- basis ---------------------------------------------------------------------------------------


def test_basis_at_zero_and_quarter():
    B = basis([0.0, 0.25], 4)
    assert B.shape == (2, 9)
    np.testing.assert_allclose(B[0], [1, 1, 0, 1, 0, 1, 0, 1, 0], atol=1e-15)
    # θ = ¼: cos/sin of k·90°
    np.testing.assert_allclose(B[1], [1, 0, 1, -1, 0, 0, -1, 1, 0], atol=1e-15)


def test_basis_k0_and_periodicity():
    B0 = basis(np.linspace(-1, 2, 7), 0)
    assert B0.shape == (7, 1)
    np.testing.assert_array_equal(B0, 1.0)
    th = np.random.default_rng(0).uniform(-3, 3, 11)
    np.testing.assert_allclose(basis(th + 1.0, 3), basis(th, 3), atol=1e-12)
    np.testing.assert_allclose(basis(th, 3) @ C3, series(th, C3), atol=1e-12)


@pytest.mark.parametrize("K", [0, 1, 3, 6])
def test_basis_derivative_matches_central_differences(K):
    th = np.random.default_rng(K).uniform(-1.5, 1.5, 13)
    h = 1e-6
    num = (basis(th + h, K) - basis(th - h, K)) / (2 * h)
    D = basis_derivative(th, K)
    assert D.shape == (13, 2 * K + 1)
    np.testing.assert_allclose(D, num, atol=1e-6 * max(K, 1) ** 2)
    np.testing.assert_array_equal(D[:, 0], 0.0)


@pytest.mark.parametrize("bad", [-1, 1.5, "2"])
def test_basis_rejects_bad_k(bad):
    with pytest.raises(InputError):
        basis([0.1], bad)
    with pytest.raises(InputError):
        basis_derivative([0.1], bad)
    with pytest.raises(InputError):
        fit_series(np.arange(20) / 10, np.zeros(20), bad)


# --- fit_series ----------------------------------------------------------------------------------


def test_fit_series_exact_on_noise_free_data():
    th = np.arange(37) / 12.3 + 0.07
    c2 = np.array([-1.0, 0.3, 0.0, 0.2, -0.4, 0.0, 0.0])
    X = np.stack([series(th, C3), series(th, c2)], axis=1)
    fit = fit_series(th, X, 3)
    assert isinstance(fit, FourierFit)
    assert fit.K == 3 and fit.n_frames == 37
    np.testing.assert_allclose(fit.coefficients, np.stack([C3, c2]), atol=1e-12)
    np.testing.assert_allclose(fit.rms, 0.0, atol=1e-12)
    np.testing.assert_allclose(fit.covariance, 0.0, atol=1e-24)
    np.testing.assert_allclose(
        fit.evaluate([0.0, 0.3]), np.stack([series([0.0, 0.3], c) for c in (C3, c2)], 1)
    )


def test_fit_series_one_dimensional_input():
    th = np.arange(20) / 10.0
    fit = fit_series(th, 1.0 + np.cos(2 * np.pi * th), 2)
    assert fit.coefficients.shape == (1, 5)
    assert fit.covariance.shape == (1, 5, 5)
    np.testing.assert_allclose(fit.coefficients[0], [1, 1, 0, 0, 0], atol=1e-12)


def test_fit_series_noisy_within_bounds_and_covariance_matches_monte_carlo():
    rng = np.random.default_rng(1)
    F, reps, sig = 60, 300, 0.05
    th = np.arange(F) / 23.0 + rng.uniform(-0.01, 0.01, F)
    X = series(th, C3)[:, None] + sig * rng.standard_normal((F, reps))
    fit = fit_series(th, X, 3)
    err = fit.coefficients - C3  # (reps, 7)
    pred_sd = np.sqrt(np.einsum("nii->ni", fit.covariance))  # (reps, 7)
    # every repetition within 4.5 predicted σ, and the bulk within 2σ about as often as a Gaussian
    assert np.all(np.abs(err) < 4.5 * pred_sd)
    assert 0.9 < np.mean(np.abs(err) < 2 * pred_sd) < 0.99
    # the covariance σ̂²(BᵀB)⁻¹ matches the scatter of the coefficients
    B = basis(th, 3)
    true_sd = sig * np.sqrt(np.diag(np.linalg.inv(B.T @ B)))
    scatter = err.std(axis=0, ddof=1)
    np.testing.assert_allclose(scatter / true_sd, 1.0, atol=0.15)
    np.testing.assert_allclose(pred_sd.mean(axis=0) / scatter, 1.0, atol=0.15)
    np.testing.assert_allclose(np.mean(fit.rms), sig * np.sqrt((F - 7) / F), rtol=0.05)
    # off-diagonals too: predicted vs empirical correlation of the coefficients
    emp = np.cov(err.T)
    np.testing.assert_allclose(fit.covariance.mean(axis=0), emp, atol=0.2 * true_sd.max() ** 2)


def test_fit_series_skips_nan_frames():
    rng = np.random.default_rng(2)
    th = np.arange(40) / 9.0
    X = np.stack([series(th, C3), series(th, -C3)], 1) + 0.01 * rng.standard_normal((40, 2))
    ref = fit_series(np.delete(th, [3, 17, 25]), np.delete(X, [3, 17, 25], axis=0), 3)
    Xn = X.copy()
    Xn[3, 0] = np.nan  # a nan in one series removes the frame from all
    Xn[17, 1] = np.nan
    thn = th.copy()
    thn[25] = np.nan
    fit = fit_series(thn, Xn, 3)
    assert fit.n_frames == 37
    np.testing.assert_allclose(fit.coefficients, ref.coefficients, atol=1e-12)
    np.testing.assert_allclose(fit.covariance, ref.covariance, atol=1e-15)
    assert np.all(np.isfinite(fit.coefficients))


def test_fit_series_errors():
    th = np.arange(20) / 10.0
    with pytest.raises(InputError, match="frames"):
        fit_series(th[:6], np.zeros(6), 3)  # 6 < 7 coefficients
    x = np.zeros(20)
    x[:14] = np.nan
    with pytest.raises(InputError):
        fit_series(th, x, 3)  # only 6 finite frames
    with pytest.raises(InputError, match="rank"):
        fit_series(np.full(20, 0.3), np.zeros(20), 1)  # all phases equal
    with pytest.raises(InputError, match="rank"):
        fit_series(np.tile([0.0, 0.5], 10), np.zeros(20), 1)  # sin 2πθ ≡ 0
    with pytest.raises(InputError):
        fit_series(th, np.zeros(19), 2)
    with pytest.raises(InputError):
        fit_series(th, np.zeros((20, 2, 2)), 2)
    with pytest.raises(InputError):
        fit_series(th, np.zeros((20, 1)), -1)


# --- period_search -------------------------------------------------------------------------------


def test_period_search_finds_period_between_grid_points():
    rng = np.random.default_rng(3)
    T, fps = 1.13, 25.0
    t = np.arange(150) / fps
    X = np.stack([series(t / T, C3), 10.0 * series(t / T + 0.3, C3[::-1])], 1)
    X += np.array([0.02, 0.2]) * rng.standard_normal(X.shape)
    grid = np.arange(0.8, 1.51, 0.05)
    best, cost = period_search(t, X, 3, grid)
    assert cost.shape == grid.shape
    assert np.all(np.isfinite(cost))
    i = int(np.argmin(cost))
    assert abs(grid[i] - T) <= 0.05 / 2 + 1e-9  # the grid minimum is the nearest candidate
    assert abs(best - T) < 0.01 * T
    # the refinement moved between grid points and towards the true period
    assert abs(best - T) < np.min(np.abs(grid - T))
    assert np.min(np.abs(grid - best)) > 1e-3


def test_period_search_scales_series():
    """A series with a large range must not decide alone: scaling one series leaves the result."""
    rng = np.random.default_rng(4)
    t = np.arange(120) / 25.0
    X = np.stack([series(t / 1.0, C3), series(t / 1.0 + 0.2, C3)], 1) + 0.02 * rng.standard_normal((120, 2))
    grid = np.linspace(0.7, 1.4, 15)
    b1, c1 = period_search(t, X, 3, grid)
    b2, c2 = period_search(t, X * np.array([1.0, 1000.0]), 3, grid)
    assert b1 == pytest.approx(b2, rel=1e-9)
    np.testing.assert_allclose(c1, c2, rtol=1e-9)
    assert b1 == pytest.approx(1.0, rel=0.01)


def test_period_search_errors():
    t = np.arange(50) / 25.0
    x = np.sin(2 * np.pi * t)
    with pytest.raises(InputError):
        period_search(t, x, 2, [0.9, 1.0])  # fewer than 3 candidates
    with pytest.raises(InputError):
        period_search(t, x, 2, [1.0, 0.9, 1.1])  # not increasing
    with pytest.raises(InputError):
        period_search(t, x, 2, [0.0, 0.5, 1.0])  # not > 0
    with pytest.raises(InputError):
        period_search(t[:-1], x, 2, [0.9, 1.0, 1.1])
    with pytest.raises(InputError):
        period_search(t[:5], x[:5], 2, [0.9, 1.0, 1.1])  # 5 frames < 2K + 2
    with pytest.raises(InputError):
        period_search(t, x, -2, [0.9, 1.0, 1.1])


# --- choose_harmonics ----------------------------------------------------------------------------


def test_choose_harmonics_picks_true_k():
    rng = np.random.default_rng(5)
    th = np.arange(100) / 27.0
    X = np.stack([series(th, C3), series(th + 0.4, 0.5 * C3)], 1) + 0.01 * rng.standard_normal((100, 2))
    K, bic = choose_harmonics(th, X, 8)
    assert K == 3
    assert bic.shape == (9,)
    assert np.all(np.isfinite(bic))
    assert np.argmin(bic) == 3
    assert np.all(np.diff(bic[:4]) < 0)  # each true harmonic pays for itself
    assert np.all(bic[4:] > bic[3])  # more harmonics only fit noise


def test_choose_harmonics_limits_and_errors():
    th = np.arange(9) / 4.5
    x = series(th, C3[:3]) + 0.01 * np.random.default_rng(6).standard_normal(9)
    K, bic = choose_harmonics(th, x, 6)
    # N = 9 frames: K is tried while 5 residual degrees of freedom remain (N ≥ 2K + 6), i.e. K ≤ 1
    assert np.all(np.isfinite(bic[:2])) and np.all(np.isinf(bic[2:]))
    assert 0 <= K <= 1
    with pytest.raises(InputError):
        choose_harmonics(th[:2], x[:2], 3)
    with pytest.raises(InputError):
        choose_harmonics(th[:5], x, 3)  # lengths differ
    th_nan = th.copy()
    th_nan[3] = np.nan  # a frame without a phase is left out, not an SVD failure
    assert choose_harmonics(th_nan, x, 1)[0] in (0, 1)
    with pytest.raises(InputError):
        choose_harmonics(th, x, -1)
