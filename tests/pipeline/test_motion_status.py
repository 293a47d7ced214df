"""A motion-model window's status in fit.json: a diverged adjustment is not convergence."""

from __future__ import annotations

from types import SimpleNamespace

from gaitfit.pipeline.motion_stage import window_status


def _seq(status: str, message: str = "") -> SimpleNamespace:
    return SimpleNamespace(status=status, message=message)


def test_a_diverged_adjustment_is_not_converged_even_when_the_rounds_settled():
    why = "no damped step lowers the cost; the Gauss–Newton step predicts 3e-2"
    status, converged = window_status(_seq("diverged", why), True, 2)
    assert status == f"diverged: {why}" and converged is False


def test_the_rounds_decide_otherwise_and_a_rank_defect_comes_first():
    assert window_status(_seq("converged"), True, 2) == ("converged", True)
    assert window_status(_seq("max_iterations"), True, 3) == ("converged", True)  # 2 steps a round
    assert window_status(_seq("converged"), False, 6) == ("not converged after 6 rounds", False)
    assert window_status(_seq("rank_defect"), True, 2) == ("rank defect", True)
