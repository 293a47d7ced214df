"""Aperiodic corrections of the sequence layout, and the structured solver against dense Gauss–Newton."""

import time

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from gaitfit.errors import InputError
from gaitfit.estimation import NormalBlock
from gaitfit.motion import SequenceLayout, basis, sequence_adjust


@pytest.fixture(autouse=True)
def _one_blas_thread():
    """Small dense solves run much slower with several BLAS threads on a busy machine."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


# --- layout --------------------------------------------------------------------------------------

DOFS = ("hip_l", "tx", "hip_r", "knee", "ty")
CYC = ("hip_l", "hip_r", "knee")
SYM = (("hip_l", "hip_r"),)


def layout(timing="phase", F=12, K=2, symmetric=SYM, aperiodic=True, **kw):
    return SequenceLayout(
        DOFS,
        CYC,
        K,
        np.arange(F) / 10.0 + 0.03,
        timing=timing,
        fps=20.0,
        symmetric=symmetric,
        aperiodic=aperiodic,
        **kw,
    )


def random_v(lay, rng):
    C = rng.normal(size=(len(lay.blocks), lay.n_basis))
    V = rng.normal(size=(lay.n_frames, lay.variable_index.size))
    D = rng.normal(size=(lay.n_frames, lay.cyclic_index.size)) if lay.aperiodic else None
    if lay.timing == "phase":
        tim = lay.theta0 + rng.uniform(-0.02, 0.02, lay.n_frames)
    elif lay.timing == "period":
        tim = 0.9
    else:
        tim = None
    return lay.pack(C, V, tim, corrections=D), C, V, tim, D


def test_aperiodic_sizes_and_indices():
    lay = layout()
    plain = layout(aperiodic=False)
    F = lay.n_frames
    assert lay.n_variable == F * (2 + 3) and plain.n_variable == F * 2
    assert lay.u == plain.u + 3 * F
    np.testing.assert_array_equal(lay.per_frame_index, [1, 4, 0, 2, 3])
    np.testing.assert_array_equal(plain.per_frame_index, [1, 4])
    assert lay.frame_size == 6 and plain.frame_size == 3
    assert layout("period").frame_size == 5 and layout("fixed").frame_size == 5
    np.testing.assert_array_equal(lay.global_index(), np.arange(lay.n_coef))
    lp = layout("period")
    np.testing.assert_array_equal(lp.global_index(), np.append(np.arange(lp.n_coef), lp.u - 1))
    loc = lay.local_index()
    assert loc.shape == (F, 6)
    assert loc[lay.fixed_frame, -1] == -1 and np.sum(loc < 0) == 1
    # every unknown exactly once in [global | local]
    both = np.concatenate([lay.global_index(), loc[loc >= 0]])
    np.testing.assert_array_equal(np.sort(both), np.arange(lay.u))
    for timing in ("period", "fixed"):
        lt = layout(timing)
        lo = lt.local_index()
        assert np.all(lo >= 0)
        np.testing.assert_array_equal(
            np.sort(np.concatenate([lt.global_index(), lo.ravel()])), np.arange(lt.u)
        )


@pytest.mark.parametrize("timing", ["phase", "period", "fixed"])
def test_aperiodic_names_and_frame_of_unknown(timing):
    rng = np.random.default_rng(300)
    lay = layout(timing)
    names = lay.names
    assert len(names) == lay.u == len(set(names))
    for j, n in enumerate(names):
        fr = lay.frame_of_unknown(j)
        if "@" in n:
            assert fr == int(n.split("@")[1]), n
        else:
            assert fr is None
            assert n.startswith("c[") or n == "period_s"
    for t in range(lay.n_frames):
        for d in CYC:
            assert f"d[{d}]@{t}" in names
    assert sum(n.startswith("d[") for n in names) == 3 * lay.n_frames
    v, C, V, tim, D = random_v(lay, rng)
    assert v[names.index("d[hip_l]@3")] == D[3, 0]
    assert v[names.index("d[hip_r]@0")] == D[0, 1]
    assert v[names.index("d[knee]@11")] == D[11, 2]
    assert v[names.index("tx@7")] == V[7, 0]
    assert v[names.index("ty@11")] == V[11, 1]
    # the local index names its frame's unknowns in the solver's order
    loc = lay.local_index()
    for t in (0, 5, lay.n_frames - 1):
        got = [names[j] for j in loc[t] if j >= 0]
        want = [f"{d}@{t}" for d in ("tx", "ty", "d[hip_l]", "d[hip_r]", "d[knee]")]
        if timing == "phase" and t != lay.fixed_frame:
            want.append(f"theta@{t}")
        assert got == want
    assert not any(n.startswith("d[") for n in layout(timing, aperiodic=False).names)


def dense_rows(lay, v):
    """∂x_t/∂v over all of v (F, n_dof, u) from frame_map."""
    J = np.zeros((lay.n_frames, lay.n_dof, lay.u))
    for t in range(lay.n_frames):
        cols, M = lay.frame_map(v, t)
        J[t][:, cols] = M
    return J


@pytest.mark.parametrize("timing", ["phase", "period", "fixed"])
@pytest.mark.parametrize("aperiodic", [True, False])
@pytest.mark.parametrize("symmetric", [SYM, ()])
def test_maps_equal_frame_map(timing, aperiodic, symmetric):
    rng = np.random.default_rng(301)
    lay = layout(timing, aperiodic=aperiodic, symmetric=symmetric)
    v, *_ = random_v(lay, rng)
    Mg, Ml = lay.maps(v)
    F, n = lay.n_frames, lay.n_dof
    gi, loc = lay.global_index(), lay.local_index()
    assert Mg.shape == (F, n, gi.size) and Ml.shape == (F, n, lay.frame_size)
    J = dense_rows(lay, v)
    for t in range(F):
        R = np.zeros((n, lay.u))
        R[:, gi] = Mg[t]
        ok = loc[t] >= 0
        R[:, loc[t][ok]] += Ml[t][:, ok]
        np.testing.assert_allclose(R, J[t], rtol=1e-13, atol=1e-13)
        np.testing.assert_array_equal(Ml[t][:, ~ok], 0.0)  # the fixed frame's θ slot
    # and frame_map is the derivative of states (central differences)
    h = 1e-6
    for j in rng.choice(lay.u, 12, replace=False):
        dv = np.zeros(lay.u)
        dv[j] = h
        num = (lay.states(v + dv) - lay.states(v - dv)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], num, atol=1e-6)


@pytest.mark.parametrize("timing", ["phase", "period", "fixed"])
def test_states_are_periodic_plus_corrections(timing):
    rng = np.random.default_rng(302)
    lay = layout(timing)
    plain = layout(timing, aperiodic=False)
    v, C, V, tim, D = random_v(lay, rng)
    vp = plain.pack(C, V, tim)
    X, Xp = lay.states(v), plain.states(vp)
    np.testing.assert_array_equal(lay.theta(v), plain.theta(vp))
    np.testing.assert_allclose(X[:, lay.cyclic_index], Xp[:, lay.cyclic_index] + D, rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(X[:, lay.variable_index], V)
    th = lay.theta(v)
    np.testing.assert_allclose(X[:, 3], basis(th, 2) @ C[1] + D[:, 2], atol=1e-13)
    np.testing.assert_allclose(X[:, 2], basis(th + 0.5, 2) @ C[0] + D[:, 1], atol=1e-13)
    # zero corrections: the periodic layout's states
    v0 = lay.pack(C, V, tim)
    np.testing.assert_array_equal(lay.corrections(v0), 0.0)
    np.testing.assert_allclose(lay.states(v0), Xp, rtol=1e-15, atol=1e-15)


def test_pack_corrections_round_trip_and_errors():
    rng = np.random.default_rng(303)
    lay = layout("phase")
    v, C, V, th, D = random_v(lay, rng)
    np.testing.assert_array_equal(lay.corrections(v), D)
    np.testing.assert_array_equal(lay.coefficients(v), C)
    np.testing.assert_array_equal(lay.states(v)[:, lay.variable_index], V)
    np.testing.assert_array_equal(lay.pack(C, V, lay.theta(v), corrections=lay.corrections(v)), v)
    out = lay.corrections(v)
    out[0, 0] = 99.0  # a copy, not a view of v
    assert lay.corrections(v)[0, 0] == D[0, 0]
    with pytest.raises(InputError, match="corrections"):
        lay.pack(C, V, th, corrections=D[:, :2])
    with pytest.raises(InputError, match="corrections"):
        lay.pack(C, V, th, corrections=D[:-1])
    plain = layout("phase", aperiodic=False)
    with pytest.raises(InputError, match="aperiodic"):
        plain.pack(C, V, th, corrections=D)
    with pytest.raises(InputError):
        plain.pack(C, V, th, corrections=np.zeros((12, 3)))
    vp = plain.pack(C, V, th)
    np.testing.assert_array_equal(plain.corrections(vp), np.zeros((12, 3)))


@pytest.mark.parametrize("timing", ["phase", "period", "fixed"])
def test_condition_normals_of_the_corrections(timing):
    rng = np.random.default_rng(304)
    lay = layout(timing)
    plain = layout(timing, aperiodic=False)
    v, C, V, tim, D = random_v(lay, rng)
    vp = plain.pack(C, V, tim)
    psd, vsd = 0.05, [0.1, 0.4]
    asd = np.array([0.2, 0.5, 1.5])
    N, b, cost, rows = lay.condition_normals(v, psd, vsd, asd)
    Np, bp, cost_p, rows_p = plain.condition_normals(vp, psd, vsd)
    F = lay.n_frames
    assert rows == rows_p + 3 * F
    assert cost == pytest.approx(cost_p + float(np.sum(D**2 / asd**2)), rel=1e-12)
    # the δ unknowns: diagonal w = 1/σ², n = −w·δ, nothing else
    didx = np.array([[lay.names.index(f"d[{d}]@{t}") for d in CYC] for t in range(F)])
    w = np.broadcast_to(1.0 / asd**2, (F, 3))
    np.testing.assert_allclose(N[didx.ravel(), didx.ravel()], w.ravel(), rtol=1e-14)
    Nd = N[didx.ravel()].copy()
    Nd[np.arange(3 * F), didx.ravel()] = 0.0
    np.testing.assert_array_equal(Nd, 0.0)
    np.testing.assert_allclose(b[didx], -w * D, rtol=1e-14)
    # the rest is the periodic layout's conditions
    rest = np.setdiff1d(np.arange(lay.u), didx.ravel())
    assert [lay.names[j] for j in rest] == list(plain.names)
    np.testing.assert_allclose(N[np.ix_(rest, rest)], Np, rtol=1e-13, atol=1e-9)
    np.testing.assert_allclose(b[rest], bp, rtol=1e-13, atol=1e-9)
    # a scalar σ for every correction
    N1, b1, cost1, rows1 = lay.condition_normals(v, psd, vsd, 0.3)
    assert cost1 == pytest.approx(cost_p + float(np.sum(D**2)) / 0.09, rel=1e-12)
    np.testing.assert_allclose(N1[didx.ravel(), didx.ravel()], 1.0 / 0.09, rtol=1e-14)
    # only the corrections' condition
    N2, b2, cost2, rows2 = lay.condition_normals(v, None, None, 0.3)
    assert rows2 == 3 * F
    assert cost2 == pytest.approx(float(np.sum(D**2)) / 0.09, rel=1e-12)
    np.testing.assert_array_equal(N2[np.ix_(rest, rest)], 0.0)


def test_aperiodic_layout_needs_aperiodic_sd():
    rng = np.random.default_rng(305)
    lay = layout("phase")
    v, *_ = random_v(lay, rng)
    with pytest.raises(InputError, match="aperiodic_sd"):
        lay.condition_normals(v, 0.05, None)
    with pytest.raises(InputError, match="aperiodic_sd"):
        lay.condition_normals(v, 0.05, None, [0.1, 0.2])  # one σ per cyclic DOF or a scalar
    with pytest.raises(InputError, match="aperiodic_sd"):
        sequence_adjust(lay, v, lambda X: [None] * lay.n_frames)
    # ignored without aperiodic corrections
    plain = layout("phase", aperiodic=False)
    vp = plain.pack(lay.coefficients(v), np.zeros((12, 2)), lay.theta(v))
    a = plain.condition_normals(vp, 0.05, None, 0.1)
    b = plain.condition_normals(vp, 0.05, None)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[2:] == b[2:]


# --- the structured solver against dense Gauss–Newton --------------------------------------------

FPS, K, SIG = 25.0, 3, 0.01
COEF = np.array([[0.1, 0.3, 0.1, 0.05, 0.02, 0.01, 0.0], [0.5, -0.2, 0.2, 0.0, 0.05, 0.0, 0.01]])


def truth(theta, c):
    X = np.zeros((theta.size, 3))
    X[:, 0] = basis(theta, K) @ COEF[0]
    X[:, 1] = basis(theta, K) @ COEF[1]
    X[:, 2] = c
    return X


def direct(Y):
    """evaluate(X): every frame observes its state directly with σ = SIG."""
    Nt = np.eye(Y.shape[1]) / SIG**2

    def evaluate(X):
        E = Y - X
        c = np.sum(E**2, axis=1) / SIG**2
        return [NormalBlock(Nt, E[t] / SIG**2, float(c[t]), float(c[t]), Y.shape[1]) for t in range(len(Y))]

    return evaluate


def dense_normals(lay, v, Y, conds):
    """The dense normal equations of the direct observations and the conditions at v."""
    J = dense_rows(lay, v)
    E = Y - lay.states(v)
    N = np.einsum("tia,tib->ab", J, J) / SIG**2
    b = np.einsum("tia,ti->a", J, E) / SIG**2
    Nc, bc, cost_c, rows_c = lay.condition_normals(v, *conds)
    return N + Nc, b + bc, float(np.sum(E**2)) / SIG**2 + cost_c, E.size + rows_c, J


def problem(timing, aperiodic, F=40, seed=0):
    rng = np.random.default_rng(seed)
    t_s = np.arange(F) / FPS
    th = t_s / 1.08 + 0.01 * np.sin(2 * np.pi * t_s / 1.3)
    X = truth(th, 0.01 * t_s + 0.002 * np.sin(t_s))
    if aperiodic:
        X[:, :2] += 0.005 * rng.standard_normal((F, 2))
    Y = X + SIG * rng.standard_normal(X.shape)
    fixed = F // 2
    th0 = th if timing == "fixed" else th[fixed] + (t_s - t_s[fixed]) / 1.1
    lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th0, timing=timing, fps=FPS, aperiodic=aperiodic)
    tim = {"phase": th0, "period": 1.1, "fixed": None}[timing]
    v0 = lay.pack(COEF + 0.01, Y[:, 2:], tim)
    conds = (0.5, [2.0], 0.005 if aperiodic else None)
    return lay, v0, Y, X, conds


def adjust(lay, v0, Y, conds, **kw):
    return sequence_adjust(
        lay,
        v0,
        direct(Y),
        phase_sd=conds[0],
        variable_sd=conds[1],
        aperiodic_sd=conds[2],
        mu0=1e-12,
        tol_x=1e-14,
        tol_theta=1e-14,
        **kw,
    )


@pytest.mark.parametrize("aperiodic", [False, True])
def test_fixed_timing_equals_one_dense_least_squares_solve(aperiodic):
    lay, v0, Y, _, conds = problem("fixed", aperiodic)
    N, b, *_ = dense_normals(lay, v0, Y, conds)
    v_ls = v0 + np.linalg.solve(N, b)
    r = adjust(lay, v0, Y, conds, max_iterations=5)
    assert r.undetermined == ()
    np.testing.assert_allclose(r.v, v_ls, rtol=0, atol=1e-8 * np.abs(v_ls).max())
    # the dense normal equations vanish at the result
    N1, b1, *_ = dense_normals(lay, r.v, Y, conds)
    assert np.max(np.abs(np.linalg.solve(N1, b1))) < 1e-9 * np.abs(v_ls).max()


def dense_gauss_newton(lay, v, Y, conds, iterations=25):
    for _ in range(iterations):
        N, b, *_ = dense_normals(lay, v, Y, conds)
        dv = np.linalg.solve(N, b)
        v = v + dv
        if np.max(np.abs(dv)) < 1e-14 * np.max(np.abs(v)):
            break
    return v


@pytest.mark.parametrize("timing", ["phase", "period"])
@pytest.mark.parametrize("aperiodic", [False, True])
def test_nonlinear_timing_equals_dense_gauss_newton(timing, aperiodic):
    lay, v0, Y, _, conds = problem(timing, aperiodic, seed=1)
    v_gn = dense_gauss_newton(lay, v0, Y, conds)
    N, b, *_ = dense_normals(lay, v_gn, Y, conds)
    assert np.max(np.abs(np.linalg.solve(N, b))) < 1e-10  # the dense loop has converged
    r = adjust(lay, v0, Y, conds, max_iterations=30)
    assert r.undetermined == ()
    assert r.status in ("converged", "max_iterations")
    np.testing.assert_allclose(r.v, v_gn, rtol=0, atol=1e-8 * np.abs(v_gn).max())
    np.testing.assert_allclose(r.theta, lay.theta(v_gn), rtol=0, atol=1e-9)


@pytest.mark.parametrize(("timing", "aperiodic"), [("fixed", False), ("fixed", True), ("phase", True)])
def test_covariance_equals_dense_inverse(timing, aperiodic):
    lay, v0, Y, _, conds = problem(timing, aperiodic, seed=2)
    r = adjust(lay, v0, Y, conds, max_iterations=30)
    N, b, cost, rows, J = dense_normals(lay, r.v, Y, conds)
    assert r.cost == pytest.approx(cost, rel=1e-10)
    assert r.n_observations == rows
    assert r.redundancy == rows - lay.u
    s0 = np.sqrt(cost / (rows - lay.u))
    assert r.sigma0 == pytest.approx(s0, rel=1e-10)
    Q = s0**2 * np.linalg.inv(N)
    sd = np.sqrt(np.einsum("tia,ab,tib->ti", J, Q, J))
    np.testing.assert_allclose(r.sd, sd, rtol=1e-8)
    if timing == "phase":
        tc = lay._theta_cols()
        free = tc >= 0
        np.testing.assert_allclose(r.theta_sd[free], np.sqrt(np.diag(Q)[tc[free]]), rtol=1e-8)
        assert r.theta_sd[lay.fixed_frame] == 0.0
        # T = 1/slope of the regression line of θ on t
        t_s = np.arange(lay.n_frames) / FPS
        g = np.zeros(lay.u)
        g[tc[free]] = ((t_s - t_s.mean()) / np.sum((t_s - t_s.mean()) ** 2))[free]
        assert r.period_sd == pytest.approx(r.period_s**2 * np.sqrt(g @ Q @ g), rel=1e-8)


# --- recovery of an aperiodic part ---------------------------------------------------------------


def test_aperiodic_fit_recovers_a_bump():
    """A smooth aperiodic bump on one cyclic DOF: the aperiodic fit follows it, the periodic one cannot.

    The condition δ_t = 0 holds the corrections of every frame alike, so away from the bump they absorb
    part of the noise; the bump is made large enough (8σ) that following it pays over the whole sequence.
    """
    F = 80
    rng = np.random.default_rng(400)
    t_s = np.arange(F) / FPS
    th = t_s / 1.08
    X = truth(th, 0.01 * t_s)
    t = np.arange(F)
    win = (t >= 30) & (t < 40)
    bump = np.where(win, 8 * SIG * np.sin(np.pi * (t - 29.5) / 10) ** 2, 0.0)
    X[:, 0] += bump
    Y = X + SIG * rng.standard_normal(X.shape)
    fits = {}
    for ap in (False, True):
        lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th, timing="fixed", fps=FPS, aperiodic=ap)
        r = sequence_adjust(lay, lay.pack(COEF, Y[:, 2:]), direct(Y), aperiodic_sd=4 * SIG if ap else None)
        assert r.status == "converged" and r.undetermined == ()
        fits[ap] = (lay, r)
    lay_a, ra = fits[True]
    _, rp = fits[False]

    def rmse(r, m=slice(None)):
        return np.sqrt(np.mean((r.x[m, 0] - X[m, 0]) ** 2))

    assert rmse(ra) < 0.85 * rmse(rp)
    assert rmse(ra, win) < 0.6 * rmse(rp, win)
    # the corrections carry the bump; the other DOFs are barely touched
    d = lay_a.corrections(ra.v)
    assert rmse(ra, win) < 2.0 * SIG
    # the corrections carry the bump (less its share that the coefficients take)
    d = lay_a.corrections(ra.v)
    assert np.corrcoef(d[:, 0], bump)[0, 1] > 0.6
    assert np.mean(d[win, 0]) > 0.5 * np.mean(bump[win])
    assert abs(np.mean(d[~win, 0])) < 0.5 * SIG
    np.testing.assert_array_equal(ra.x, lay_a.states(ra.v))
    # σ of the state (a priori, i.e. per unit σ0): above the periodic fit's, below one observation's
    sd_a, sd_p = ra.sd[:, 0] / ra.sigma0, rp.sd[:, 0] / rp.sigma0
    assert np.all(sd_p < sd_a) and np.all(sd_a < SIG)
    assert np.mean(sd_a) > 2 * np.mean(sd_p)
    # the periodic fit cannot explain the bump: its σ̂0 is too large; the loose condition of the corrections
    # (4σ where most frames have none) lets them take up noise: σ̂0 of the aperiodic fit is well below 1
    assert rp.sigma0 > 1.2
    assert 0.2 < ra.sigma0 < 0.8


def test_aperiodic_sd_matches_monte_carlo():
    """The truth draws δ_t (and θ, c) with the σ of its condition: the predicted σ is the scatter."""
    rng = np.random.default_rng(401)
    F, psd, vsd, asd = 60, 0.3, 1.0, 0.006
    fixed = F // 2
    t_s = np.arange(F) / FPS

    def walk(s):
        w = np.cumsum(np.cumsum(s * rng.standard_normal(F)))
        return w - w[fixed]

    err, sd = [], []
    for _ in range(30):
        th = t_s / 1.08 + walk(psd / FPS**2)
        X = truth(th, 0.01 * t_s + walk(vsd / FPS**2))
        X[:, :2] += asd * rng.standard_normal((F, 2))
        Y = X + SIG * rng.standard_normal(X.shape)
        lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th, fps=FPS, aperiodic=True)
        v0 = lay.pack(COEF, Y[:, 2:], th)
        r = sequence_adjust(
            lay, v0, direct(Y), phase_sd=psd, variable_sd=[vsd], aperiodic_sd=asd, max_iterations=30
        )
        assert r.status == "converged"
        err.append(r.x - X)
        sd.append(r.sd)
    err, sd = np.array(err), np.array(sd)
    ratio = np.sqrt(np.mean(err**2, axis=(0, 1))) / np.mean(sd, axis=(0, 1))
    np.testing.assert_allclose(ratio, 1.0, atol=0.25)
    # the corrections cost precision: σ of the cyclic DOFs near that of one observation, not far below
    assert 0.5 * SIG < np.mean(sd[:, :, :2]) < SIG


# --- cost grows linearly with the frames ---------------------------------------------------------


def test_time_grows_linearly_with_frames():
    """Seconds per step of sequence_adjust at 4× the frames: below 4² (a dense solve grows with 4³).

    Best of 5 runs, the two sizes interleaved so that a busy machine slows both alike.
    """

    def setup(F):
        rng = np.random.default_rng(F)
        t_s = np.arange(F) / FPS
        th = t_s / 1.08
        Y = truth(th, 0.01 * t_s) + SIG * rng.standard_normal((F, 3))
        lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th + 0.003, fps=FPS, aperiodic=True)
        return lay, lay.pack(COEF, Y[:, 2:], th + 0.003), direct(Y)

    def seconds_per_step(lay, v0, evaluate):
        t0 = time.perf_counter()
        r = sequence_adjust(
            lay, v0, evaluate, phase_sd=0.5, variable_sd=[1.0], aperiodic_sd=0.02, max_iterations=3,
            tol_x=1e-14, tol_theta=1e-14,
        )  # fmt: skip
        assert r.iterations >= 1 and r.undetermined == ()
        return (time.perf_counter() - t0) / r.iterations

    seconds_per_step(*setup(50))  # warm up
    small, large = setup(400), setup(1600)
    ts, tl = np.inf, np.inf
    for _ in range(5):
        ts = min(ts, seconds_per_step(*small))
        tl = min(tl, seconds_per_step(*large))
    assert tl < 16.0 * ts, (ts, tl)
