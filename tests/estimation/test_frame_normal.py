"""The frame path of ``adjust(..., frames=(F, L))``: arrowhead normal equations against dense and sparse."""

import re

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import RowBlock, adjust, linear_rows, prior_rows
from gaitfit.estimation.arrow import ArrowSystem
from gaitfit.estimation.design import assemble

# --------------------------------------------------------------------------------------------
# problems


def wave_problem(rng, F=6, L=3, m=8, sigma=0.01, prior_sigma=0.5, outliers=0, defect=None):
    """F frames of (a, b, c), common (p0, p1): y = a·sin(p0·s + b) + c·exp(−p1·s), priors on p.

    Odd frames list their columns globals first and locals reversed (a block's columns in any order).
    ``defect``: "untouched" — frame 2's c enters no row; "local_sum" — frame 3's b and c enter only
    as b + c; "global_sum" — a third global p2 enters only as p0 + p2 (no prior on either).
    """
    assert L == 3
    g = 3 if defect == "global_sum" else 2
    nl = F * L
    s = np.linspace(0.0, 2.0, m)
    truth_l = np.c_[rng.uniform(1.0, 2.0, F), rng.uniform(-0.5, 0.5, F), rng.uniform(0.5, 1.5, F)]
    truth_g = np.array([1.3, 0.8, 0.0][:g])

    def terms(x, t):
        a, b, c = x[t * L : (t + 1) * L]
        p = x[nl:]
        freq = p[0] + (p[2] if g == 3 else 0.0)
        summed = defect == "local_sum" and t == 3
        shift = b + c if summed else b
        if (defect == "untouched" and t == 2) or summed:
            c = truth_l[t, 2]  # the decay's amplitude is no unknown of this frame
        ph, e = freq * s + shift, np.exp(-p[1] * s)
        f = a * np.sin(ph) + c * e
        dc = a * np.cos(ph) if summed else e
        J = np.c_[np.sin(ph), a * np.cos(ph), dc, a * s * np.cos(ph), -c * s * e]
        if g == 3:
            J = np.c_[J, a * s * np.cos(ph)]
        cols = np.r_[t * L : (t + 1) * L, nl : nl + g]
        if defect == "untouched" and t == 2:
            J, cols = np.delete(J, 2, axis=1), np.delete(cols, 2)
        return f, J, cols

    x_true = np.r_[truth_l.ravel(), truth_g]
    y = np.array([terms(x_true, t)[0] for t in range(F)]) + rng.normal(0.0, sigma, (F, m))
    for k in range(outliers):
        y[(2 * k + 1) % F, (3 * k) % m] += 30.0 * sigma

    def evaluate(x):
        blocks = []
        for t in range(F):
            f, J, cols = terms(x, t)
            if t % 2:  # globals first, locals reversed
                nloc = int(np.count_nonzero(cols < nl))
                order = np.r_[nloc : cols.size, nloc - 1 : -1 : -1]
                J, cols = J[:, order], cols[order]
            blocks.append(RowBlock(cols, J, y[t] - f, np.full(m, sigma), "point", np.full(m, t)))
        if defect != "global_sum":
            blocks.append(prior_rows(x, [1.2, 0.9], prior_sigma, [nl, nl + 1], "length"))
        else:
            blocks.append(prior_rows(x, [0.9], prior_sigma, [nl + 1], "length"))
        return blocks

    x0 = x_true + 0.05
    names = [f"x{t}_{k}" for t in range(F) for k in "abc"] + [f"p{k}" for k in range(g)]
    return evaluate, x0, names, (F, L)


def three_paths(evaluate, x0, names, frames, **kw):
    return (
        adjust(evaluate, x0, names, frames=frames, **kw),
        adjust(evaluate, x0, names, sparse=False, **kw),
        adjust(evaluate, x0, names, sparse=True, **kw),
    )


def scaled_normal_matrix(evaluate, x, u):
    """N_s = S⁻¹AᵀPAS⁻¹ at x, formed densely (σ0 = 1, no robust weights)."""
    system = assemble(evaluate(x), u, False)
    Aw = system.A / system.sigma[:, None]
    N = Aw.T @ Aw
    s = np.sqrt(np.diag(N))
    return N / np.outer(s, s)


# --------------------------------------------------------------------------------------------
# the frame path equals the dense and the sparse path


def clip_p0(x, dx):
    """An update guard as the trial fit's: p0 (index 18) kept ≤ 1.305 (x0 starts above it)."""
    xn = x + dx
    xn[18] = min(xn[18], 1.305)
    return xn


@pytest.mark.parametrize(("robust", "update"), [(None, None), ("huber", None), ("huber", clip_p0)])
def test_frame_path_equals_dense_and_sparse_paths(robust, update):
    evaluate, x0, names, frames = wave_problem(np.random.default_rng(1), outliers=2 if robust else 0)
    u, nl = len(names), frames[0] * frames[1]
    kw = dict(robust=robust, robust_kinds=("point",)) if robust else {}
    kw["update"] = update
    fr, de, sp = three_paths(evaluate, x0, names, frames, **kw)
    assert fr.status == de.status == sp.status == "converged", (fr.message, de.message, sp.message)
    assert fr.iterations == de.iterations == sp.iterations
    assert fr.rank == de.rank == sp.rank == u and fr.rank_defect == 0 and fr.undetermined == ()
    assert fr.redundancy == de.redundancy == sp.redundancy == 6 * 8 + 2 - u
    for ref in (de, sp):
        np.testing.assert_allclose(fr.x, ref.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(fr.sd, ref.sd, rtol=1e-9)
        assert fr.sigma0 == pytest.approx(ref.sigma0, rel=1e-9)
        assert fr.cost == pytest.approx(ref.cost, rel=1e-9)
        np.testing.assert_allclose(fr.robust_weights, ref.robust_weights, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(fr.residuals, ref.residuals, rtol=1e-9, atol=1e-12)
    # default covariance_cols on the frame path: the common unknowns
    assert fr.covariance_cols == tuple(range(nl, u))
    glob = np.ix_(range(nl, u), range(nl, u))
    np.testing.assert_allclose(fr.cofactor, de.cofactor[glob], rtol=1e-9)
    np.testing.assert_allclose(fr.covariance, de.covariance[glob], rtol=1e-9)
    np.testing.assert_allclose(fr.covariance, sp.covariance[glob], rtol=1e-9)
    if update is not None:
        assert fr.x[18] <= 1.305
    if robust:
        assert np.count_nonzero(fr.robust_weights < 1.0) >= 2  # the outliers were down-weighted


def test_frame_path_without_common_unknowns_equals_dense_path():
    """F·L = u: no global unknowns (g = 0) — the Schur complement is empty."""
    rng = np.random.default_rng(2)
    F, L, m = 5, 2, 6
    s = np.linspace(0.0, 1.0, m)
    truth = np.c_[rng.uniform(1.0, 2.0, F), rng.uniform(0.5, 1.0, F)]
    y = truth[:, :1] * np.exp(-(truth[:, 1:] ** 2) * s) + rng.normal(0.0, 0.01, (F, m))

    def evaluate(x):
        out = []
        for t in range(F):
            a, b = x[t * L : (t + 1) * L]
            e = np.exp(-b * b * s)
            out.append(
                RowBlock(
                    np.arange(t * L, (t + 1) * L),
                    np.c_[e, -2 * a * b * s * e],
                    y[t] - a * e,
                    np.full(m, 0.01),
                    "p",
                )
            )
        return out

    names = [f"v{i}" for i in range(F * L)]
    x0 = truth.ravel() + 0.05
    fr = adjust(evaluate, x0, names, frames=(F, L))
    de = adjust(evaluate, x0, names, sparse=False)
    assert fr.status == de.status == "converged" and fr.iterations == de.iterations
    np.testing.assert_allclose(fr.x, de.x, rtol=1e-9)
    np.testing.assert_allclose(fr.sd, de.sd, rtol=1e-9)
    assert fr.covariance_cols == () and fr.covariance.shape == (0, 0)
    cols = [0, 7, 3]
    part = adjust(evaluate, x0, names, frames=(F, L), covariance_cols=cols)
    np.testing.assert_allclose(part.cofactor, de.cofactor[np.ix_(cols, cols)], rtol=1e-9)


@pytest.mark.parametrize("cols", [[2, 4], [19, 0, 7, 18], [17, 3]], ids=["local", "mixed", "two_frames"])
def test_covariance_of_local_and_mixed_columns_equals_dense_block(cols):
    evaluate, x0, names, frames = wave_problem(np.random.default_rng(3))
    fr = adjust(evaluate, x0, names, frames=frames, covariance_cols=cols)
    de = adjust(evaluate, x0, names, sparse=False)
    assert fr.covariance_cols == tuple(cols)
    block = np.ix_(cols, cols)
    np.testing.assert_allclose(
        fr.cofactor, de.cofactor[block], rtol=1e-9, atol=1e-12 * np.abs(de.cofactor).max()
    )
    np.testing.assert_allclose(fr.covariance, de.covariance[block], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(np.sqrt(np.diag(fr.covariance)), fr.sd[cols], rtol=1e-12)


# --------------------------------------------------------------------------------------------
# condition: the 1-norm estimate against the exact 1-norm condition of N_s


@pytest.mark.parametrize("prior_sigma", [0.5, 1e-5], ids=["globals_dominate", "locals_dominate"])
def test_condition_is_the_one_norm_condition_of_the_scaled_normal_matrix(prior_sigma):
    """onenormest bounds ‖N_s⁻¹‖₁ from below and finds it here (to 1e-13); ‖N_s‖₁ is exact.

    Within 10 %: a ‖N_s‖₁ without B (≈ 2.6× too small when a global column dominates) or without
    the upper band of D (≈ 1.24× when a frame's last column dominates) falls outside.
    """
    evaluate, x0, names, frames = wave_problem(np.random.default_rng(1), prior_sigma=prior_sigma)
    res = adjust(evaluate, x0, names, frames=frames)
    assert res.success, res.message
    Ns = scaled_normal_matrix(evaluate, res.x, len(names))
    exact = np.linalg.norm(Ns, 1) * np.linalg.norm(np.linalg.inv(Ns), 1)
    assert np.isfinite(res.condition) and res.condition >= 1.0
    assert exact / 1.1 <= res.condition <= exact * (1.0 + 1e-8), (res.condition, exact)
    # the test's own premise: both kinds of column dominate ‖N_s‖₁ in one of the two cases
    nl = frames[0] * frames[1]
    sums = np.abs(Ns).sum(axis=0)
    top_is_global = sums.argmax() >= nl
    assert top_is_global == (prior_sigma == 0.5)


# --------------------------------------------------------------------------------------------
# rank defects, as on the dense path


@pytest.mark.parametrize(
    ("defect", "undetermined", "cols"),
    [
        ("untouched", ("x2_c",), [6, 7, 8, 3, 18]),
        ("local_sum", ("x3_b", "x3_c"), [9, 10, 11, 0, 19]),
        ("global_sum", ("p0", "p2"), [18, 20, 2, 13]),
    ],
)
def test_rank_defect_is_reported_as_on_the_dense_path(defect, undetermined, cols):
    evaluate, x0, names, frames = wave_problem(np.random.default_rng(4), defect=defect)
    u = len(names)
    fr, de, sp = three_paths(evaluate, x0, names, frames)
    for r in (fr, de, sp):
        assert r.status == "rank_defect", r.message
        assert r.undetermined == undetermined
        assert r.rank_defect == 1 and r.rank == u - 1
        assert "rank defect 1" in r.message
    assert fr.redundancy == de.redundancy
    assert fr.sigma0 == pytest.approx(de.sigma0, rel=1e-9)
    assert fr.condition == np.inf
    bad = np.array([n in undetermined for n in names])
    assert np.all(np.isnan(fr.sd[bad]))
    assert np.all(np.isfinite(fr.sd[~bad]))
    # the determined unknowns and their σ̂ as on the dense path (regularised by 0.01·rank_tol: 1e-8)
    np.testing.assert_allclose(fr.x[~bad], de.x[~bad], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fr.sd[~bad], de.sd[~bad], rtol=1e-8)
    # the requested block, undetermined columns included, is the pseudo-inverse's (the null space
    # projected out) as on the dense path
    part = adjust(evaluate, x0, names, frames=frames, covariance_cols=cols)
    want = de.cofactor[np.ix_(cols, cols)]
    np.testing.assert_allclose(part.cofactor, want, rtol=0.0, atol=1e-8 * np.abs(want).max())
    if defect == "global_sum":
        # the sum is determined; the covariance of the globals is the pseudo-inverse block
        assert fr.x[18] + fr.x[20] == pytest.approx(de.x[18] + de.x[20], rel=1e-10)
        glob = np.ix_(range(18, 21), range(18, 21))
        np.testing.assert_allclose(fr.covariance, de.covariance[glob], rtol=1e-8)


@pytest.mark.parametrize(
    ("defect", "kw"),
    [
        ("untouched", {"damping": None}),
        ("local_sum", {"damping": None}),
        ("global_sum", {"damping": None}),
        ("local_sum", {"rank_tol": 1e-14}),
        ("global_sum", {"rank_tol": 1e-15}),
        ("untouched", {"rank_tol": 1e-15}),
    ],
)
def test_a_rank_defect_with_plain_steps_or_a_tiny_rank_tol_is_reported_as_on_the_dense_path(defect, kw):
    """Plain Gauss–Newton steps of a singular system are regularised (not "diverged"), and a
    regularisation below rounding grows until the factors exist (no LinAlgError)."""
    evaluate, x0, names, frames = wave_problem(np.random.default_rng(4), defect=defect)
    fr, de, sp = three_paths(evaluate, x0, names, frames, **kw)
    for r in (fr, sp):
        assert r.status == de.status == "rank_defect", r.message
        assert r.undetermined == de.undetermined
        assert r.rank_defect == de.rank_defect == 1
    bad = np.array([n in de.undetermined for n in names])
    np.testing.assert_allclose(fr.x[~bad], de.x[~bad], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(fr.sd[~bad], de.sd[~bad], rtol=1e-6)


def test_a_mixed_null_direction_of_a_frame_and_a_common_unknown_is_found():
    """a_t + p enter only as their sum in every frame: the null vector spans every frame's a_t and
    the common p (the Schur complement shows it; its frames' part is −D⁻¹Bᵀ of it)."""
    F, L, m = 3, 2, 5
    s = np.linspace(0.0, 1.0, m)
    rng = np.random.default_rng(7)
    y = [1.0 + (t + 1) * s + rng.normal(0.0, 0.01, m) for t in range(F)]

    def evaluate(x):
        rows = [
            linear_rows(np.c_[np.ones(m), s, np.ones(m)], [t * L, t * L + 1, F * L], y[t], x, 0.01, "y")
            for t in range(F)
        ]
        return rows

    names = [f"x{i}" for i in range(F * L + 1)]
    fr, de, sp = three_paths(evaluate, np.zeros(F * L + 1), names, (F, L))
    for r in (fr, de, sp):
        assert r.status == "rank_defect", r.message
        assert r.rank_defect == 1
    assert fr.undetermined == de.undetermined == sp.undetermined
    ok = ~np.array([n in de.undetermined for n in names])
    np.testing.assert_allclose(fr.sd[ok], de.sd[ok], rtol=1e-6)


def test_a_nearly_rank_deficient_frame_is_reported_as_on_the_dense_and_sparse_paths():
    """Frame 1's two unknowns nearly collinear: no pivot falls below rank_tol, but the condition
    (≈ 5e10 > 1/rank_tol) sends the frame path to the null-space search of the sparse path."""
    rng = np.random.default_rng(0)
    F, L, m = 4, 2, 6
    s = np.linspace(0.0, 1.0, m)
    J = [np.c_[np.ones(m), s, s**2, np.cos(3 * s * (1 + t / 4))] for t in range(F)]
    J[1][:, 1] = J[1][:, 0] + 3e-5 * rng.normal(size=m)
    y = [j @ np.ones(4) + rng.normal(0.0, 0.05, m) for j in J]

    def evaluate(x):
        rows = [linear_rows(J[t], np.r_[t * L : (t + 1) * L, 8, 9], y[t], x, 0.05, "y") for t in range(F)]
        return [*rows, prior_rows(x, [1.0, 1.0], 0.1, [8, 9])]

    names = [f"x{i}" for i in range(10)]
    fr, de, sp = three_paths(evaluate, np.zeros(10), names, (F, L))
    for r in (fr, de, sp):
        assert r.status == "rank_defect", r.message
        assert r.undetermined == ("x2", "x3")
        assert r.rank == 9
    assert fr.condition > 1e10  # the estimate, not inf: the factorisation met no defect
    ok = ~np.isin(np.arange(10), [2, 3])
    assert np.all(np.isnan(fr.sd[~ok]))
    np.testing.assert_allclose(fr.sd[ok], de.sd[ok], rtol=1e-6)
    np.testing.assert_allclose(fr.sd[ok], sp.sd[ok], rtol=1e-6)


# --------------------------------------------------------------------------------------------
# bad input


def test_a_block_touching_two_frames_is_an_input_error():
    F, L = 3, 2

    def evaluate(x):
        rows = [linear_rows(np.eye(2), [2 * t, 2 * t + 1], [1.0, 2.0], x, 0.1, "own") for t in range(F)]
        return [*rows, linear_rows(np.array([[1.0, -1.0, 1.0]]), [1, 2, 6], 0.0, x, 0.1, "bridge")]

    names = [f"v{i}" for i in range(7)]
    with pytest.raises(
        InputError,
        match=re.escape("a 'bridge' block touches the unknowns of two frames (frames of 2 unknowns)"),
    ):
        adjust(evaluate, np.zeros(7), names, frames=(F, L))
    # the same rows are fine on the dense path and for frames they do not straddle (one of 6)
    dense = adjust(evaluate, np.zeros(7), names, sparse=False)
    one = adjust(evaluate, np.zeros(7), names, frames=(1, 6))
    assert dense.success and one.success
    np.testing.assert_allclose(one.x, dense.x, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="two frames"):
        assemble(evaluate(np.zeros(7)), 7, False, (F, L))


@pytest.mark.parametrize(
    ("frames", "message"),
    [
        ((6,), "frames must be a pair of int (F, L), got (6,)"),
        ((6, 3, 1), "frames must be a pair of int (F, L), got (6, 3, 1)"),
        ((6.0, 3), "frames must be a pair of int (F, L), got (6.0, 3)"),
        ((True, 3), "frames must be a pair of int (F, L), got (True, 3)"),
        ((6, False), "frames must be a pair of int (F, L), got (6, False)"),
        ("63", "frames must be a pair of int (F, L), got '63'"),
        (6, "frames must be a pair of int (F, L), got 6"),
        ((0, 3), "frames must be (F, L) with F, L ≥ 1 and F·L ≤ 20 parameters, got (0, 3)"),
        ((6, 0), "frames must be (F, L) with F, L ≥ 1 and F·L ≤ 20 parameters, got (6, 0)"),
        ((-1, 3), "frames must be (F, L) with F, L ≥ 1 and F·L ≤ 20 parameters, got (-1, 3)"),
        ((7, 3), "frames must be (F, L) with F, L ≥ 1 and F·L ≤ 20 parameters, got (7, 3)"),
    ],
)
def test_bad_frames_are_an_input_error_with_the_exact_message(frames, message):
    evaluate, x0, names, _ = wave_problem(np.random.default_rng(5))
    with pytest.raises(InputError, match=f"^{re.escape(message)}$"):
        adjust(evaluate, x0, names, frames=frames)


def test_frames_as_a_list_or_numpy_ints_are_accepted():
    evaluate, x0, names, _ = wave_problem(np.random.default_rng(5))
    ref = adjust(evaluate, x0, names, frames=(6, 3))
    for frames in ([6, 3], (np.int64(6), np.int32(3))):
        res = adjust(evaluate, x0, names, frames=frames)
        np.testing.assert_array_equal(res.x, ref.x)


# --------------------------------------------------------------------------------------------
# ArrowSystem: solve_scaled of the covariance, solve without global unknowns


def frame_system(g, F, L, rng, m=6):
    """An ArrowSystem of lower bandwidth L − 1 from random per-frame rows, and its dense N and n."""
    Jl = rng.normal(size=(F, m, L))
    Jg = rng.normal(size=(F, m, g))
    s = 10.0 ** rng.uniform(-2.0, 2.0, F * L + g)  # very different units
    Jl /= s[: F * L].reshape(F, 1, L)
    Jg /= s[F * L :]
    r = rng.normal(size=(F, m))
    sys_ = ArrowSystem.zeros(g, F, L, np.zeros(F * L, bool), bandwidth=L - 1)
    JgT, JlT = Jg.transpose(0, 2, 1), Jl.transpose(0, 2, 1)
    sys_.add_frame_blocks(
        (JgT @ Jg).sum(axis=0),
        JgT @ Jl,
        JlT @ Jl,
        (JgT @ r[..., None]).sum(axis=0)[:, 0],
        (JlT @ r[..., None])[..., 0],
    )
    A = np.zeros((F * m, g + F * L))  # dense, ordered [global | frames]
    for t in range(F):
        A[t * m : (t + 1) * m, :g] = Jg[t]
        A[t * m : (t + 1) * m, g + t * L : g + (t + 1) * L] = Jl[t]
    return sys_, A.T @ A, A.T @ r.ravel()


def dense_scaled(sys_, mu):
    As, Bs, Dbs, sg, sl = sys_.scaled(mu)
    n = sl.size
    D = np.zeros((n, n))
    for k in range(Dbs.shape[0]):
        i = np.arange(n - k)
        D[i + k, i] = D[i, i + k] = Dbs[k, : n - k]
    return np.block([[As, Bs], [Bs.T, D]]), np.concatenate([sg, sl])


@pytest.mark.parametrize(("g", "F", "L"), [(2, 5, 3), (3, 4, 1), (1, 6, 2)])
def test_solve_scaled_equals_the_dense_solve_for_vector_and_matrix(g, F, L):
    rng = np.random.default_rng(40 + g + F + L)
    sys_, N, _ = frame_system(g, F, L, rng)
    Ns, s = dense_scaled(sys_, 0.0)
    np.testing.assert_allclose(Ns, N / np.outer(s, s), rtol=1e-12, atol=1e-14)  # the reconstruction
    cov = sys_.covariance(1e-10, F)
    assert cov.rank == g + F * L and cov.null_g.shape == (g, 0) and not cov.small_local.any()
    for r in (rng.normal(size=g + F * L), rng.normal(size=(g + F * L, 4))):
        yg, yl = cov.solve_scaled(r[:g], r[g:])
        want = np.linalg.solve(Ns, r)
        assert yg.shape == r[:g].shape and yl.shape == r[g:].shape
        np.testing.assert_allclose(
            np.concatenate([yg, yl]), want, rtol=1e-10, atol=1e-10 * np.abs(want).max()
        )
    # and the unscaled cofactor blocks are those of N⁻¹
    Q = np.linalg.inv(N)
    np.testing.assert_allclose(cov.Qgg_u, Q[:g, :g], rtol=1e-9)
    for t in range(F):
        loc = slice(g + t * L, g + (t + 1) * L)
        np.testing.assert_allclose(
            cov.Qll_u[t], Q[loc, loc], rtol=1e-9, atol=1e-12 * np.abs(Q[loc, loc]).max()
        )
        np.testing.assert_allclose(cov.Qlg_u[t], Q[loc, :g], rtol=1e-9, atol=1e-12 * np.abs(Q[loc, :g]).max())


@pytest.mark.parametrize("mu", [0.0, 1e-3, 0.5])
@pytest.mark.parametrize(("F", "L"), [(5, 3), (4, 1)])
def test_solve_without_global_unknowns_equals_the_dense_solve(F, L, mu):
    rng = np.random.default_rng(50 + F + L)
    sys_, N, n = frame_system(0, F, L, rng)
    dg, dl = sys_.solve(mu)
    assert dg.shape == (0,) and dl.shape == (F * L,)
    want = np.linalg.solve(N + mu * np.diag(np.diag(N)), n)  # (N_s + μI)·y = n_s, Δ = y/s
    np.testing.assert_allclose(dl, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    cov = sys_.covariance(1e-10, F)
    assert cov.rank == F * L and cov.Qgg_u.shape == (0, 0)
    Q = np.linalg.inv(N)
    for t in range(F):
        loc = slice(t * L, (t + 1) * L)
        np.testing.assert_allclose(
            cov.Qll_u[t], Q[loc, loc], rtol=1e-9, atol=1e-12 * np.abs(Q[loc, loc]).max()
        )


# --------------------------------------------------------------------------------------------
# Monte-Carlo: the frame path's σ̂ against the scatter of repeated noisy fits


def test_monte_carlo_scatter_matches_the_frame_paths_covariance():
    rng = np.random.default_rng(60)
    F, L, g, m, sigma = 4, 2, 2, 6, 0.05
    nl = F * L
    s = np.linspace(0.0, 1.0, m)
    # frame t: y = a_t + b_t·s + p0·s² + p1·cos(3s·(1 + t/4)) (linear), priors on p
    J = [np.c_[np.ones(m), s, s**2, np.cos(3.0 * s * (1.0 + t / 4))] for t in range(F)]
    x_true = np.r_[rng.normal(size=nl), 0.5, -0.3]
    prior_sigma = 0.1
    names = [f"x{i}" for i in range(nl)] + ["p0", "p1"]
    clean = [J[t] @ np.r_[x_true[t * L : (t + 1) * L], x_true[nl:]] for t in range(F)]
    estimates = []
    sd_known = cov_known = None
    for _ in range(300):
        y = [c + rng.normal(0.0, sigma, m) for c in clean]
        p = x_true[nl:] + rng.normal(0.0, prior_sigma, g)

        def evaluate(x, y=y, p=p):
            blocks = [
                linear_rows(J[t], np.r_[t * L : (t + 1) * L, nl : nl + g], y[t], x, sigma, "y")
                for t in range(F)
            ]
            return [*blocks, prior_rows(x, p, prior_sigma, [nl, nl + 1])]

        res = adjust(evaluate, np.zeros(nl + g), names, frames=(F, L))
        assert res.success, res.message
        estimates.append(res.x)
        if sd_known is None:  # σ0 known (= σ0_prior = 1): σ_i = sqrt(q_ii), K = Q
            sd_known, cov_known = res.sd / res.sigma0, res.cofactor
    estimates = np.array(estimates)
    # rows and priors drawn about the truth with their σ: the (linear) estimates scatter with K = Q
    empirical = estimates.std(axis=0, ddof=1)
    assert np.all(np.abs(empirical / sd_known - 1.0) < 0.2), (empirical, sd_known)
    emp_cov = np.cov(estimates[:, nl:].T)
    tol = 0.2 * np.sqrt(np.outer(np.diag(cov_known), np.diag(cov_known)))
    assert np.all(np.abs(emp_cov - cov_known) <= tol), (emp_cov, cov_known)
    np.testing.assert_allclose(np.sqrt(np.diag(cov_known)), sd_known[nl:], rtol=1e-12)
