"""Observation rows and weighted least-squares adjustment (Calow 2005, ch. 2.2.3, 6, app. B, C, F).

This package knows nothing about bodies or cameras: callers linearise their models into
:class:`RowBlock` objects and :func:`adjust` estimates the state with σ̂0, covariance and rank
information. Every adjustment — :func:`adjust` on dense or sparse rows, and the motion model's sequence
adjustment on the arrowhead solver of :mod:`~gaitfit.estimation.arrow` — runs on the one damped
Gauss–Newton engine of :mod:`~gaitfit.estimation.engine` and returns an :class:`EstimationResult`.
"""

from gaitfit.estimation.adjustment import AdjustmentResult, adjust
from gaitfit.estimation.engine import EstimationResult, Status
from gaitfit.estimation.normal import NormalBlock, normal_block, robust_scale
from gaitfit.estimation.numdiff import central_difference, check_jacobian
from gaitfit.estimation.observations import (
    RowBlock,
    contour_rows,
    distance_rows,
    linear_rows,
    point2d_row_blocks,
    point2d_rows,
    point3d_rows,
    prior_rows,
)

__all__ = [
    "AdjustmentResult",
    "EstimationResult",
    "NormalBlock",
    "RowBlock",
    "Status",
    "adjust",
    "central_difference",
    "check_jacobian",
    "contour_rows",
    "distance_rows",
    "linear_rows",
    "normal_block",
    "point2d_row_blocks",
    "point2d_rows",
    "point3d_rows",
    "prior_rows",
    "robust_scale",
]
