"""Skeleton models: description files, forward kinematics, automatic Jacobian (ch. 3, app. E)."""

from gaitfit.body.anthropometry import (
    LimitViolation,
    clamp_to_limits,
    lengths_from_height,
    limit_violations,
)
from gaitfit.body.kinematics import (
    LandmarkJacobian,
    bone_jacobians,
    bone_transforms,
    landmark_jacobian,
    landmark_positions,
    point_jacobian,
)
from gaitfit.body.model import (
    BodyModel,
    Bone,
    Coordinate,
    Dof,
    Landmark,
    Operation,
    PigChannel,
    builtin_model_path,
    load_model,
    parse_model,
)

__all__ = [
    "BodyModel",
    "Bone",
    "Coordinate",
    "Dof",
    "Landmark",
    "LandmarkJacobian",
    "LimitViolation",
    "Operation",
    "PigChannel",
    "bone_jacobians",
    "bone_transforms",
    "builtin_model_path",
    "clamp_to_limits",
    "landmark_jacobian",
    "landmark_positions",
    "lengths_from_height",
    "limit_violations",
    "load_model",
    "parse_model",
    "point_jacobian",
]
