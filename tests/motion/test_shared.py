"""Parameters common to all frames (segment lengths) as global unknowns of the sequence adjustment."""

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.estimation import NormalBlock
from gaitfit.motion import SequenceLayout, basis, sequence_adjust

F, K, FPS, SIG = 40, 2, 25.0, 0.02
COEF = np.array([[0.1, 0.3, 0.1, 0.05, 0.02], [0.5, -0.2, 0.2, 0.0, 0.05]])
T_S = np.arange(F) / FPS
P_TRUE = np.array([0.45, 0.40])


def layout(timing="phase", shared=("thigh", "shank"), theta=None, aperiodic=False):
    th = T_S / 1.08 if theta is None else theta
    return SequenceLayout(
        ("a", "b", "c"), ("a", "b"), K, th, timing=timing, fps=FPS, shared=shared, aperiodic=aperiodic
    )


def observe(z):
    """Observations g(x, p) of one frame and ∂g/∂(x, p): the shared p only through products with x."""
    a, b, c, p0, p1 = z
    g = np.array([a, b, c, p0 * np.cos(a) + p1 * np.cos(a + b), p0 * np.sin(a) + p1 * np.sin(a + b) + c])
    J = np.zeros((5, 5))
    J[0, 0] = J[1, 1] = J[2, 2] = 1.0
    J[3] = [-p0 * np.sin(a) - p1 * np.sin(a + b), -p1 * np.sin(a + b), 0.0, np.cos(a), np.cos(a + b)]
    J[4] = [p0 * np.cos(a) + p1 * np.cos(a + b), p1 * np.cos(a + b), 1.0, np.sin(a), np.sin(a + b)]
    return g, J


def evaluator(Y, n_shared=2, p_fixed=None):
    def evaluate(Z):
        out = []
        for t in range(F):
            z = Z[t] if p_fixed is None else np.concatenate([Z[t], p_fixed])
            g, J = observe(z)
            J = J[:, : 3 + n_shared]
            e = Y[t] - g
            c = float(e @ e) / SIG**2
            out.append(NormalBlock(J.T @ J / SIG**2, J.T @ e / SIG**2, c, c, 5))
        return out

    return evaluate


def truth_states(th):
    X = np.zeros((F, 3))
    X[:, 0] = basis(th, K) @ COEF[0]
    X[:, 1] = basis(th, K) @ COEF[1]
    X[:, 2] = 0.02 * np.sin(2 * np.pi * T_S / 2.0)
    return X


def observations(X, rng):
    Y = np.array([observe(np.concatenate([x, P_TRUE]))[0] for x in X])
    return Y + SIG * rng.standard_normal(Y.shape)


@pytest.mark.parametrize("timing", ["phase", "period", "fixed"])
@pytest.mark.parametrize("aperiodic", [False, True])
def test_frame_map_with_shared_matches_central_differences(timing, aperiodic):
    rng = np.random.default_rng(0)
    lay = layout(timing, aperiodic=aperiodic)
    assert lay.n_state == 5 and lay.n_shared == 2
    assert lay.names[-2:] == ("thigh", "shank")
    assert [lay.frame_of_unknown(j) for j in range(lay.u - 2, lay.u)] == [None, None]
    np.testing.assert_array_equal(lay.global_index()[-2:], [lay.u - 2, lay.u - 1])
    tim = {"phase": lay.theta0 + rng.uniform(-0.02, 0.02, F), "period": 1.1, "fixed": None}[timing]
    corr = rng.normal(size=(F, 2)) * 0.01 if aperiodic else None
    v = lay.pack(rng.normal(size=(2, lay.n_basis)), rng.normal(size=(F, 1)), tim, corr, P_TRUE)
    np.testing.assert_array_equal(lay.shared_values(v), P_TRUE)
    Z = lay.frame_states(v)
    np.testing.assert_array_equal(Z[:, :3], lay.states(v))
    np.testing.assert_array_equal(Z[:, 3:], np.tile(P_TRUE, (F, 1)))
    if timing == "period":
        assert lay.period_s(v) == 1.1
    h = 1e-6
    J = np.empty((F, lay.n_state, lay.u))
    for j in range(lay.u):
        dv = np.zeros(lay.u)
        dv[j] = h
        J[:, :, j] = (lay.frame_states(v + dv) - lay.frame_states(v - dv)) / (2 * h)
    for t in (0, 7, F - 1):
        cols, M = lay.frame_map(v, t)
        assert M.shape == (lay.n_state, cols.size)
        np.testing.assert_allclose(M, J[t][:, cols], atol=1e-6)
        others = np.setdiff1d(np.arange(lay.u), cols)
        np.testing.assert_allclose(J[t][:, others], 0.0, atol=1e-8)


def test_layout_shared_errors():
    with pytest.raises(InputError, match="shared"):
        layout(shared=("a",))
    with pytest.raises(InputError, match="shared"):
        layout(shared=("thigh", "thigh"))
    lay = layout()
    with pytest.raises(InputError, match="shared"):
        lay.pack(COEF, np.zeros((F, 1)), lay.theta0)  # the shared values are required
    with pytest.raises(InputError, match="shared"):
        layout(shared=()).pack(COEF, np.zeros((F, 1)), lay.theta0, shared=[0.4])
    v = lay.pack(COEF, np.zeros((F, 1)), lay.theta0, shared=P_TRUE)
    with pytest.raises(InputError, match="shared_prior"):
        sequence_adjust(lay, v, evaluator(np.zeros((F, 5))), shared_prior=(P_TRUE, [0.1, 0.0]))
    with pytest.raises(InputError, match="shared_prior"):
        sequence_adjust(lay, v, evaluator(np.zeros((F, 5))), shared_prior=([0.4], [0.1]))


def test_shared_parameters_recovered():
    rng = np.random.default_rng(1)
    th = T_S / 1.08
    X = truth_states(th)
    Y = observations(X, rng)
    lay = layout(theta=th)
    p0 = P_TRUE + np.array([0.06, -0.04])  # the start (e.g. the shape fit) is 4–6 cm off
    v0 = lay.pack(COEF, X[:, 2:], th, shared=p0)
    r = sequence_adjust(
        lay, v0, evaluator(Y), phase_sd=0.5, variable_sd=[1.0], shared_prior=(p0, 0.1), max_iterations=30
    )
    assert r.status == "converged"
    assert r.undetermined == ()
    assert r.shared.shape == (2,) and r.shared_sd.shape == (2,)
    assert np.all(r.shared_sd > 0) and np.all(r.shared_sd < 0.01)
    assert np.all(np.abs(r.shared - P_TRUE) < 4 * r.shared_sd)
    assert np.max(np.abs(r.x - X) / r.sd) < 4.5
    # holding p at the wrong start instead biases the states; holding it at the truth gives
    # smaller σ̂ than estimating it (its uncertainty reaches every state)
    lf = layout(theta=th, shared=())
    vf = lf.pack(COEF, X[:, 2:], th)
    held = sequence_adjust(lf, vf, evaluator(Y, 0, p0), phase_sd=0.5, variable_sd=[1.0], max_iterations=30)
    assert np.sqrt(np.mean((held.x - X) ** 2)) > 1.5 * np.sqrt(np.mean((r.x - X) ** 2))
    exact = sequence_adjust(
        lf, vf, evaluator(Y, 0, P_TRUE), phase_sd=0.5, variable_sd=[1.0], max_iterations=30
    )
    assert np.all(np.mean(exact.sd, axis=0) < np.mean(r.sd, axis=0))
    # the prior's row is counted as an observation
    assert r.n_observations == 5 * F + 2 * (F - 2) + 2  # frames, θ and c smoothness, prior
    assert r.redundancy == r.n_observations - lay.u


def test_shared_parameter_held_by_its_prior_alone():
    """A shared parameter no frame observes takes its prior's value and σ, and is not undetermined."""
    rng = np.random.default_rng(2)
    th = T_S / 1.08
    X = truth_states(th)
    Y = observations(X, rng)
    lay = layout(theta=th, shared=("thigh", "shank", "foot"))

    def evaluate(Z):
        blocks = evaluator(Y)(Z[:, :5])
        out = []
        for nb in blocks:
            N = np.zeros((6, 6))
            N[:5, :5] = nb.N
            out.append(NormalBlock(N, np.append(nb.b, 0.0), nb.cost, nb.wss, nb.n_rows))
        return out

    p0 = np.append(P_TRUE, 0.25)
    v0 = lay.pack(COEF, X[:, 2:], th, shared=p0)
    r = sequence_adjust(
        lay, v0, evaluate, phase_sd=0.5, variable_sd=[1.0], shared_prior=(p0, [0.1, 0.1, 0.02]),
        max_iterations=30,
    )  # fmt: skip
    assert r.undetermined == ()
    assert r.shared[2] == pytest.approx(0.25, abs=1e-12)
    assert r.shared_sd[2] == pytest.approx(0.02 * r.sigma0, rel=1e-6)
    # without the prior the unobserved parameter is named
    r2 = sequence_adjust(lay, v0, evaluate, phase_sd=0.5, variable_sd=[1.0], max_iterations=3)
    assert "foot" in r2.undetermined and np.isnan(r2.shared_sd[2])


def test_shared_sd_matches_monte_carlo():
    rng = np.random.default_rng(3)
    th = T_S / 1.08
    X = truth_states(th)
    lay = layout(theta=th)
    err, sd = [], []
    for _ in range(30):
        Y = observations(X, rng)
        v0 = lay.pack(COEF, X[:, 2:], th, shared=P_TRUE)
        r = sequence_adjust(lay, v0, evaluator(Y), phase_sd=0.5, variable_sd=[1.0], max_iterations=30)
        assert r.status == "converged"
        err.append(r.shared - P_TRUE)
        sd.append(r.shared_sd)
    ratio = np.sqrt(np.mean(np.square(err), axis=0)) / np.mean(sd, axis=0)
    np.testing.assert_allclose(ratio, 1.0, atol=0.3)
