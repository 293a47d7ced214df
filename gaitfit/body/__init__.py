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
    builtin_model_path,
    load_model,
    parse_model,
)

LEG_DOFS = (
    "pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_rz",
    "hip_flex_l", "hip_add_l", "knee_flex_l", "ankle_flex_l",
    "hip_flex_r", "hip_add_r", "knee_flex_r", "ankle_flex_r",
)  # fmt: skip

__all__ = [
    "LEG_DOFS",
    "BodyModel",
    "Bone",
    "Coordinate",
    "Dof",
    "Landmark",
    "LandmarkJacobian",
    "LimitViolation",
    "Operation",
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
