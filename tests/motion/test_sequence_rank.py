"""A coefficient the frames do not determine: named, and no σ for the DOFs it moves."""

from __future__ import annotations

import numpy as np

from gaitfit.estimation import NormalBlock
from gaitfit.motion import SequenceLayout, sequence_adjust

SIG = 0.01


def test_undetermined_coefficients_leave_only_the_dofs_they_move_without_sigma():
    F = 12
    theta = np.arange(F) / 4.0  # four distinct phases cannot determine 2·3 + 1 coefficients
    lay = SequenceLayout(("a", "b", "c"), ("a", "b"), 3, theta, timing="fixed", fps=25.0)
    rng = np.random.default_rng(0)
    Y = rng.normal(0.0, SIG, (F, 3))

    def evaluate(X):
        out = []
        for t in range(F):
            e = Y[t] - X[t]
            c = float(e @ e) / SIG**2
            out.append(NormalBlock(np.eye(3) / SIG**2, e / SIG**2, c, c, 3))
        return out

    v0 = lay.pack(np.zeros((2, lay.n_basis)), np.zeros((F, 1)))
    res = sequence_adjust(lay, v0, evaluate, variable_sd=None, max_iterations=3)
    assert res.status == "rank_defect"
    assert any(u.startswith("c[a].") for u in res.undetermined)
    assert any(u.startswith("c[b].") for u in res.undetermined)
    assert np.all(np.isnan(res.sd[:, :2]))  # the cyclic DOFs: no σ
    assert np.all(np.isfinite(res.sd[:, 2]))  # the sequence-variable one is untouched
    np.testing.assert_allclose(res.sd[:, 2], SIG * res.sigma0, rtol=1e-6)


def test_a_series_without_observations_does_not_take_the_others_sigma():
    F = 40
    theta = np.arange(F) / 20.0  # two cycles: every series is determined if observed
    lay = SequenceLayout(("a", "b", "c"), ("a", "b"), 2, theta, timing="fixed", fps=25.0)
    rng = np.random.default_rng(1)
    Y = rng.normal(0.0, SIG, (F, 3))
    W = np.diag([1.0, 0.0, 1.0]) / SIG**2  # "b" is never observed

    def evaluate(X):
        out = []
        for t in range(F):
            e = (Y[t] - X[t]) * [1.0, 0.0, 1.0]
            c = float(e @ e) / SIG**2
            out.append(NormalBlock(W, W @ (Y[t] - X[t]), c, c, 2))
        return out

    v0 = lay.pack(np.zeros((2, lay.n_basis)), np.zeros((F, 1)))
    res = sequence_adjust(lay, v0, evaluate, variable_sd=None, max_iterations=3)
    assert res.status == "rank_defect"
    assert {u.split(".")[0] for u in res.undetermined} == {"c[b]"}
    assert np.all(np.isnan(res.sd[:, 1]))
    assert np.all(np.isfinite(res.sd[:, [0, 2]]))
