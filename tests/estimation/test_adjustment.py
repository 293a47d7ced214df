import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import RowBlock, adjust, linear_rows, prior_rows

# --------------------------------------------------------------------------------------------
# problems


def decay_problem(rng, a=2.0, b=0.7, sigma=0.02, n=40):
    t = np.linspace(0.0, 5.0, n)
    y = a * np.exp(-b * t) + rng.normal(0.0, sigma, n)

    def evaluate(x):
        e = np.exp(-x[1] * t)
        J = np.c_[e, -x[0] * t * e]
        return [RowBlock(np.array([0, 1]), J, y - x[0] * e, np.full(n, sigma), "decay")]

    return evaluate


def line_blocks(t, y, sigma, group=None):
    A = np.c_[np.ones_like(t), t, t**2]

    def evaluate(x):
        r = y - A @ x
        return [RowBlock(np.arange(3), A, r, sigma, "line", group)]

    return A, evaluate


# --------------------------------------------------------------------------------------------
# linear regression against the textbook formulas (C.4, C.5, C.9)


def test_weighted_linear_regression_equals_closed_form():
    rng = np.random.default_rng(0)
    t = np.linspace(-2, 3, 30)
    sigma = rng.uniform(0.05, 0.5, t.size)
    y = 1.0 - 0.5 * t + 0.3 * t**2 + rng.normal(0, sigma)
    A, evaluate = line_blocks(t, y, sigma)
    res = adjust(evaluate, np.zeros(3), ["c0", "c1", "c2"])

    P = np.diag(1.0 / sigma**2)  # σ0 = 1
    N = A.T @ P @ A
    Q = np.linalg.inv(N)
    x_hat = Q @ A.T @ P @ y
    v = A @ x_hat - y
    n, u = A.shape
    s0 = np.sqrt(v @ P @ v / (n - u))
    lstsq = np.linalg.lstsq(A / sigma[:, None], y / sigma, rcond=None)[0]

    assert res.status == "converged" and res.success
    assert np.allclose(res.x, x_hat, rtol=1e-10, atol=1e-12)
    assert np.allclose(res.x, lstsq, rtol=1e-10, atol=1e-12)
    assert res.redundancy == n - u and res.rank == u and res.rank_defect == 0
    assert res.n_observations == n and res.n_unknowns == u
    assert res.sigma0 == pytest.approx(s0, rel=1e-9)
    assert np.allclose(res.cofactor, Q, rtol=1e-8)
    assert np.allclose(res.covariance, s0**2 * Q, rtol=1e-8)
    assert np.allclose(res.sd, s0 * np.sqrt(np.diag(Q)), rtol=1e-8)
    assert res.sd_of("c1") == pytest.approx(s0 * np.sqrt(Q[1, 1]), rel=1e-8)
    assert np.allclose(res.residuals, v, atol=1e-10)
    assert np.allclose(res.normalized_residuals, v / sigma, atol=1e-9)
    assert res.iterations <= 3
    assert np.isfinite(res.condition) and res.condition >= 1.0
    assert "converged" in res.message


def test_sigma0_prior_scales_sigma0_but_not_the_covariance():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, 20)
    y = 2 * t + rng.normal(0, 0.1, t.size)
    _, evaluate = line_blocks(t, y, np.full(t.size, 0.1))
    r1 = adjust(evaluate, np.zeros(3), ["a", "b", "c"])
    r2 = adjust(evaluate, np.zeros(3), ["a", "b", "c"], sigma0_prior=3.0)
    assert r2.sigma0 == pytest.approx(3.0 * r1.sigma0, rel=1e-9)
    assert np.allclose(r1.covariance, r2.covariance, rtol=1e-8)
    assert np.allclose(r1.x, r2.x)


def test_zero_redundancy_uses_prior_sigma0():
    t = np.array([0.0, 1.0, 2.0])
    _, evaluate = line_blocks(t, np.array([1.0, 2.0, 5.0]), np.full(3, 0.5))
    res = adjust(evaluate, np.zeros(3), ["a", "b", "c"], sigma0_prior=2.0)
    assert res.redundancy == 0 and np.isnan(res.sigma0)
    assert np.allclose(res.covariance, 4.0 * res.cofactor)
    assert np.all(np.isfinite(res.sd))


def test_rms_and_count_by_group():
    rng = np.random.default_rng(2)
    t = np.linspace(0, 1, 40)
    sigma = np.where(np.arange(40) < 20, 0.01, 1.0)
    y = 1 + t + rng.normal(0, sigma)
    group = (np.arange(40) >= 20).astype(int)
    A, line = line_blocks(t, y, sigma, group)

    def evaluate(x):
        return [*line(x), prior_rows(x, np.zeros(3), 100.0, np.arange(3))]

    res = adjust(evaluate, np.zeros(3), ["a", "b", "c"])
    assert res.count_by_group() == {0: 20, 1: 20}
    assert res.count_by_group("prior") == {}
    rms = res.rms_by_group("line")
    v = res.residuals
    assert rms[0] == pytest.approx(np.sqrt(np.mean(v[:20] ** 2)))
    assert rms[1] == pytest.approx(np.sqrt(np.mean(v[20:40] ** 2)))
    assert rms[1] > 10 * rms[0]
    assert res.kinds[-1] == "prior" and res.groups[-1] == -1


# --------------------------------------------------------------------------------------------
# non-linear: Levenberg–Marquardt (B.12) vs plain Gauss–Newton


def test_lm_converges_from_poor_start_where_gauss_newton_fails():
    evaluate = decay_problem(np.random.default_rng(3))
    good = adjust(evaluate, np.array([1.9, 0.69]), ["a", "b"])
    assert good.success
    for x0 in ([1.0, 5.0], [10.0, 10.0], [0.5, 3.0], [5.0, -1.0]):
        lm = adjust(evaluate, np.array(x0), ["a", "b"])
        gn = adjust(evaluate, np.array(x0), ["a", "b"], damping=None)
        assert lm.success, lm.message
        assert np.allclose(lm.x, good.x, rtol=1e-8)
        assert np.all(np.isfinite(gn.x))
        if x0 == [5.0, -1.0]:  # here Gauss–Newton gets there, but more slowly
            assert gn.success and gn.iterations > lm.iterations
        else:
            assert gn.status == "diverged" and "Gauss–Newton" in gn.message
    # from a good start both agree
    gn = adjust(evaluate, np.array([1.9, 0.69]), ["a", "b"], damping=None)
    assert gn.success and np.allclose(gn.x, good.x, rtol=1e-8)


def test_max_iterations_is_reported_not_raised():
    evaluate = decay_problem(np.random.default_rng(4))
    res = adjust(evaluate, np.array([1.0, 5.0]), ["a", "b"], max_iterations=2)
    assert res.status == "max_iterations" and not res.success
    assert res.iterations == 2 and "not converged" in res.message


def test_wrong_jacobian_is_reported_as_diverged():
    t = np.linspace(0, 1, 10)
    y = 3.0 * t

    def evaluate(x):  # J has the wrong sign: no step along it lowers the cost
        return [RowBlock(np.array([0]), -t[:, None], y - x[0] * t, np.ones(10), "bad")]

    res = adjust(evaluate, np.array([0.0]), ["k"])
    assert res.status == "diverged" and "Jacobian" in res.message


def test_update_callable_is_used():
    t = np.linspace(0, 1, 10)
    y = -2.0 * t  # the unconstrained optimum k = -2 violates k >= 0

    def evaluate(x):
        return [RowBlock(np.array([0]), t[:, None], y - x[0] * t, np.full(10, 0.1), "l")]

    res = adjust(evaluate, np.array([1.0]), ["k"], update=lambda x, dx: np.maximum(x + dx, 0.0))
    assert res.x[0] == 0.0


# --------------------------------------------------------------------------------------------
# Monte-Carlo: predicted σ̂ against the scatter of repeated noisy fits (mrcal style)


def test_monte_carlo_covariance_matches_scatter():
    rng = np.random.default_rng(12345)
    truth = np.array([2.0, 0.7])
    estimates, sds = [], []
    for _ in range(500):
        res = adjust(decay_problem(rng), truth * 1.1, ["a", "b"])
        assert res.success
        estimates.append(res.x)
        sds.append(res.sd)
    estimates = np.array(estimates)
    sds = np.array(sds)
    empirical = estimates.std(axis=0, ddof=1)
    predicted = sds.mean(axis=0)
    assert np.all(np.abs(empirical / predicted - 1.0) < 0.15), (empirical, predicted)
    inside = np.abs(estimates - truth) <= 3.0 * sds
    assert np.all(inside.mean(axis=0) >= 0.99)


# --------------------------------------------------------------------------------------------
# rank defect (C.8)


def sum_problem(rng, sparse=None):
    t = np.linspace(0, 2, 25)
    y = (1.0 + 2.0) * t + 0.5 * np.exp(-t) + rng.normal(0, 0.01, t.size)

    def evaluate(x):
        # a and b only enter as a + b; c is determined
        m = (x[0] + x[1]) * t + x[2] * np.exp(-x[3] * t)
        J = np.c_[t, t, np.exp(-x[3] * t), -x[2] * t * np.exp(-x[3] * t)]
        return [RowBlock(np.arange(4), J, y - m, np.full(t.size, 0.01), "sum")]

    return t, y, evaluate


def test_rank_defect_is_reported_with_names():
    rng = np.random.default_rng(5)
    t, y, evaluate = sum_problem(rng)
    res = adjust(evaluate, np.array([0.0, 0.0, 1.0, 0.5]), ["a", "b", "c", "d"])
    assert res.status == "rank_defect" and not res.success
    assert res.rank_defect == 1 and res.rank == 3
    assert res.undetermined == ("a", "b")
    assert "a" in res.message and "b" in res.message and "rank defect 1" in res.message
    assert np.isnan(res.sd_of("a")) and np.isnan(res.sd_of("b"))
    assert np.isfinite(res.sd_of("c")) and np.isfinite(res.sd_of("d"))
    assert res.condition > 1e12
    assert res.redundancy == t.size - 3

    # the same data with the sum as one parameter: identical c, d and their σ̂
    def merged(x):
        m = x[0] * t + x[1] * np.exp(-x[2] * t)
        J = np.c_[t, np.exp(-x[2] * t), -x[1] * t * np.exp(-x[2] * t)]
        return [RowBlock(np.arange(3), J, y - m, np.full(t.size, 0.01), "sum")]

    ref = adjust(merged, np.array([0.0, 1.0, 0.5]), ["s", "c", "d"])
    assert ref.success
    assert res.x[0] + res.x[1] == pytest.approx(ref.x[0], rel=1e-8)
    assert np.allclose(res.x[2:], ref.x[1:], rtol=1e-7)
    assert res.sigma0 == pytest.approx(ref.sigma0, rel=1e-6)
    assert np.allclose(res.sd[2:], ref.sd[1:], rtol=1e-6)


def test_untouched_parameter_is_undetermined():
    t = np.linspace(0, 1, 10)
    y = 1 + t

    def evaluate(x):
        return [linear_rows(np.c_[np.ones(10), t], [0, 1], y, x, 0.1, "line")]

    res = adjust(evaluate, np.zeros(3), ["a", "b", "ghost"])
    assert res.status == "rank_defect" and res.undetermined == ("ghost",)
    assert np.allclose(res.x[:2], [1.0, 1.0])


# --------------------------------------------------------------------------------------------
# robust estimation (R2.6)


@pytest.mark.parametrize("method", ["huber", "tukey"])
def test_robust_recovers_truth_with_gross_outliers(method):
    rng = np.random.default_rng(6)
    t = np.linspace(0, 10, 100)
    truth = np.array([1.0, 0.5, 0.0])
    y = truth[0] + truth[1] * t + rng.normal(0, 0.05, t.size)
    bad = rng.choice(t.size, 10, replace=False)
    y[bad] += rng.uniform(2.0, 5.0, bad.size)  # 40–100 σ, one-sided
    _, evaluate = line_blocks(t, y, np.full(t.size, 0.05))
    good = np.setdiff1d(np.arange(t.size), bad)
    _, clean_eval = line_blocks(t[good], y[good], np.full(good.size, 0.05))
    clean = adjust(clean_eval, np.zeros(3), ["a", "b", "c"])  # LS without the outliers
    ls = adjust(evaluate, np.zeros(3), ["a", "b", "c"])
    rob = adjust(evaluate, np.zeros(3), ["a", "b", "c"], robust=method)
    err_ls = np.linalg.norm(ls.x - clean.x)
    err_rob = np.linalg.norm(rob.x - clean.x)
    assert rob.success, rob.message
    assert err_rob < err_ls / 10
    assert np.linalg.norm(rob.x - truth) < 2 * np.linalg.norm(clean.x - truth)
    assert np.all(rob.robust_weights[bad] < 0.2)
    assert np.median(rob.robust_weights[good]) > 0.9
    if method == "tukey":
        assert np.all(rob.robust_weights[bad] == 0.0)
        assert rob.redundancy == t.size - bad.size - 3
        assert rob.sigma0 == pytest.approx(1.0, abs=0.2)
    assert np.all(ls.robust_weights == 1.0)


def test_robust_kinds_limits_reweighting():
    rng = np.random.default_rng(8)
    t = np.linspace(0, 1, 30)
    y = 1 + t + rng.normal(0, 0.01, 30)
    _, line = line_blocks(t, y, np.full(30, 0.01))

    def evaluate(x):
        return [*line(x), prior_rows(x, x, 10.0, np.arange(3), "friction")]

    res = adjust(evaluate, np.zeros(3), ["a", "b", "c"], robust="huber", robust_kinds=["line"])
    assert np.all(res.robust_weights[res.kinds == "friction"] == 1.0)
    assert res.success


# --------------------------------------------------------------------------------------------
# sparse path


def range_sequence(rng, T=150):
    """2D track p_t observed by ranges to 3 beacons, smoothed by second differences (u = 2T)."""
    beacons = np.array([[0.0, 5.0], [10.0, 5.0], [5.0, -5.0]])
    tt = np.linspace(0, 1, T)
    truth = np.c_[10 * tt, np.sin(2 * np.pi * tt)]
    ranges = np.linalg.norm(truth[:, None] - beacons[None], axis=2) + rng.normal(0, 0.05, (T, 3))

    def evaluate(x):
        p = x.reshape(T, 2)
        d = p[:, None] - beacons[None]  # (T, 3, 2)
        rho = np.linalg.norm(d, axis=2)
        blocks = []
        for k in range(T):
            blocks.append(
                RowBlock(
                    np.array([2 * k, 2 * k + 1]),
                    d[k] / rho[k][:, None],
                    ranges[k] - rho[k],
                    np.full(3, 0.05),
                    "range",
                    np.arange(3),
                )
            )
        coeff = np.array([1.0, -2.0, 1.0])
        for k in range(T - 2):
            for c in range(2):
                cols = np.array([2 * k + c, 2 * k + 2 + c, 2 * k + 4 + c])
                blocks.append(linear_rows(coeff[None], cols, 0.0, x, 0.02, "smooth"))
        return blocks

    x0 = (truth + rng.normal(0, 0.3, truth.shape)).ravel()
    return evaluate, x0, [f"p{k}_{c}" for k in range(T) for c in "xy"]


def test_sparse_path_equals_dense_path():
    evaluate, x0, names = range_sequence(np.random.default_rng(9))
    dense = adjust(evaluate, x0, names, sparse=False)
    sparse = adjust(evaluate, x0, names)  # u = 300 > 200: sparse automatically
    assert dense.success and sparse.success, (dense.message, sparse.message)
    assert np.allclose(sparse.x, dense.x, atol=1e-9)
    assert sparse.sigma0 == pytest.approx(dense.sigma0, rel=1e-8)
    assert sparse.rank == dense.rank == 300
    assert sparse.redundancy == dense.redundancy
    assert np.allclose(sparse.sd, dense.sd, rtol=1e-6)
    assert np.allclose(sparse.covariance, dense.covariance, rtol=1e-5, atol=1e-12)
    assert np.isfinite(sparse.condition)
    assert sparse.rms_by_group("range").keys() == {0, 1, 2}


def test_sparse_covariance_of_requested_columns_and_rank_defect():
    evaluate, x0, names = range_sequence(np.random.default_rng(10), T=60)
    names = [*names, "free_a", "free_b"]

    def with_sum(x):
        # two extra parameters observed only through their sum
        row = linear_rows(np.array([[1.0, 1.0]]), [120, 121], 3.0, x, 0.01, "sum")
        return [*evaluate(x[:120]), row]

    x0 = np.r_[x0, 0.0, 0.0]
    res = adjust(with_sum, x0, names, sparse=True, covariance_cols=[0, 1, 120])
    assert res.status == "rank_defect" and res.rank_defect == 1
    assert set(res.undetermined) == {"free_a", "free_b"}
    assert res.cofactor.shape == (3, 3) and res.covariance_cols == (0, 1, 120)
    assert np.isnan(res.sd[120]) and np.isnan(res.sd[121])
    assert res.x[120] + res.x[121] == pytest.approx(3.0)
    dense = adjust(with_sum, x0, names, sparse=False)
    assert dense.undetermined == res.undetermined
    # σ̂ of every determined parameter, in or outside covariance_cols, as on the dense path
    np.testing.assert_allclose(res.sd[:120], dense.sd[:120], rtol=1e-6)


def test_sparse_rank_defect_coupled_to_determined_parameters():
    """The null space mixes with a determined column: its σ̂ must not be spoilt (nor read 0)."""
    rng = np.random.default_rng(0)
    t = rng.normal(size=(60, 3))
    A = np.c_[t[:, 0], t[:, 1], t[:, 1], t[:, 2] + 0.05 * t[:, 1]]
    y = A @ np.array([1.0, 2.0, 3.0, 4.0]) + rng.normal(0, 0.01, 60)
    results = [
        adjust(
            lambda x: [linear_rows(A, np.arange(4), y, x, 0.01, "l")], np.zeros(4), list("abcd"), sparse=sp
        )
        for sp in (False, True)
    ]
    dense, sparse = results
    assert sparse.undetermined == dense.undetermined == ("b", "c")
    np.testing.assert_allclose(sparse.sd[[0, 3]], dense.sd[[0, 3]], rtol=1e-6)
    assert np.all(np.isnan(sparse.sd[[1, 2]]))


# --------------------------------------------------------------------------------------------
# bad input


def test_bad_input_raises_value_error_naming_the_argument():
    _, evaluate = line_blocks(np.arange(5.0), np.arange(5.0), np.ones(5))
    names = ["a", "b", "c"]
    cases = [
        (dict(x0=np.zeros((3, 1))), "x0"),
        (dict(x0=np.array([0.0, np.nan, 0.0])), "x0"),
        (dict(names=["a", "b"]), "names"),
        (dict(names=["a", "a", "c"]), "names"),
        (dict(damping="dogleg"), "damping"),
        (dict(robust="cauchy"), "robust"),
        (dict(robust="huber", robust_k=-1.0), "robust_k"),
        (dict(max_iterations=0), "max_iterations"),
        (dict(tol=0.0), "tol"),
        (dict(mu0=-1.0), "mu0"),
        (dict(sigma0_prior=0.0), "sigma0_prior"),
        (dict(rank_tol=2.0), "rank_tol"),
        (dict(covariance_cols=[5]), "covariance_cols"),
    ]
    for override, word in cases:
        kwargs = dict(x0=np.zeros(3), names=names) | override
        x0 = kwargs.pop("x0")
        nm = kwargs.pop("names")
        with pytest.raises(ValueError, match=word):
            adjust(evaluate, x0, nm, **kwargs)
    with pytest.raises(InputError, match="column 7"):
        adjust(
            lambda x: [RowBlock(np.array([7]), np.ones((1, 1)), np.zeros(1), np.ones(1), "k")],
            np.zeros(3),
            names,
        )
    with pytest.raises(InputError, match="evaluate"):
        adjust(lambda x: None, np.zeros(3), names)
    with pytest.raises(InputError, match="update"):
        adjust(evaluate, np.zeros(3), names, update=lambda x, dx: np.zeros(2))


def test_result_is_frozen():
    _, evaluate = line_blocks(np.arange(5.0), np.arange(5.0), np.ones(5))
    res = adjust(evaluate, np.zeros(3), ["a", "b", "c"])
    with pytest.raises(ValueError):
        res.x[0] = 1.0
    with pytest.raises(AttributeError):
        res.status = "diverged"
    with pytest.raises(InputError, match="zzz"):
        res.sd_of("zzz")


def test_large_sparse_problem_skips_the_covariance_block_but_not_the_sds():
    evaluate, x0, names = range_sequence(np.random.default_rng(11), T=1050)  # u = 2100
    res = adjust(evaluate, x0, names)
    assert res.success and res.n_unknowns == 2100
    assert res.cofactor.shape == (0, 0) and res.covariance_cols == ()
    assert np.all(np.isfinite(res.sd)) and np.all(res.sd > 0) and res.undetermined == ()
    block = adjust(evaluate, x0, names, covariance_cols=[0, 1, 2099])
    np.testing.assert_allclose(np.sqrt(np.diag(block.covariance)), res.sd[[0, 1, 2099]], rtol=1e-9)


def test_the_sparse_condition_number_is_reproducible_and_leaves_the_global_random_state():
    """onenormest draws from numpy's global state: the estimate must not depend on it."""
    evaluate, x0, names = range_sequence(np.random.default_rng(9))
    dense = adjust(evaluate, x0, names, sparse=False)
    conditions = []
    for seed in (1, 2, 3):
        np.random.seed(seed)  # noqa: NPY002 — what some other code did before
        before = np.random.get_state()[1].copy()  # noqa: NPY002
        conditions.append(adjust(evaluate, x0, names).condition)
        assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    assert conditions[0] == conditions[1] == conditions[2]
    # the 1-norm condition (estimated) and the dense path's 2-norm one agree within a small factor
    assert 0.1 * dense.condition <= conditions[0] <= 10 * dense.condition


def test_assembled_design_matrix_puts_every_block_in_its_columns():
    """Dense A (slices for runs of columns, index arrays otherwise) equals the sparse A and a loop."""
    from gaitfit.estimation.design import assemble

    rng = np.random.default_rng(2)
    col_sets = [np.arange(3, 8), np.array([0, 2, 9]), np.array([6, 1, 4]), np.array([5]), np.arange(10)]
    blocks = [
        RowBlock(c, rng.normal(size=(m, c.size)), rng.normal(size=m), np.ones(m), "k", None)
        for c, m in zip(col_sets, (4, 3, 2, 1, 5), strict=True)
    ]
    dense, sparse = assemble(blocks, 10, False), assemble(blocks, 10, True)
    want, row = np.zeros((15, 10)), 0
    for b in blocks:
        for i in range(b.n_rows):
            for j, c in enumerate(b.cols):
                want[row + i, c] = b.J[i, j]
        row += b.n_rows
    np.testing.assert_array_equal(dense.A, want)
    np.testing.assert_array_equal(sparse.A.toarray(), want)
    np.testing.assert_array_equal(dense.dy, np.concatenate([b.r for b in blocks]))


def test_damped_step_solves_the_marquardt_system_and_falls_back_when_not_positive_definite():
    from gaitfit.estimation.design import _solve

    rng = np.random.default_rng(4)
    A = rng.normal(size=(30, 6))
    Ns, bs = A.T @ A, rng.normal(size=6)
    import scipy.linalg as sla

    want = sla.cho_solve(sla.cho_factor(Ns + 0.1 * np.eye(6)), bs)  # what it calls LAPACK in place of
    assert _solve(Ns, bs, 0.1, 1e-10).tobytes() == want.tobytes()
    np.testing.assert_allclose(want, np.linalg.solve(Ns + 0.1 * np.eye(6), bs), rtol=1e-12)
    indefinite = np.diag([1.0, 2.0, -3.0])  # + μI is not positive definite: the pseudo-inverse step
    np.testing.assert_allclose(_solve(indefinite, np.ones(3), 0.5, 1e-10), [1.0, 0.5, -1 / 3], rtol=1e-12)
    with pytest.raises(ValueError, match="infs or NaNs"):
        _solve(np.full((2, 2), np.nan), np.ones(2), 0.1, 1e-10)
    with pytest.raises(ValueError, match="infs or NaNs"):  # a non-finite right-hand side as well
        _solve(np.eye(2), np.array([1.0, np.inf]), 0.1, 1e-10)
    assert _solve(np.zeros((0, 0)), np.zeros(0), 0.1, 1e-10).shape == (0,)
