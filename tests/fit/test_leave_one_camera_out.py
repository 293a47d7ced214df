"""The shape fit's jackknife: the lengths without each camera's rows, one Gauss–Newton step."""

from __future__ import annotations

import numpy as np

from gaitfit.estimation import RowBlock
from gaitfit.fit.shape_fit import _leave_one_camera_out


def test_one_step_without_a_camera_is_the_least_squares_solution_without_it():
    rng = np.random.default_rng(0)
    u, truth = 5, np.array([0.1, -0.2, 0.4, 0.36, 0.41])  # two states, then three "lengths"
    J = rng.normal(size=(4, 30, u))
    bias = np.array([0.0, 0.05, -0.03, 0.02])
    y = np.einsum("kij,j->ki", J, truth) + bias[:, None] + 0.01 * rng.normal(size=(4, 30))
    x_hat = np.linalg.lstsq(J.reshape(-1, u), y.reshape(-1), rcond=None)[0]  # the solution of all rows
    blocks = [RowBlock(np.arange(u), J[k], y[k] - J[k] @ x_hat, np.full(30, 0.01), "contour", np.full(30, k))
              for k in range(4)]  # fmt: skip
    out = _leave_one_camera_out(blocks, u, robust=False, cols=np.array([2, 3, 4]), li=np.array([0, 2, 3]),
                                n_lengths=5)  # fmt: skip
    assert sorted(out) == [0, 1, 2, 3]
    for k in range(4):
        keep = [j for j in range(4) if j != k]
        alone = np.linalg.lstsq(J[keep].reshape(-1, u), y[keep].reshape(-1), rcond=None)[0]
        np.testing.assert_allclose(out[k][[0, 2, 3]], (alone - x_hat)[2:], atol=1e-9)
        assert out[k][1] == 0.0 and out[k][4] == 0.0  # lengths not estimated
    assert _leave_one_camera_out(blocks[:2], u, False, np.array([2]), np.array([0]), 5) == {}
