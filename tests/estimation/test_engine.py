"""One engine, one meaning of "converged": adjust and sequence_adjust on the same problems.

The motion model's fixed-timing layout is linear in its unknowns, so the same observations can be
posed as rows (``adjust``, dense normal equations) and as each frame's normal equations
(``sequence_adjust``, arrowhead system): both must return an ``EstimationResult`` with the same
status, rank information, σ̂0 and redundancy, and the same solution.
"""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.estimation import EstimationResult, NormalBlock, RowBlock, adjust
from gaitfit.estimation.engine import column_scales, conclusion, gauss_newton, undetermined_mask
from gaitfit.motion import SequenceLayout, sequence_adjust

SIG = 0.01


def problem(F: int, theta: np.ndarray, K: int = 2, seed: int = 0):
    lay = SequenceLayout(("a", "b", "c"), ("a", "b"), K, theta, timing="fixed", fps=25.0)
    Y = np.random.default_rng(seed).normal(0.0, SIG, (F, 3)) + [0.3, -0.2, 0.1]
    v0 = lay.pack(np.zeros((2, lay.n_basis)), np.zeros((F, 1)))
    return lay, Y, v0


def as_frames(Y):
    def evaluate(X):
        out = []
        for t in range(Y.shape[0]):
            e = Y[t] - X[t]
            c = float(e @ e) / SIG**2
            out.append(NormalBlock(np.eye(3) / SIG**2, e / SIG**2, c, c, 3))
        return out

    return evaluate


def as_rows(lay, Y):
    def evaluate(v):
        X = lay.states(v)
        blocks = []
        for t in range(lay.n_frames):
            cols, M = lay.frame_map(v, t)
            blocks.append(RowBlock(cols, M, Y[t] - X[t], np.full(3, SIG), "frame"))
        return blocks

    return evaluate


def both(lay, Y, v0, **kw):
    rows = adjust(as_rows(lay, Y), v0, lay.names, sparse=False, **kw)
    seq = sequence_adjust(lay, v0, as_frames(Y), phase_sd=None, variable_sd=None, **kw)
    return rows, seq


def test_the_same_linear_problem_posed_both_ways_gives_the_same_result():
    F = 30
    lay, Y, v0 = problem(F, np.arange(F) / 15.0)
    rows, seq = both(lay, Y, v0, max_iterations=20)
    for r in (rows, seq):
        assert isinstance(r, EstimationResult)
        assert r.status == "converged" and r.success, r.message
        assert r.message.startswith("converged after")
        assert r.rank_defect == 0 and r.undetermined == ()
    assert rows.n_unknowns == seq.n_unknowns == lay.u
    assert rows.rank == seq.rank == lay.u
    assert rows.n_observations == seq.n_observations == 3 * F
    assert rows.redundancy == seq.redundancy == 3 * F - lay.u
    np.testing.assert_allclose(seq.v, rows.x, rtol=0, atol=1e-9)
    assert seq.sigma0 == pytest.approx(rows.sigma0, rel=1e-6)
    assert seq.cost == pytest.approx(rows.cost, rel=1e-6)
    own = [rows.index_of(f"c@{t}") for t in range(F)]  # the sequence-variable DOF's σ̂ per frame
    np.testing.assert_allclose(seq.sd[:, 2], rows.sd[own], rtol=1e-6)


def test_a_rank_defect_is_named_alike_by_both():
    F = 12
    lay, Y, v0 = problem(F, np.arange(F) / 4.0 + 0.1, K=3)  # four distinct phases for 7 coefficients
    rows, seq = both(lay, Y, v0, max_iterations=5)
    for r in (rows, seq):
        assert r.status == "rank_defect" and not r.success
        assert r.message.startswith(f"rank defect {r.rank_defect}:")
    assert rows.rank_defect == seq.rank_defect == 2 * (7 - 4)
    assert set(rows.undetermined) == set(seq.undetermined)
    assert {u.split(".")[0] for u in seq.undetermined} == {"c[a]", "c[b]"}


def test_max_iterations_means_the_same_for_both():
    F = 30
    lay, Y, v0 = problem(F, np.arange(F) / 15.0)
    rows, seq = both(lay, Y, v0, max_iterations=1, mu0=10.0)  # a heavily damped first step
    for r in (rows, seq):
        assert r.status == "max_iterations" and r.iterations == 1
        assert r.message.startswith("not converged after 1 iterations")


def test_a_gradient_that_points_the_wrong_way_is_diverged_for_both():
    """No damped step lowers the cost although the linear model predicts a decrease."""
    F = 30
    lay, Y, v0 = problem(F, np.arange(F) / 15.0)

    def wrong_frames(X):
        return [NormalBlock(nb.N, -nb.b, nb.cost, nb.wss, nb.n_rows) for nb in as_frames(Y)(X)]

    def wrong_rows(v):
        return [RowBlock(b.cols, -b.J, b.r, b.sigma, b.kind) for b in as_rows(lay, Y)(v)]

    rows = adjust(wrong_rows, v0, lay.names, sparse=False)
    seq = sequence_adjust(lay, v0, wrong_frames, phase_sd=None, variable_sd=None)
    for r in (rows, seq):
        assert r.status == "diverged", r.message
        assert "check the Jacobians" in r.message and r.iterations == 1


def test_column_scales_and_undetermined_mask():
    np.testing.assert_allclose(column_scales(np.array([4.0, 0.0, -1.0, 9.0])), [2.0, 1.0, 1.0, 3.0])
    null = np.array([[1.0], [0.0], [0.05]])
    np.testing.assert_array_equal(undetermined_mask(null), [True, False, False])
    assert undetermined_mask(np.zeros((3, 0))).tolist() == [False] * 3


class _Quadratic:
    """cost(x) = |x − 3|², exact normal equations; counts the linearisations."""

    def __init__(self):
        self.calls = 0

    def linearise(self, x):
        self.calls += 1
        return x

    def normal_equations(self, x):
        r = 3.0 - x

        class Normal:
            cost = float(r @ r)

            def step(self, mu):
                return r / (1.0 + mu)

            def predicted_decrease(self):
                return float(r @ r)

        return Normal()

    def trial_cost(self, x, normal):
        return float((3.0 - x) @ (3.0 - x))

    def apply(self, x, dx):
        return x + dx

    def small_step(self, x, dx, x_new):
        return bool(np.all(np.abs(dx) <= 1e-12))

    def next_phase(self):
        return False


def test_engine_run_and_conclusion():
    p = _Quadratic()
    run = gauss_newton(p, np.zeros(2), max_iterations=20)
    assert run.status == "converged" and run.note == ""
    np.testing.assert_allclose(run.x, 3.0)
    assert p.calls == run.iterations + 1  # one trial per iteration, all accepted, plus the start
    status, message = conclusion(run, 0, (), 1.0, 5)
    assert (
        status == "converged"
        and message == f"converged after {run.iterations} iterations: σ̂0 = 1 (redundancy 5)"
    )
    assert conclusion(run, 1, ("q",), 1.0, 5)[0] == "rank_defect"
