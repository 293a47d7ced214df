"""Settings of the contour fit (per frame, shape fit, the motion model's rows) (R6.3, R7.1, ch. 10).

One frozen :class:`ContourFitSettings` travels through every stage of the contour fit: the model
contours' sampling, the search rays, visibility, robust weights, the outer loop's rounds and
tolerances, the keypoint rows' weight and the floor condition.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from gaitfit.fit.keypoints import KeypointFitSettings

__all__ = ["DEFAULT_SETTINGS", "ContourFitSettings", "keypoint_rows_settings"]


@dataclass(frozen=True)
class ContourFitSettings:
    """Settings of the contour fit (per frame, and the shape fit's correspondences and rows).

    Attributes
    ----------
    n_per_line : int
        Points per cone generator line and foot contour.
    sigma_px : float
        A-priori σ of a contour distance a_i (px) (6.10).
    radius_px, step_px : float
        Search-ray half length R and sampling step (px), :func:`gaitfit.image.search_edges`.
    use_feet : bool
        Add the foot templates (R4.5); False reproduces the cones-only model of ch. 10.1.
    method : {"exact", "calow"}
        Cone outline method.
    hip_zone : float
        Thigh points with u below this are left out (ch. 10.2, R7.6); 0 keeps them.
    visibility : bool
        Drop occluded points with the index buffer of the fitting model (R5.5).
    robust : {"huber", "tukey", None}
        Robust re-weighting of the contour rows (R2.6).
    max_rounds : int
        Outer rounds of correspondence search + adjustment.
    max_iterations : int
        Gauss–Newton iterations per adjustment (fixed edge points).
    tol_rad, tol_m : float
        Convergence of the outer loop: largest change of a rotation (rad) and of a translation
        (m) between two rounds …
    converge_sd : float
        … or, if larger, this many standard deviations σ̂ of the DOF.
    max_condition : float
        Singular values of the column-scaled normal matrix below 1/max_condition of the largest
        count as zero; the DOFs of those directions are reported as undetermined (app. B).
    keypoint_weight : float
        Keypoint rows (when keypoints are given) use σ = ``keypoints.sigma_px / √(c·weight)``.
    keypoints : KeypointFitSettings
        Settings of the keypoint rows.
    floor_sd_m : float or None
        σ (m) of the floor condition :func:`gaitfit.fit.contour_rows.floor_contact_rows`
        (walking: a foot is always on the floor); None leaves it out.
    sole_one_sided_px : float or None
        The soles are observed one-sidedly: a sole edge found more than this far *inside* the
        model's sole (a_i < −value) is dropped, an edge outside still pulls. Shadow suppression
        removes shoe pixels near the floor (the sole's lit side reads as shadowed floor), never
        adds them, and removes more at the end of the foot that faces the light: with two-sided
        sole edges the ankle fitted 4.6° too plantarflexed walking away from the light, 1° towards
        it. None: two-sided.
    """

    n_per_line: int = 12
    sigma_px: float = 1.0
    radius_px: float = 10.0
    step_px: float = 0.5
    use_feet: bool = True
    method: str = "exact"
    hip_zone: float = 0.3
    visibility: bool = True
    robust: Literal["huber", "tukey"] | None = "huber"
    max_rounds: int = 8
    max_iterations: int = 3
    tol_rad: float = 3e-3
    tol_m: float = 1e-3
    max_condition: float = 1e4
    keypoint_weight: float = 1.0
    keypoints: KeypointFitSettings = field(default_factory=KeypointFitSettings)
    floor_sd_m: float | None = None
    converge_sd: float = 1.0
    sole_one_sided_px: float | None = 0.0


#: The default settings (a frozen instance, the functions' default argument).
DEFAULT_SETTINGS = ContourFitSettings()


def keypoint_rows_settings(settings: ContourFitSettings) -> KeypointFitSettings:
    """The keypoint settings of the contour fit's keypoint rows: σ = σ_px / √``keypoint_weight``."""
    kp = settings.keypoints
    if settings.keypoint_weight == 1.0:
        return kp
    return replace(kp, sigma_px=kp.sigma_px / np.sqrt(settings.keypoint_weight))
