import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import NormalBlock, RowBlock, normal_block
from gaitfit.motion import SequenceLayout, basis, fit_series, period_search, sequence_adjust

# --- layout --------------------------------------------------------------------------------------

DOFS = ("hip_l", "tx", "hip_r", "knee", "ty")
CYC = ("hip_l", "hip_r", "knee")
SYM = (("hip_l", "hip_r"),)


def layout(timing="phase", F=12, K=2, symmetric=SYM, **kw):
    return SequenceLayout(
        DOFS, CYC, K, np.arange(F) / 10.0 + 0.03, timing=timing, fps=20.0, symmetric=symmetric, **kw
    )


def random_v(lay, rng):
    C = rng.normal(size=(len(lay.blocks), lay.n_basis))
    V = rng.normal(size=(lay.n_frames, lay.variable_index.size))
    if lay.timing == "phase":
        tim = lay.theta0 + rng.uniform(-0.02, 0.02, lay.n_frames)
    elif lay.timing == "period":
        tim = 0.9
    else:
        tim = None
    return lay.pack(C, V, tim), C, V, tim


def test_layout_sizes():
    lay = layout()
    assert lay.n_frames == 12 and lay.n_dof == 5 and lay.n_basis == 5
    assert lay.blocks == ("hip_l", "knee")
    assert lay.block_of("hip_r") == (0, 0.5)
    assert lay.block_of("knee") == (1, 0.0)
    np.testing.assert_array_equal(lay.cyclic_index, [0, 2, 3])
    np.testing.assert_array_equal(lay.variable_index, [1, 4])
    assert lay.n_coef == 10 and lay.n_variable == 24
    assert lay.fixed_frame == 6
    assert lay.u == 10 + 24 + 11
    assert layout("period").u == 10 + 24 + 1
    assert layout("fixed").u == 10 + 24
    assert layout(symmetric=()).n_coef == 15


@pytest.mark.parametrize("timing", ["phase", "period", "fixed"])
@pytest.mark.parametrize("symmetric", [SYM, ()])
def test_frame_map_matches_central_differences(timing, symmetric):
    rng = np.random.default_rng(0)
    lay = layout(timing, symmetric=symmetric)
    v, *_ = random_v(lay, rng)
    h = 1e-6
    J = np.empty((lay.n_frames, lay.n_dof, lay.u))
    for j in range(lay.u):
        dv = np.zeros(lay.u)
        dv[j] = h
        J[:, :, j] = (lay.states(v + dv) - lay.states(v - dv)) / (2 * h)
    for t in (0, 3, lay.fixed_frame, lay.n_frames - 1):
        cols, M = lay.frame_map(v, t)
        assert cols.dtype.kind == "i"
        assert np.unique(cols).size == cols.size
        assert M.shape == (lay.n_dof, cols.size)
        np.testing.assert_allclose(M, J[t][:, cols], atol=1e-6)
        # no dependence on columns outside cols_t
        others = np.setdiff1d(np.arange(lay.u), cols)
        np.testing.assert_allclose(J[t][:, others], 0.0, atol=1e-8)
    if timing == "phase":
        # the fixed frame does not depend on any θ unknown; the others on exactly their own
        cols, _ = lay.frame_map(v, lay.fixed_frame)
        assert not any(lay.names[c].startswith("theta") for c in cols)
        cols, _ = lay.frame_map(v, 3)
        assert [lay.names[c] for c in cols if lay.names[c].startswith("theta")] == ["theta@3"]


def test_symmetric_right_is_left_half_a_cycle_later():
    rng = np.random.default_rng(1)
    lay = layout("fixed", F=20)  # θ_t = t/10 + 0.03: θ_{t+5} = θ_t + ½
    v, C, _, _ = random_v(lay, rng)
    X = lay.states(v)
    np.testing.assert_allclose(X[:15, 2], X[5:, 0], atol=1e-12)
    np.testing.assert_allclose(X[:, 2], basis(lay.theta0 + 0.5, 2) @ C[0], atol=1e-12)
    np.testing.assert_allclose(X[:, 0], basis(lay.theta0, 2) @ C[0], atol=1e-12)
    np.testing.assert_allclose(X[:, 3], basis(lay.theta0, 2) @ C[1], atol=1e-12)
    # with odd harmonics only the right side is the mirror image of the left
    C_odd = C.copy()
    C_odd[:, [0, 3, 4]] = 0.0
    v2 = lay.pack(C_odd, np.zeros((20, 2)))
    X2 = lay.states(v2)
    np.testing.assert_allclose(X2[:, 2], -X2[:, 0], atol=1e-12)


@pytest.mark.parametrize("timing", ["phase", "period", "fixed"])
def test_names_and_frame_of_unknown(timing):
    rng = np.random.default_rng(2)
    lay = layout(timing)
    names = lay.names
    assert len(names) == lay.u
    assert len(set(names)) == lay.u
    for j, n in enumerate(names):
        fr = lay.frame_of_unknown(j)
        if "@" in n:
            assert fr == int(n.split("@")[1])
        else:
            assert fr is None
            assert n.startswith("c[") or n == "period_s"
    v, C, V, tim = random_v(lay, rng)
    assert v[names.index("c[hip_l].c0")] == C[0, 0]
    assert v[names.index("c[hip_l].b2")] == C[0, 4]
    assert v[names.index("c[knee].a1")] == C[1, 1]
    assert "c[hip_r].c0" not in names
    assert v[names.index("tx@7")] == V[7, 0]
    assert v[names.index("ty@11")] == V[11, 1]
    if timing == "phase":
        assert v[names.index("theta@3")] == tim[3]
        assert f"theta@{lay.fixed_frame}" not in names
        assert sum(n.startswith("theta@") for n in names) == lay.n_frames - 1
    elif timing == "period":
        assert names[-1] == "period_s" and v[-1] == 0.9


def test_pack_round_trip():
    rng = np.random.default_rng(3)
    lay = layout("phase")
    v, C, V, th = random_v(lay, rng)
    np.testing.assert_array_equal(lay.coefficients(v), C)
    np.testing.assert_array_equal(lay.states(v)[:, lay.variable_index], V)
    expect = th.copy()
    expect[lay.fixed_frame] = lay.theta0[lay.fixed_frame]  # the fixed frame keeps its start value
    np.testing.assert_array_equal(lay.theta(v), expect)
    np.testing.assert_array_equal(lay.pack(lay.coefficients(v), V, lay.theta(v)), v)

    lp = layout("period")
    vp, Cp, Vp, _ = random_v(lp, rng)
    assert lp.period_s(vp) == 0.9
    th = lp.theta(vp)
    assert th[lp.fixed_frame] == lp.theta0[lp.fixed_frame]
    np.testing.assert_allclose(np.diff(th), 1.0 / (20.0 * 0.9), rtol=1e-12)
    np.testing.assert_array_equal(lp.coefficients(vp), Cp)

    lf = layout("fixed")
    vf, *_ = random_v(lf, rng)
    np.testing.assert_array_equal(lf.theta(vf), lf.theta0)
    assert lf.period_s(vf) == pytest.approx(10.0 / 20.0)  # θ slope 1/10 per frame at 20 fps
    # phase timing: the period is the inverse mean slope of θ
    vl = lay.pack(C, V, np.arange(12) / 10.0 + 0.03)
    assert lay.period_s(vl) == pytest.approx(0.5)


def test_layout_is_frozen_and_theta0_read_only():
    lay = layout()
    with pytest.raises(ValueError):
        lay.theta0[0] = 1.0
    with pytest.raises(AttributeError):
        lay.K = 3  # type: ignore[misc]


def test_layout_errors():
    th = np.arange(10) / 10.0
    with pytest.raises(InputError, match="'foo'"):
        SequenceLayout(DOFS, ("hip_l", "foo"), 2, th)
    with pytest.raises(InputError, match="timing"):
        SequenceLayout(DOFS, CYC, 2, th, timing="linear")
    with pytest.raises(InputError, match="theta0"):
        SequenceLayout(DOFS, CYC, 2, th[:2])
    with pytest.raises(InputError, match="theta0"):
        SequenceLayout(DOFS, CYC, 2, np.where(th > 0.5, np.nan, th))
    with pytest.raises(InputError, match="fixed_frame"):
        SequenceLayout(DOFS, CYC, 2, th, fixed_frame=10)
    with pytest.raises(InputError, match="fixed_frame"):
        SequenceLayout(DOFS, CYC, 2, th, fixed_frame=-1)
    with pytest.raises(InputError, match="symmetric"):
        SequenceLayout(DOFS, CYC, 2, th, symmetric=(("hip_l", "tx"),))
    with pytest.raises(InputError, match="K"):
        SequenceLayout(DOFS, CYC, -1, th)
    with pytest.raises(InputError, match="fps"):
        SequenceLayout(DOFS, CYC, 2, th, fps=0.0)
    SequenceLayout(DOFS, CYC, 2, th, fixed_frame=9)  # the last frame is fine


def test_pack_errors():
    lay = layout("phase")
    C = np.zeros((2, 5))
    V = np.zeros((12, 2))
    th = lay.theta0
    with pytest.raises(InputError, match="coefficients"):
        lay.pack(np.zeros((3, 5)), V, th)
    with pytest.raises(InputError, match="coefficients"):
        lay.pack(np.zeros(10), V, th)
    with pytest.raises(InputError, match="variable"):
        lay.pack(C, np.zeros((11, 2)), th)
    with pytest.raises(InputError, match="variable"):
        lay.pack(C, np.zeros((12, 3)), th)
    with pytest.raises(InputError, match="timing"):
        lay.pack(C, V, th[:-1])
    lp = layout("period")
    with pytest.raises(InputError, match="period"):
        lp.pack(C, V, 0.0)
    with pytest.raises(InputError, match="period"):
        lp.pack(C, V, None)


# --- conditions ----------------------------------------------------------------------------------


def second_difference(F):
    D = np.zeros((F - 2, F))
    for i in range(F - 2):
        D[i, i : i + 3] = [1.0, -2.0, 1.0]
    return D


def test_condition_normals_zero_for_linear_theta():
    lay = layout("phase")
    rng = np.random.default_rng(4)
    V = np.outer(np.arange(12), [0.3, -0.1]) + 2.0  # linear per-frame values too
    th = lay.theta0[lay.fixed_frame] + (np.arange(12) - lay.fixed_frame) * 0.037  # through the fixed frame
    v = lay.pack(rng.normal(size=(2, 5)), V, th)
    N, b, cost, rows = lay.condition_normals(v, 0.05, [0.1, 0.2])
    assert cost == pytest.approx(0.0, abs=1e-18)
    np.testing.assert_allclose(b, 0.0, atol=1e-6)
    assert rows == 3 * 10
    # a θ line that misses the fixed frame's phase is not straight
    v_off = lay.pack(lay.coefficients(v), V, th + 0.01)
    assert lay.condition_normals(v_off, 0.05, None)[2] > 0
    assert np.all(np.linalg.eigvalsh(N) > -1e-6 * np.abs(N).max())
    N0, b0, c0, r0 = lay.condition_normals(v, None, None)
    assert r0 == 0 and c0 == 0.0
    np.testing.assert_array_equal(N0, 0.0)
    np.testing.assert_array_equal(b0, 0.0)


def test_condition_normals_equal_explicit_rows():
    lay = layout("phase")
    F, fps = lay.n_frames, lay.fps
    rng = np.random.default_rng(5)
    th = lay.theta0 + rng.normal(0, 0.01, F)
    V = rng.normal(size=(F, 2))
    v = lay.pack(rng.normal(size=(2, 5)), V, th)
    th = lay.theta(v)  # with the fixed frame at its start value
    psd, vsd = 0.05, np.array([0.1, 0.4])
    N, b, cost, rows = lay.condition_normals(v, psd, vsd)

    D = second_difference(F)
    tc = lay._theta_cols()
    free = tc >= 0
    blocks = [RowBlock(tc[free], D[:, free], -D @ th, np.full(F - 2, psd / fps**2), "phase")]
    for j in range(2):
        cols = np.array([lay.names.index(f"{('tx', 'ty')[j]}@{t}") for t in range(F)])
        blocks.append(RowBlock(cols, D, -D @ V[:, j], np.full(F - 2, vsd[j] / fps**2), "variable"))
    ref = normal_block(blocks, lay.u)
    np.testing.assert_allclose(N, ref.N, rtol=1e-10, atol=1e-6)
    np.testing.assert_allclose(b, ref.b, rtol=1e-10, atol=1e-6)
    assert cost == pytest.approx(ref.cost, rel=1e-10)
    assert rows == ref.n_rows == 3 * (F - 2)
    # phase conditions alone
    N1, b1, c1, r1 = lay.condition_normals(v, psd, None)
    ref1 = normal_block(blocks[:1], lay.u)
    np.testing.assert_allclose(N1, ref1.N, rtol=1e-10, atol=1e-6)
    np.testing.assert_allclose(b1, ref1.b, rtol=1e-10, atol=1e-6)
    assert c1 == pytest.approx(ref1.cost, rel=1e-10) and r1 == F - 2


def test_condition_normals_without_phase_unknowns():
    lay = layout("period")
    rng = np.random.default_rng(6)
    v = lay.pack(rng.normal(size=(2, 5)), rng.normal(size=(12, 2)), 1.1)
    N, b, cost, rows = lay.condition_normals(v, 0.05, None)
    assert rows == 0 and cost == 0.0  # θ is linear in t by construction
    N, b, cost, rows = lay.condition_normals(v, 0.05, 0.3)  # a scalar sd for every variable DOF
    assert rows == 20
    assert np.all(N[-1] == 0.0) and np.all(N[: lay.n_coef] == 0.0)


# --- sequence_adjust -----------------------------------------------------------------------------

F, FPS, K, SIG = 80, 25.0, 3, 0.01
COEF = np.array([[0.1, 0.3, 0.1, 0.05, 0.02, 0.01, 0.0], [0.5, -0.2, 0.2, 0.0, 0.05, 0.0, 0.01]])
T_S = np.arange(F) / FPS


def truth(theta, c=None):
    X = np.zeros((F, 3))
    X[:, 0] = basis(theta, K) @ COEF[0]
    X[:, 1] = basis(theta, K) @ COEF[1]
    X[:, 2] = 0.01 * T_S if c is None else c
    return X


def direct(Y, missing=()):
    """evaluate(X): every frame observes its state directly with σ = SIG."""

    def evaluate(X):
        out = []
        for t in range(F):
            if t in missing:
                out.append(None)
                continue
            e = Y[t] - X[t]
            c = float(e @ e) / SIG**2
            out.append(NormalBlock(np.eye(3) / SIG**2, e / SIG**2, c, c, 3))
        return out

    return evaluate


def test_sequence_adjust_recovers_varying_cadence():
    rng = np.random.default_rng(10)
    th_true = T_S / 1.08 + 0.02 * np.sin(2 * np.pi * T_S / 3)
    X = truth(th_true)
    Y = X + SIG * rng.standard_normal(X.shape)
    Tb, _ = period_search(T_S, Y[:, :2], K, np.linspace(0.8, 1.5, 71))
    assert Tb == pytest.approx(1.08, rel=0.02)
    fixed = F // 2
    th0 = th_true[fixed] + (T_S - T_S[fixed]) / Tb  # the gauge: θ of the fixed frame is the true one
    lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th0, fps=FPS)
    fit = fit_series(th0, Y[:, :2], K)
    v0 = lay.pack(fit.coefficients, Y[:, 2:], th0)
    r = sequence_adjust(lay, v0, direct(Y), phase_sd=0.5, variable_sd=[1.0], max_iterations=30)
    assert r.status == "converged"
    assert r.undetermined == ()
    assert r.iterations < 30
    assert 0.8 < r.sigma0 < 1.2
    np.testing.assert_allclose(r.coefficients, COEF, atol=0.006)
    assert np.all(np.isfinite(r.sd)) and np.all(r.sd > 0)
    z = (r.x - X) / r.sd
    assert np.max(np.abs(z)) < 4.5
    assert np.sqrt(np.mean(z**2)) < 1.5
    d = r.theta - th_true
    assert d[fixed] == 0.0 and r.theta_sd[fixed] == 0.0
    assert np.max(np.abs(d)) < 0.02
    assert np.max(np.abs(d) / np.where(r.theta_sd > 0, r.theta_sd, 1.0)) < 4.5
    # the whole sequence pools the frames: σ of the fit is below σ of one direct observation
    assert np.mean(r.sd[:, :2]) < 0.5 * SIG
    assert np.mean(r.sd[:, 2]) < SIG
    assert r.period_s == pytest.approx(np.polyfit(T_S, th_true, 1)[0] ** -1, rel=0.01)
    assert 0 < r.period_sd < 0.01
    np.testing.assert_allclose(r.x, lay.states(r.v))
    assert len(r.frame_blocks) == F
    assert r.n_observations == 3 * F + 2 * (F - 2)
    assert r.redundancy == r.n_observations - lay.u
    # the start was worse than the result
    assert r.cost < sum(nb.cost for nb in direct(Y)(lay.states(v0)))


def test_sequence_adjust_sd_matches_monte_carlo():
    """Predicted σ of states and θ against the scatter over repeated draws.

    The truth draws the second differences of θ and of the variable DOF with the σ of the conditions,
    so that the conditions are observations of the same kind as the frames' and the adjustment's
    covariance is the covariance of its errors.
    """
    rng = np.random.default_rng(11)
    psd, vsd, fixed = 0.3, 1.0, F // 2

    def walk(s):
        w = np.cumsum(np.cumsum(s * rng.standard_normal(F)))
        return w - w[fixed]

    err, sd, th_err, th_sd = [], [], [], []
    for _ in range(40):
        th = T_S / 1.08 + walk(psd / FPS**2)
        X = truth(th, 0.01 * T_S + walk(vsd / FPS**2))
        lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th, fps=FPS)
        Y = X + SIG * rng.standard_normal(X.shape)
        v0 = lay.pack(COEF, X[:, 2:], th)
        r = sequence_adjust(lay, v0, direct(Y), phase_sd=psd, variable_sd=[vsd], max_iterations=30)
        assert r.status == "converged"
        err.append(r.x - X)
        sd.append(r.sd)
        th_err.append(r.theta - th)
        th_sd.append(r.theta_sd)
    err, sd = np.array(err), np.array(sd)
    ratio = np.sqrt(np.mean(err**2, axis=(0, 1))) / np.mean(sd, axis=(0, 1))
    np.testing.assert_allclose(ratio, 1.0, atol=0.25)
    free = np.arange(F) != fixed
    th_err, th_sd = np.array(th_err)[:, free], np.array(th_sd)[:, free]
    assert np.sqrt(np.mean(th_err**2)) / np.mean(th_sd) == pytest.approx(1.0, abs=0.25)
    assert np.mean(sd[:, :, :2]) < SIG


def test_sequence_adjust_period_timing():
    rng = np.random.default_rng(12)
    T, fixed = 1.08, F // 2
    th_true = 0.3 + (T_S - T_S[fixed]) / T
    X = truth(th_true)
    Y = X + SIG * rng.standard_normal(X.shape)
    lay = SequenceLayout(
        ("a", "b", "c"), ("a", "b"), K, 0.3 + (T_S - T_S[fixed]) / 1.1, timing="period", fps=FPS
    )
    v0 = lay.pack(fit_series(lay.theta0, Y[:, :2], K).coefficients, Y[:, 2:], 1.1)
    r = sequence_adjust(lay, v0, direct(Y), phase_sd=0.5)
    assert r.status == "converged"
    assert r.period_s == pytest.approx(T, rel=0.005)
    assert abs(r.period_s - T) < 4 * r.period_sd
    assert r.period_sd < 0.005 * T
    np.testing.assert_allclose(r.coefficients, COEF, atol=0.006)
    assert r.theta[fixed] == 0.3 and r.theta_sd[fixed] == 0.0
    np.testing.assert_allclose(np.diff(r.theta), 1.0 / (FPS * r.period_s), rtol=1e-12)
    assert r.theta_sd[0] > r.theta_sd[fixed + 1] > 0


def test_sequence_adjust_fixed_timing_is_linear_least_squares():
    """θ given, one cyclic DOF: the adjustment is fit_series, its σ of the state B·K_c·Bᵀ."""
    rng = np.random.default_rng(13)
    th = T_S / 1.08
    y = basis(th, K) @ COEF[0] + SIG * rng.standard_normal(F)

    def evaluate(X):
        e = y - X[:, 0]
        return [
            NormalBlock(np.eye(1) / SIG**2, e[t : t + 1] / SIG**2, e[t] ** 2 / SIG**2, e[t] ** 2 / SIG**2, 1)
            for t in range(F)
        ]

    lay = SequenceLayout(("a",), ("a",), K, th, timing="fixed", fps=FPS)
    r = sequence_adjust(lay, np.zeros(lay.u), evaluate)
    fit = fit_series(th, y, K)
    assert r.status == "converged"
    np.testing.assert_allclose(r.coefficients[0], fit.coefficients[0], atol=1e-8)
    assert r.redundancy == F - 7
    B = basis(th, K)
    np.testing.assert_allclose(
        r.sd[:, 0], np.sqrt(np.einsum("ij,jk,ik->i", B, fit.covariance[0], B)), rtol=1e-6
    )
    np.testing.assert_array_equal(r.theta, th)
    np.testing.assert_array_equal(r.theta_sd, 0.0)


def test_sequence_adjust_frame_without_observations():
    rng = np.random.default_rng(14)
    th = T_S / 1.08
    X = truth(th)
    Y = X + SIG * rng.standard_normal(X.shape)
    lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th, fps=FPS)
    v0 = lay.pack(COEF, Y[:, 2:], th)
    r = sequence_adjust(lay, v0, direct(Y, missing={40}), phase_sd=0.5, variable_sd=None)
    assert r.status == "rank_defect"
    assert r.undetermined == ("c@40",)
    assert np.all(np.isnan(r.sd[40]))
    assert np.all(np.isfinite(r.sd[39])) and np.all(np.isfinite(r.sd[41]))
    assert r.frame_blocks[40] is None
    # a weak smoothness condition of the variable DOF bridges the gap
    r2 = sequence_adjust(lay, v0, direct(Y, missing={40}), phase_sd=0.5, variable_sd=[1.0])
    assert r2.status == "converged"
    assert r2.undetermined == ()
    assert np.all(np.isfinite(r2.sd[40]))
    assert abs(r2.x[40, 2] - X[40, 2]) < 4 * r2.sd[40, 2]
    assert r2.sd[40, 2] > r2.sd[39, 2]
    # the cyclic DOFs of the empty frame follow from the motion model and the phase condition
    assert np.all(np.abs(r2.x[40, :2] - X[40, :2]) < 4 * r2.sd[40, :2])


def test_sequence_adjust_errors():
    th = T_S / 1.08
    lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, th, fps=FPS)
    Y = truth(th)
    v0 = lay.pack(COEF, Y[:, 2:], th)
    with pytest.raises(InputError, match="v0"):
        sequence_adjust(lay, v0[:-1], direct(Y))
    with pytest.raises(InputError, match="v0"):
        sequence_adjust(lay, v0[None], direct(Y))
    with pytest.raises(InputError, match="frames"):
        sequence_adjust(lay, v0, lambda X: direct(Y)(X)[:-1])


def _cameras(Y, bias, missing=()):
    """evaluate(X): cameras each observe the cyclic DOF with σ = SIG and a bias of their own."""
    from gaitfit.estimation import RowBlock

    def evaluate(X):
        out = []
        for t in range(F):
            rows = [RowBlock(np.array([0]), np.ones((1, 1)), np.array([Y[k, t] + bias[k] - X[t, 0]]),
                             np.array([SIG]), "contour", np.array([k]))
                    for k in range(len(bias)) if (t, k) not in missing]  # fmt: skip
            out.append(normal_block(rows, 1))
        return out

    return evaluate


def test_camera_jackknife_is_the_solution_without_each_camera():
    """Rows linear in the unknowns: one step without camera k is the adjustment without camera k."""
    from gaitfit.motion.sequence import camera_jackknife

    rng = np.random.default_rng(15)
    th = T_S / 1.08
    y = basis(th, K) @ COEF[0]
    bias = np.array([0.03, 0.01, 0.04, 0.0])  # their mean, 0.02, an error of every frame
    Y = y + SIG * rng.standard_normal((4, F))
    lay = SequenceLayout(("a",), ("a",), K, th, timing="fixed", fps=FPS)
    r = sequence_adjust(lay, np.zeros(lay.u), _cameras(Y, bias))
    jk = camera_jackknife(lay, r, phase_sd=None)
    assert jk.cameras == (0, 1, 2, 3) and jk.skipped == ()
    for k in range(4):
        keep = [j for j in range(4) if j != k]
        alone = sequence_adjust(lay, np.zeros(lay.u), _cameras(Y[keep], bias[keep]))
        np.testing.assert_allclose(r.x[:, 0] + jk.deltas[k][:, 0], alone.x[:, 0], atol=1e-10)
    X = np.stack([r.x[:, 0] + jk.deltas[k][:, 0] for k in range(4)])
    np.testing.assert_allclose(jk.sd[:, 0], np.sqrt(0.75 * np.sum((X - X.mean(0)) ** 2, axis=0)))
    # the mean of the views' biases is an error common to all frames: the rows' σ̂ do not show it,
    # the scatter of the solutions without each camera does (sample σ of the biases / √4 = 0.009)
    err = r.x[:, 0] - y
    assert np.mean(np.abs(err) <= 3 * r.sd[:, 0]) < 0.5
    total = np.sqrt(r.sd[:, 0] ** 2 + jk.sd[:, 0] ** 2)
    assert np.mean(np.abs(err) <= 3 * total) > 0.9
    # with two cameras there is no scatter to speak of
    two = sequence_adjust(lay, np.zeros(lay.u), _cameras(Y[:2], bias[:2]))
    assert camera_jackknife(lay, two, phase_sd=None) is None


def test_normal_block_without_a_group_is_the_block_of_the_other_rows():
    from gaitfit.estimation import RowBlock

    rng = np.random.default_rng(16)
    groups = np.array([0, 1, 1, 2, 0])
    J5, r5, J2, r2 = rng.normal(size=(5, 2)), rng.normal(size=5), rng.normal(size=(2, 1)), rng.normal(size=2)
    rows = [RowBlock(np.array([0, 2]), J5, r5, np.full(5, 0.5), "contour", groups),
            RowBlock(np.array([1]), J2, r2, np.ones(2), "floor")]  # fmt: skip
    nb = normal_block(rows, 3)
    for g in (0, 1, 2):
        m = rows[0].group != g
        c = rows[0]
        rest = [RowBlock(c.cols, c.J[m], c.r[m], c.sigma[m], "contour", c.group[m]), rows[1]]
        ref = normal_block(rest, 3)
        np.testing.assert_allclose(nb.without(g).N, ref.N, atol=1e-12)
        np.testing.assert_allclose(nb.without(g).b, ref.b, atol=1e-12)
    assert nb.without(7) is nb
