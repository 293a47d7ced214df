"""Observation rows and weighted least-squares adjustment (Calow 2005, ch. 2.2.3, 6, app. B, C, F).

This package knows nothing about bodies or cameras: callers linearise their models into
:class:`RowBlock` objects and :func:`adjust` estimates the state with σ̂0, covariance and rank
information.
"""

from gaitfit.estimation.adjustment import AdjustmentResult, Status, adjust
from gaitfit.estimation.normal import NormalBlock, normal_block, robust_scale
from gaitfit.estimation.numdiff import central_difference, check_jacobian
from gaitfit.estimation.observations import (
    RowBlock,
    contour_rows,
    distance_rows,
    linear_rows,
    point2d_rows,
    point3d_rows,
    prior_rows,
)

__all__ = [
    "AdjustmentResult",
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
    "point2d_rows",
    "point3d_rows",
    "prior_rows",
    "robust_scale",
]
