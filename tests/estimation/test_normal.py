import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import NormalBlock, RowBlock, linear_rows, normal_block, robust_scale
from gaitfit.estimation.normal import HUBER_K

U = 6


def make_blocks(rng, outlier=False):
    """Three overlapping blocks of different kinds over U parameters."""
    x = rng.normal(size=U)
    b1 = RowBlock(
        cols=np.array([0, 2, 3]),
        J=rng.normal(size=(5, 3)),
        r=rng.normal(size=5),
        sigma=rng.uniform(0.5, 2.0, 5),
        kind="point2d",
    )
    r2 = rng.normal(size=7)
    if outlier:
        r2[4] = 40.0
    b2 = RowBlock(
        cols=np.array([5, 1, 2, 4]),
        J=rng.normal(size=(7, 4)),
        r=r2,
        sigma=rng.uniform(0.5, 2.0, 7),
        kind="contour",
        group=np.array([0, 0, 1, 1, 1, 2, 0]),
    )
    b3 = linear_rows([[1.0, -1.0], [0.5, 2.0]], [3, 0], [0.1, -0.2], x, [0.3, 0.7])
    return [b1, b2, b3]


def dense(blocks, u=U):
    A = np.concatenate([np.eye(u)[b.cols].T @ b.J.T for b in blocks], axis=1).T  # (m, u)
    r = np.concatenate([b.r for b in blocks])
    sig = np.concatenate([b.sigma for b in blocks])
    kinds = np.concatenate([[b.kind] * b.n_rows for b in blocks])
    return A, r, sig, kinds


def test_dense_helper_places_columns():
    b = RowBlock(
        cols=np.array([4, 1]), J=np.array([[2.0, 3.0]]), r=np.array([1.0]), sigma=np.array([1.0]), kind="k"
    )
    A, *_ = dense([b])
    np.testing.assert_array_equal(A, [[0, 3, 0, 0, 2, 0]])


def test_normal_block_equals_dense_normal_equations():
    rng = np.random.default_rng(0)
    blocks = make_blocks(rng)
    A, r, sig, _ = dense(blocks)
    P = np.diag(1.0 / sig**2)
    nb = normal_block(blocks, U)
    assert isinstance(nb, NormalBlock)
    np.testing.assert_allclose(nb.N, A.T @ P @ A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nb.b, A.T @ P @ r, rtol=1e-12, atol=1e-12)
    assert nb.cost == pytest.approx(float(r @ P @ r), rel=1e-12)
    assert nb.wss == pytest.approx(nb.cost, rel=1e-12)
    assert nb.n_rows == 14
    # the solution of the reduced equations is the least-squares solution of the rows
    dx = np.linalg.solve(nb.N, nb.b)
    W = 1.0 / sig
    np.testing.assert_allclose(dx, np.linalg.lstsq(A * W[:, None], r * W, rcond=None)[0], rtol=1e-9)


def test_normal_block_skips_empty_blocks_and_sums_linearly():
    rng = np.random.default_rng(1)
    blocks = make_blocks(rng)
    empty = RowBlock(cols=np.array([0]), J=np.zeros((0, 1)), r=np.zeros(0), sigma=np.zeros(0), kind="contour")
    a = normal_block(blocks[:2], U)
    b = normal_block([blocks[2], empty], U)
    c = normal_block([empty, *blocks], U)
    np.testing.assert_allclose(c.N, a.N + b.N, atol=1e-12)
    np.testing.assert_allclose(c.b, a.b + b.b, atol=1e-12)
    assert c.cost == pytest.approx(a.cost + b.cost)
    assert c.n_rows == a.n_rows + b.n_rows
    z = normal_block([], 3)
    np.testing.assert_array_equal(z.N, np.zeros((3, 3)))
    assert z.cost == 0.0 and z.n_rows == 0 and z.group_ss == {}


def test_huber_weight_of_single_outlier_row():
    blk = RowBlock(
        cols=np.array([0]), J=np.array([[1.0]]), r=np.array([10.0]), sigma=np.array([1.0]), kind="contour"
    )
    nb = normal_block([blk], 1, scale=1.0, robust_kinds=("contour",))
    # w = k/|t| = 0.1345: N = w, b = w·Δy = k
    assert nb.N[0, 0] == pytest.approx(HUBER_K / 10.0)
    assert nb.b[0] == pytest.approx(HUBER_K)
    assert nb.wss == pytest.approx(HUBER_K / 10.0 * 100.0)
    assert nb.cost == pytest.approx(2.0 * (HUBER_K * 10.0 - 0.5 * HUBER_K**2))
    assert nb.n_rows == 1
    # with scale 2 and σ 2: t = (10/2)/2 = 2.5, w = k/2.5
    blk2 = RowBlock(
        cols=np.array([0]), J=np.array([[1.0]]), r=np.array([10.0]), sigma=np.array([2.0]), kind="contour"
    )
    nb2 = normal_block([blk2], 1, scale=2.0, robust_kinds=("contour",))
    w = HUBER_K / 2.5
    assert nb2.N[0, 0] == pytest.approx(w / 4.0)
    assert nb2.b[0] == pytest.approx(w * 10.0 / 4.0)
    assert nb2.cost == pytest.approx(2.0 * 4.0 * (HUBER_K * 2.5 - 0.5 * HUBER_K**2))


def test_robust_weights_only_for_named_kinds():
    rng = np.random.default_rng(2)
    blocks = make_blocks(rng, outlier=True)
    s = 1.3
    A, r, sig, kinds = dense(blocks)
    e = r / sig
    t = np.abs(e) / s
    robust = kinds == "contour"
    w = np.where(robust, np.minimum(1.0, HUBER_K / t), 1.0)
    assert w[5 + 4] == pytest.approx(HUBER_K * s / abs(e[9]))  # the outlier: k/|t|
    assert np.sum(w < 1) >= 1
    rho = np.where(t <= HUBER_K, 0.5 * t**2, HUBER_K * t - 0.5 * HUBER_K**2)
    nb = normal_block(blocks, U, scale=s, robust_kinds=("contour",))
    PW = np.diag(w / sig**2)
    np.testing.assert_allclose(nb.N, A.T @ PW @ A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nb.b, A.T @ PW @ r, rtol=1e-12, atol=1e-12)
    expect_cost = 2 * s**2 * np.sum(rho[robust]) + np.sum(e[~robust] ** 2)
    assert nb.cost == pytest.approx(expect_cost, rel=1e-12)
    assert nb.wss == pytest.approx(float(np.sum(w * e**2)), rel=1e-12)
    assert nb.n_rows == 14
    # no named kind present: nothing is re-weighted, whatever the residuals
    nb_none = normal_block(blocks, U, scale=s, robust_kinds=("distance",))
    plain = normal_block(blocks, U)
    np.testing.assert_allclose(nb_none.N, plain.N, atol=1e-12)
    np.testing.assert_allclose(nb_none.b, plain.b, atol=1e-12)
    assert nb_none.cost == pytest.approx(plain.cost)


def test_robust_cost_equals_plain_cost_for_inliers():
    """Below the Huber threshold 2s²·ρ(e/s) = e², and the weights are 1."""
    rng = np.random.default_rng(3)
    blocks = make_blocks(rng)
    s = 1.0 + max(float(np.max(np.abs(b.r / b.sigma))) for b in blocks) / HUBER_K
    robust = normal_block(blocks, U, scale=s, robust_kinds=("contour", "point2d", "condition"))
    plain = normal_block(blocks, U)
    np.testing.assert_allclose(robust.N, plain.N, atol=1e-12)
    np.testing.assert_allclose(robust.b, plain.b, atol=1e-12)
    assert robust.cost == pytest.approx(plain.cost, rel=1e-12)


def test_robust_cost_is_continuous_and_convex_in_residual():
    def cost(r):
        blk = RowBlock(
            cols=np.array([0]), J=np.array([[1.0]]), r=np.array([r]), sigma=np.array([1.0]), kind="c"
        )
        return normal_block([blk], 1, scale=1.0, robust_kinds=("c",)).cost

    k = HUBER_K
    assert cost(k - 1e-9) == pytest.approx(cost(k + 1e-9), abs=1e-7)
    rs = np.linspace(-5, 5, 101)
    c = np.array([cost(r) for r in rs])
    assert np.all(np.diff(c, 2) >= -1e-9)
    # slope beyond k is 2k (cost = 2ρ): linear growth
    assert cost(5.0) - cost(4.0) == pytest.approx(2 * k)


def test_group_ss_per_group():
    rng = np.random.default_rng(4)
    blocks = make_blocks(rng)
    extra = RowBlock(
        cols=np.array([1]),
        J=np.ones((3, 1)),
        r=np.array([1.0, 2.0, 3.0]),
        sigma=np.ones(3),
        kind="contour",
        group=np.array([2, 5, 5]),
    )
    other = RowBlock(
        cols=np.array([0]),
        J=np.ones((2, 1)),
        r=np.array([9.0, 9.0]),
        sigma=np.ones(2),
        kind="point2d",
        group=np.array([0, 0]),
    )
    nb = normal_block([*blocks, extra, other], U, scale=1.0, robust_kinds=("contour",))
    r2 = blocks[1].r
    g = blocks[1].group
    assert set(nb.group_ss) == {0, 1, 2, 5}
    assert nb.group_ss[0] == (pytest.approx(float(np.sum(r2[g == 0] ** 2))), 3)
    assert nb.group_ss[1] == (pytest.approx(float(np.sum(r2[g == 1] ** 2))), 3)
    assert nb.group_ss[2] == (pytest.approx(float(r2[g == 2][0] ** 2 + 1.0)), 2)
    assert nb.group_ss[5] == (pytest.approx(13.0), 2)
    nb_p = normal_block([*blocks, extra, other], U, kind_for_groups="point2d")
    assert nb_p.group_ss == {0: (pytest.approx(162.0), 2)}


def test_normal_block_errors():
    blk = RowBlock(cols=np.array([0, 7]), J=np.ones((1, 2)), r=np.ones(1), sigma=np.ones(1), kind="contour")
    with pytest.raises(InputError, match="column 7"):
        normal_block([blk], 6)
    normal_block([blk], 8)
    with pytest.raises(InputError):
        normal_block([blk], 8, scale=0.0)
    with pytest.raises(InputError):
        normal_block([blk], 8, scale=-1.0, robust_kinds=("contour",))


def test_robust_scale_of_gaussian_residuals():
    rng = np.random.default_rng(5)
    sig = rng.uniform(0.2, 3.0, 4000)
    blocks = [
        RowBlock(
            cols=np.array([0]),
            J=np.ones((2000, 1)),
            r=sig[:2000] * rng.standard_normal(2000),
            sigma=sig[:2000],
            kind="contour",
        ),
        RowBlock(
            cols=np.array([0]),
            J=np.ones((2000, 1)),
            r=sig[2000:] * rng.standard_normal(2000),
            sigma=sig[2000:],
            kind="contour",
        ),
        RowBlock(
            cols=np.array([0]), J=np.ones((50, 1)), r=np.full(50, 1e3), sigma=np.ones(50), kind="point2d"
        ),
    ]
    assert robust_scale(blocks, ("contour",)) == pytest.approx(1.0, abs=0.05)
    scaled = [RowBlock(b.cols, b.J, 3.0 * b.r, b.sigma, b.kind) for b in blocks]
    assert robust_scale(scaled, ("contour",)) == pytest.approx(3.0, rel=0.05)
    # a few gross outliers barely move the MAD scale
    blocks[0] = RowBlock(
        blocks[0].cols,
        blocks[0].J,
        np.where(np.arange(2000) < 200, 1e4, blocks[0].r),
        blocks[0].sigma,
        "contour",
    )
    assert robust_scale(blocks, ("contour",)) == pytest.approx(1.0, abs=0.15)
    assert robust_scale(blocks, ("distance",)) == 1.0
    assert robust_scale([], ("contour",)) == 1.0
    zero = RowBlock(cols=np.array([0]), J=np.ones((3, 1)), r=np.zeros(3), sigma=np.ones(3), kind="contour")
    assert robust_scale([zero], ("contour",)) == 1.0


def _groups_problem(seed=0, n=4, m=2, rows=12, groups=4):
    """A linear least-squares problem A x + C L ≈ y whose rows come in groups (cameras)."""
    rng = np.random.default_rng(seed)
    A = [rng.normal(size=(rows, n)) for _ in range(groups)]
    C = [rng.normal(size=(rows, m)) for _ in range(groups)]
    y = [rng.normal(size=rows) for _ in range(groups)]
    return A, C, y


def _block(A, C, y, x, L):
    """NormalBlock over [x, L] at (x, L) with one group per camera, as normal_block builds it."""
    J = [np.hstack([a, c]) for a, c in zip(A, C, strict=True)]
    r = [yy - a @ x - c @ L for yy, a, c in zip(y, A, C, strict=True)]
    groups = {g: (j.T @ j, j.T @ rr) for g, (j, rr) in enumerate(zip(J, r, strict=True))}
    N = sum(v[0] for v in groups.values())
    b = sum(v[1] for v in groups.values())
    return NormalBlock(N, b, 0.0, 0.0, sum(len(rr) for rr in r), {}, groups)


def _without(A, C, y, g):
    keep = [k for k in range(len(A)) if k != g]
    Ak, Ck = np.vstack([A[k] for k in keep]), np.vstack([C[k] for k in keep])
    return Ak, Ck, np.concatenate([y[k] for k in keep])


def test_leave_one_group_out_is_the_exact_solution_without_the_group_for_a_linear_problem():
    from gaitfit.estimation.normal import leave_one_group_out

    A, C, y = _groups_problem()
    L = np.array([0.3, -0.2])  # held parameters (segment lengths)
    Aall, Call, yall = np.vstack(A), np.vstack(C), np.concatenate(y)
    x_hat = np.linalg.lstsq(Aall, yall - Call @ L, rcond=None)[0]
    nb = _block(A, C, y, x_hat, L)
    shifts = {g: np.array([0.01 * g, -0.02]) for g in range(4)}  # what the lengths do without g
    steps = leave_one_group_out(nb, 4, shifts)
    assert sorted(steps) == [0, 1, 2, 3]
    for g, dx in steps.items():
        Ak, Ck, yk = _without(A, C, y, g)
        x_g = np.linalg.lstsq(Ak, yk - Ck @ (L + shifts[g]), rcond=None)[0]
        np.testing.assert_allclose(x_hat + dx, x_g, atol=1e-10)
    # without shifts: the held parameters stay where they are
    for g, dx in leave_one_group_out(nb, 4).items():
        Ak, Ck, yk = _without(A, C, y, g)
        np.testing.assert_allclose(x_hat + dx, np.linalg.lstsq(Ak, yk - Ck @ L, rcond=None)[0], atol=1e-10)


def test_a_group_without_which_the_unknowns_are_not_determined_is_left_out():
    from gaitfit.estimation.normal import leave_one_group_out

    A, C, y = _groups_problem(n=3, m=0, rows=5, groups=3)
    A[0][:, 2] = 5.0 + np.arange(5)  # only group 0 sees the third unknown
    A[1][:, 2] = 0.0
    A[2][:, 2] = 0.0
    C = [np.zeros((5, 0))] * 3
    nb = _block(A, C, y, np.zeros(3), np.zeros(0))
    assert sorted(leave_one_group_out(nb, 3)) == [1, 2]


def test_a_group_that_alone_determines_an_unknown_well_is_left_out():
    from gaitfit.estimation.normal import leave_one_group_out

    A, C, y = _groups_problem(n=3, m=0, rows=6, groups=3, seed=2)
    A[0][:, 2] *= 50.0  # group 0 sees the third unknown 50 times better than the others
    C = [np.zeros((6, 0))] * 3
    nb = _block(A, C, y, np.zeros(3), np.zeros(0))
    assert 0 not in leave_one_group_out(nb, 3)
    assert 0 in leave_one_group_out(nb, 3, max_sd_growth=1e6)


def test_groups_sorted_or_not_give_the_same_shares():
    """Rows of a camera in one run (slices) or scattered (masks): the same N, b and group shares."""
    rng = np.random.default_rng(8)
    group = np.repeat([0, 1, 3], [6, 4, 5])
    blk = RowBlock(np.arange(1, 5), rng.normal(size=(15, 4)), rng.normal(size=15), np.ones(15), "contour",
                   group)  # fmt: skip
    order = rng.permutation(15)
    mixed = RowBlock(blk.cols, blk.J[order], blk.r[order], blk.sigma, "contour", group[order])
    a, b = (normal_block([x], U, scale=0.8, robust_kinds=("contour",)) for x in (blk, mixed))
    np.testing.assert_allclose(a.N, b.N, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.b, b.b, rtol=1e-12, atol=1e-12)
    assert a.groups.keys() == b.groups.keys() == {0, 1, 3}
    for g in a.groups:
        np.testing.assert_allclose(a.groups[g][0], b.groups[g][0], rtol=1e-12, atol=1e-12)
        assert a.group_ss[g][1] == b.group_ss[g][1] == int((group == g).sum())
    np.testing.assert_allclose(sum(v[0] for v in a.groups.values()), a.N, rtol=1e-12, atol=1e-12)


def test_column_run_of_a_block():
    def block(cols):
        return RowBlock(np.array(cols, dtype=int), np.ones((1, len(cols))), np.ones(1), np.ones(1), "k")

    assert block([2, 3, 4]).col_run == slice(2, 5)
    assert block([7]).col_run == slice(7, 8)
    assert block([2, 4, 3]).col_run is None and block([0, 2]).col_run is None and block([]).col_run is None


def test_group_shares_are_general_products_bit_for_bit():
    """Each camera's share is Aᵀ·A as the general product (gemm), as before the slices: numpy's
    symmetric product (syrk), which it picks for Aᵀ·A of one array, rounds differently."""
    rng = np.random.default_rng(11)
    m, k = 600, 12
    group = np.repeat([0, 1], 300)  # at 300 rows the two products differ here (OpenBLAS's kernels)
    blk = RowBlock(np.arange(k), rng.normal(size=(m, k)) * 50, rng.normal(size=m), rng.uniform(0.5, 2, m),
                   "contour", group)  # fmt: skip
    nb = normal_block([blk], k)
    Aw = blk.J * (np.sqrt(np.ones(m)) / blk.sigma)[:, None]
    for g in range(2):
        Ag = Aw[group == g]
        assert nb.groups[g][0].tobytes() == (Ag.T @ Ag.copy()).tobytes()
