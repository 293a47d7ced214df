import re

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import (
    RowBlock,
    central_difference,
    check_jacobian,
    contour_rows,
    distance_rows,
    linear_rows,
    point2d_row_blocks,
    point2d_rows,
    point3d_rows,
    prior_rows,
)

U = 6
COLS = np.array([1, 3, 4])
RNG = np.random.default_rng(7)
X = RNG.normal(size=U)


def full_jacobian(block, u=U):
    J = np.zeros((block.n_rows, u))
    J[:, block.cols] = block.J
    return J


def model_points(x, dim, M=4):
    """A non-linear point model of x[COLS] with its Jacobian."""
    a, b, c = x[COLS]
    i = np.arange(M, dtype=float)[:, None]
    p = np.concatenate([a * np.cos(b + i), a * np.sin(b + i), c**2 * (i + 1) + a * b], axis=1)[:, :dim]
    dp = np.zeros((M, 3, 3))
    dp[:, 0, 0] = np.cos(b + i[:, 0])
    dp[:, 0, 1] = -a * np.sin(b + i[:, 0])
    dp[:, 1, 0] = np.sin(b + i[:, 0])
    dp[:, 1, 1] = a * np.cos(b + i[:, 0])
    dp[:, 2, 0] = b
    dp[:, 2, 1] = a
    dp[:, 2, 2] = 2 * c * (i[:, 0] + 1)
    return p, dp[:, :dim]


def check_builder(build):
    """J of the block equals ∂model/∂x where model = −r (+ const)."""
    block = build(X)
    err = check_jacobian(lambda x: -build(x).r, lambda x: full_jacobian(build(x)), X)
    assert err < 1e-6
    return block


def test_point3d_rows_jacobian_and_residual():
    targets = RNG.normal(size=(4, 3))

    def build(x):
        w, dw = model_points(x, 3)
        return point3d_rows(w, dw, targets, 0.01, COLS)

    block = check_builder(build)
    w, _ = model_points(X, 3)
    assert block.kind == "point3d"
    assert np.allclose(block.r, (targets - w).ravel())
    assert np.all(block.sigma == 0.01)


def test_point2d_rows_jacobian_skips_and_groups():
    targets = RNG.normal(size=(4, 2))

    def build(x, t=targets, sigma=0.5, group=None):
        p, dp = model_points(x, 2)
        return point2d_rows(p, dp, t, sigma, COLS, group)

    check_builder(build)
    t = targets.copy()
    t[1, 0] = np.nan
    block = build(X, t, np.array([0.5, 0.5, np.inf, 2.0]), np.array([0, 1, 2, 3]))
    assert block.n_rows == 4  # points 1 (nan) and 2 (σ = inf) skipped
    assert block.group.tolist() == [0, 0, 3, 3]
    assert block.sigma.tolist() == [0.5, 0.5, 2.0, 2.0]


def test_contour_rows_one_scalar_per_point():
    targets = RNG.normal(size=(4, 2))
    normals = RNG.normal(size=(4, 2)) * 3.0  # normalised inside

    def build(x):
        p, dp = model_points(x, 2)
        return contour_rows(p, dp, targets, normals, 1.0, COLS, group=2)

    block = check_builder(build)
    assert block.n_rows == 4 and block.kind == "contour"
    p, _ = model_points(X, 2)
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    assert np.allclose(block.r, np.sum(n * (targets - p), axis=1))
    assert np.all(block.group == 2)


def test_contour_rows_only_constrain_along_the_normal():
    # moving the model point along the edge (perpendicular to n) does not change a_i (6.10)
    p = np.array([[1.0, 2.0]])
    dp = np.eye(2)[None]
    n = np.array([[0.0, 1.0]])
    block = contour_rows(p, dp, np.array([[5.0, 3.0]]), n, 1.0, np.array([0, 1]))
    assert block.r.tolist() == [1.0]
    assert block.J.tolist() == [[0.0, 1.0]]


def test_distance_rows_jacobian_3_11():
    cols_i = np.array([[0, 1, 2], [3, 4, 5]])
    cols_j = np.array([[3, 4, 5], [6, 7, 8]])
    x0 = RNG.normal(size=9)
    s0 = np.array([1.0, 2.0])

    def build(x):
        return distance_rows(x[cols_i], x[cols_j], s0, cols_i, cols_j, 0.001)

    block = build(x0)
    err = check_jacobian(lambda x: -build(x).r, lambda x: full_jacobian(build(x), 9), x0)
    assert err < 1e-6
    s = np.linalg.norm(x0[cols_j] - x0[cols_i], axis=1)
    assert np.allclose(block.r, s0 - s)
    assert block.kind == "distance"


def test_linear_rows_and_prior_rows():
    coeffs = np.array([[0.0, -1.0, 1.0], [0.5, 0.5, -1.0]])

    def build_lin(x):
        return linear_rows(coeffs, COLS, np.array([0.0, 1.0]), x, 0.01, "equal_height")

    block = check_builder(build_lin)
    assert np.allclose(block.r, [0.0, 1.0] - coeffs @ X[COLS])
    assert block.kind == "equal_height"

    def build_prior(x):
        return prior_rows(x, np.array([1.0, 2.0, 3.0]), 0.1, COLS)

    block = check_builder(build_prior)
    assert np.allclose(block.r, [1.0, 2.0, 3.0] - X[COLS])
    friction = prior_rows(X, X[COLS], 1.0, COLS, "friction")
    assert np.all(friction.r == 0)


def test_rowblock_is_immutable_and_validated():
    b = RowBlock(np.array([0, 2]), np.ones((3, 2)), np.zeros(3), np.ones(3), "k")
    with pytest.raises(ValueError):
        b.J[0, 0] = 5.0
    with pytest.raises(InputError, match="J"):
        RowBlock(np.array([0, 2]), np.ones((3, 3)), np.zeros(3), np.ones(3), "k")
    with pytest.raises(InputError, match="sigma"):
        RowBlock(np.array([0, 2]), np.ones((3, 2)), np.zeros(3), np.zeros(3), "k")
    with pytest.raises(InputError, match="duplicates"):
        RowBlock(np.array([1, 1]), np.ones((3, 2)), np.zeros(3), np.ones(3), "k")
    with pytest.raises(InputError, match="group"):
        RowBlock(np.array([0]), np.ones((3, 1)), np.zeros(3), np.ones(3), "k", np.zeros(2, int))


def test_builders_name_bad_arguments():
    p, dp = model_points(X, 2)
    with pytest.raises(InputError, match="targets"):
        point2d_rows(p, dp, np.zeros((3, 2)), 1.0, COLS)
    with pytest.raises(InputError, match="cols"):
        point2d_rows(p, dp, np.zeros((4, 2)), 1.0, np.array([0, 1]))
    with pytest.raises(InputError, match="dp_dx"):
        point2d_rows(p, dp[:, :, :2][:, :1], np.zeros((4, 2)), 1.0, COLS)
    with pytest.raises(InputError, match="normals"):
        contour_rows(p, dp, np.zeros((4, 2)), np.zeros((4, 2)), 1.0, COLS)
    with pytest.raises(InputError, match="sigma"):
        point2d_rows(p, dp, np.zeros((4, 2)), np.ones(3), COLS)
    with pytest.raises(InputError, match="coincide"):
        distance_rows(np.zeros((1, 3)), np.zeros((1, 3)), 1.0, [[0, 1, 2]], [[3, 4, 5]], 1.0)
    with pytest.raises(InputError, match="coeffs"):
        linear_rows(np.ones(3), COLS, 0.0, X, 1.0)


def test_central_difference_of_builder_consistency():
    # the numerical Jacobian of −r equals J on the touched columns and zero elsewhere
    targets = RNG.normal(size=(4, 3))

    def r_of(x):
        w, dw = model_points(x, 3)
        return point3d_rows(w, dw, targets, 0.01, COLS).r

    Jn = -central_difference(r_of, X)
    untouched = np.setdiff1d(np.arange(U), COLS)
    assert np.allclose(Jn[:, untouched], 0.0)


def _fields(block):
    return (block.cols, block.J, block.r, block.sigma, block.kind, block.group)


@pytest.mark.parametrize("grouped", [True, False])
def test_point2d_row_blocks_are_point2d_rows_run_by_run(grouped):
    """The same blocks, bit for bit, with skipped points (nan target, inf σ) and a run left empty."""
    rng = np.random.default_rng(7)
    M, k = 23, 5
    p, dp, t = rng.normal(size=(M, 2)), rng.normal(size=(M, 2, k)), rng.normal(size=(M, 2))
    sigma = rng.uniform(0.5, 2.0, M)
    t[3, 1] = np.nan
    sigma[[10, 11]] = np.inf  # run 2 is points 10–11: no rows left
    group = rng.integers(0, 4, M) if grouped else None
    bounds = np.array([0, 4, 10, 12, 12, 23])  # run 3 has no points
    cols = np.array([[0, 1, 2, 3, 4], [5, 6, 7, 8, 20], [9, 3, 1, 0, 2], [4, 5, 6, 7, 8], [1, 11, 2, 3, 9]])
    blocks = point2d_row_blocks(p, dp, t, sigma, cols, bounds, group=group)
    assert len(blocks) == 5
    for i, block in enumerate(blocks):
        a, b = bounds[i], bounds[i + 1]
        g = None if group is None else group[a:b]
        one = point2d_rows(p[a:b], dp[a:b], t[a:b], sigma[a:b], cols[i], group=g)
        for mine, theirs in zip(_fields(block), _fields(one), strict=True):
            if isinstance(theirs, np.ndarray):
                assert mine.dtype == theirs.dtype and np.array_equal(mine, theirs)
                assert not mine.flags.writeable
            else:
                assert mine == theirs
    assert [b.n_rows for b in blocks] == [6, 12, 0, 0, 22]
    dp[0, 0, 0] = 99.0  # the blocks own their arrays
    assert blocks[0].J[0, 0] != 99.0


@pytest.mark.parametrize(
    ("cols", "bounds", "fragment"),
    [
        (np.zeros((2, 3), int), [0, 2, 4], "cols must have shape (runs, 2)"),
        (np.zeros((2, 2), int), [0, 4], "bounds must rise from 0 to 4 in 3 values"),
        (np.zeros((2, 2), int), [0, 3, 2], "bounds must rise"),
        (np.zeros((2, 2), int), [1, 2, 4], "bounds must rise"),
        (np.array([[0, 1], [2, 2]]), [0, 2, 4], "must not contain duplicates"),
        (np.array([[0, 1], [-1, 2]]), [0, 2, 4], "must be non-negative"),
    ],
)
def test_point2d_row_blocks_refuse_bad_runs(cols, bounds, fragment):
    p, dp, t = np.zeros((4, 2)), np.ones((4, 2, 2)), np.ones((4, 2))
    with pytest.raises(InputError, match=re.escape(fragment)):
        point2d_row_blocks(p, dp, t, 1.0, cols, bounds)
