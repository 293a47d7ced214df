"""Elementary homogeneous transforms and their derivatives (app. D)."""

from gaitfit.geometry.transforms import (
    OPERATIONS,
    elementary,
    elementary_derivative,
    elementary_inverse,
    elementary_inverse_derivative,
    invert_rigid,
    to_homogeneous,
    transform_points,
)

__all__ = [
    "OPERATIONS",
    "elementary",
    "elementary_derivative",
    "elementary_inverse",
    "elementary_inverse_derivative",
    "invert_rigid",
    "to_homogeneous",
    "transform_points",
]
