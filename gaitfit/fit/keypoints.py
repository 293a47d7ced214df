"""Fit the leg model to 2D joint positions in any subset of cameras (R6.2, R10.2; eq. 6.4–6.7).

Each detected joint j in camera k gives two observation equations
∂p^k/∂x · Δx = z_j^k − p^k(w_j(x)) (6.7) with ∂p/∂x = ∂p/∂w · ∂w/∂x (5.13); the detector's
confidence c becomes the weight p = c (σ = σ_px / √c). A joint seen by one camera still
contributes. Here one frame is fitted (:func:`fit_frame`); :mod:`gaitfit.fit.keypoint_trial`
fits a trial frame by frame (each starting from the previous result) and can then estimate the
segment lengths (thigh, shank, foot, hip width …) as unknowns common to all frames in one sparse
adjustment of the whole trial. The rows come from the model's compiled
kinematic chain (:class:`gaitfit.body.kinematics.LandmarkChain`) and all cameras at once
(:class:`gaitfit.camera.stack.CameraStack`); the trial adjustment's rows of all frames in one pass.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, clamp_to_limits, landmark_positions, limit_violations
from gaitfit.body.kinematics import landmark_chain
from gaitfit.camera import Camera, triangulate
from gaitfit.camera.stack import camera_stack
from gaitfit.estimation import AdjustmentResult, RowBlock, adjust, point2d_row_blocks
from gaitfit.fit.keypoint_subject import choose_subject, frame_subject
from gaitfit.io.results import JOINT_NAMES

__all__ = [
    "FIT_JOINTS",
    "KeypointCandidates",
    "KeypointFitSettings",
    "choose_subject",
    "KeypointObservations",
    "fit_frame",
    "frame_subject",
    "hips_seen",
    "initial_state",
    "keypoint_rows",
    "reprojection_errors",
    "trial_keypoint_rows",
]

log = logging.getLogger(__name__)

#: Landmarks of the leg model that 2D keypoint detectors give (toe = big toe): the joints of
#: ``joints.csv``.
FIT_JOINTS = JOINT_NAMES


@dataclass(frozen=True)
class KeypointObservations:
    """2D joint positions of a trial.

    Attributes
    ----------
    cameras : tuple of str
        Camera names, order of axis K.
    joints : tuple of str
        Landmark names of the model, order of axis J.
    frames : ndarray, shape (F,)
        Frame numbers.
    xy : ndarray, shape (F, K, J, 2)
        Pixel coordinates (nan where not detected).
    confidence : ndarray, shape (F, K, J)
        Detector confidence in [0, 1] (0 where not detected).

    Raises
    ------
    ValueError
        If ``xy`` or ``confidence`` does not have the shape of the frames, cameras and joints.
    """

    cameras: tuple[str, ...]
    joints: tuple[str, ...]
    frames: NDArray
    xy: NDArray
    confidence: NDArray

    def __post_init__(self) -> None:
        F, K, J = len(self.frames), len(self.cameras), len(self.joints)
        if self.xy.shape != (F, K, J, 2) or self.confidence.shape != (F, K, J):
            raise ValueError(
                f"xy must be (F,K,J,2)=({F},{K},{J},2) and confidence (F,K,J); "
                f"got {self.xy.shape}, {self.confidence.shape}"
            )


@dataclass(frozen=True)
class KeypointCandidates:
    """Every detected person's joints, per frame and camera, before choosing the subject.

    Attributes
    ----------
    cameras : tuple of str
    joints : tuple of str
    frames : ndarray, shape (F,)
    people : tuple (F) of tuple (K) of ndarray, shape (P, J, 3)
        x px, y px, confidence of the J joints of each of P detected people (P may be 0).
    """

    cameras: tuple[str, ...]
    joints: tuple[str, ...]
    frames: NDArray
    people: tuple[tuple[NDArray, ...], ...]

    @classmethod
    def from_observations(cls, obs: KeypointObservations) -> KeypointCandidates:
        """One person per frame and camera (e.g. a synthetic trial)."""
        people = tuple(
            tuple(
                np.concatenate([obs.xy[f, k], obs.confidence[f, k, :, None]], axis=-1)[None]
                for k in range(len(obs.cameras))
            )
            for f in range(len(obs.frames))
        )
        return cls(obs.cameras, obs.joints, obs.frames, people)


@dataclass(frozen=True)
class KeypointFitSettings:
    """Settings of the keypoint fit.

    Attributes
    ----------
    sigma_px : float
        A-priori σ of a keypoint with confidence 1 (px); σ̂0 rescales it a posteriori.
    min_confidence : float
        Keypoints below this confidence are ignored.
    robust : {"huber", "tukey", None}
        Robust re-weighting of the observations (R2.6).
    estimate_lengths : tuple of str
        Segment lengths estimated as unknowns common to all frames (empty: keep them fixed).
    length_prior_rel : float
        Weak prior on estimated lengths: σ = this fraction of the anthropometric length.
    max_iterations : int
        Gauss–Newton iterations per adjustment.
    max_condition : float
        A frame whose (column-scaled) normal matrix has a larger condition number is treated as
        rank deficient: singular values below 1/max_condition of the largest count as zero
        (app. B) and the DOFs of those directions are reported by name. 10³ is the source's
        "already concerning" bound; one camera (depth only from the perspective size of known
        segments) exceeds it, four cameras around a walkway stay near 10².
    tol : float
        Convergence: the step is below ``tol`` relative to the state (1e-6 ≈ µm and µrad; the
        robust weights change from step to step, so a far tighter tolerance is never met).
    check_left_right : bool
        Exchange a camera's left/right labels in a frame when the other cameras (or the previous
        frame's fit) say clearly that the detector swapped them (:mod:`gaitfit.fit.left_right`).
    """

    sigma_px: float = 5.0
    min_confidence: float = 0.3
    robust: Literal["huber", "tukey"] | None = "huber"
    estimate_lengths: tuple[str, ...] = ()
    length_prior_rel: float = 0.2
    max_iterations: int = 50
    tol: float = 1e-6
    max_condition: float = 1e3
    check_left_right: bool = True


def _observation_mask(conf: NDArray, xy: NDArray, settings: KeypointFitSettings) -> NDArray:
    return (conf > 0) & (conf >= settings.min_confidence) & np.all(np.isfinite(xy), axis=-1)


def keypoint_rows(
    model: BodyModel,
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    xy: NDArray,
    confidence: NDArray,
    settings: KeypointFitSettings,
    *,
    joints: Sequence[str] = FIT_JOINTS,
    x_cols: NDArray | None = None,
    length_cols: Mapping[int, int] | None = None,
) -> list[RowBlock]:
    """Observation equations (6.7) of one frame's 2D keypoints (one block, group = camera).

    Parameters
    ----------
    x : ndarray, shape (n_dof,)
        State of the frame.
    lengths : ndarray, shape (n_lengths,)
        Segment lengths (m).
    xy : ndarray, shape (K, J, 2)
        Keypoints (px); nan where missing.
    confidence : ndarray, shape (K, J)
    x_cols : ndarray of int, shape (n_dof,), optional
        Columns of the frame's DOFs in the adjustment (default 0..n_dof−1).
    length_cols : mapping of length index to column, optional
        Lengths estimated as unknowns, and their columns.
    """
    n = len(model.dofs)
    x_cols = np.arange(n) if x_cols is None else np.asarray(x_cols)
    x, xy, confidence, x_cols = x[None], xy[None], confidence[None], x_cols[None]  # one frame
    return _rows(model, cameras, x, lengths, xy, confidence, settings, joints, x_cols, length_cols)


def trial_keypoint_rows(
    model: BodyModel,
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    xy: NDArray,
    confidence: NDArray,
    settings: KeypointFitSettings,
    *,
    joints: Sequence[str] = FIT_JOINTS,
    length_cols: Mapping[int, int] | None = None,
) -> list[RowBlock]:
    """:func:`keypoint_rows` of F frames at once: frame f's DOFs in columns f·n_dof … (f+1)·n_dof − 1.

    The rows and their order are those of :func:`keypoint_rows` called frame by frame (one block
    per frame with rows); the landmarks and projections of all frames are evaluated together.

    Parameters
    ----------
    x : ndarray, shape (F, n_dof)
        States of the frames.
    xy : ndarray, shape (F, K, J, 2)
        Keypoints (px); nan where missing.
    confidence : ndarray, shape (F, K, J)
    length_cols : mapping of length index to column, optional
        Lengths estimated as unknowns (common to all frames), and their columns.
    """
    F, n = x.shape
    x_cols = np.arange(F * n).reshape(F, n)
    return _rows(model, cameras, x, lengths, xy, confidence, settings, joints, x_cols, length_cols)


def _rows(
    model: BodyModel,
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    xy: NDArray,
    confidence: NDArray,
    settings: KeypointFitSettings,
    joints: Sequence[str],
    x_cols: NDArray,
    length_cols: Mapping[int, int] | None,
) -> list[RowBlock]:
    """The keypoint rows of F frames (x (F, n_dof), xy (F, K, J, 2)), one block per frame with rows."""
    length_cols = dict(length_cols or {})
    li = np.array(sorted(length_cols), dtype=int)
    lcols = np.array([length_cols[i] for i in li], dtype=int)
    lj = landmark_chain(model, joints).jacobian(x, lengths)  # (F, J, 3), (F, J, 3, n_dof) …
    p, dp_dw, front = camera_stack(cameras).project_jacobian(lj.w)  # (K, F, J, 2), (K, F, J, 2, 3)
    m = _observation_mask(confidence, xy, settings) & np.swapaxes(front, 0, 1)  # (F, K, J)
    f, k, j = np.nonzero(m)  # frame by frame, camera by camera, joints in order
    if not f.size:
        return []
    dw = np.concatenate([lj.dw_dx, lj.dw_dlengths[..., li]], axis=-1) if li.size else lj.dw_dx
    J = np.einsum("mij,mjk->mik", dp_dw[k, f, j], dw[f, j])
    sigma = settings.sigma_px / np.sqrt(confidence[f, k, j])
    p_m, xy_m = p[k, f, j], xy[f, k, j]
    bounds = np.searchsorted(f, np.arange(len(x) + 1))
    cols = np.concatenate([x_cols, np.broadcast_to(lcols, (len(x), lcols.size))], axis=1)
    seen = np.flatnonzero(bounds[1:] > bounds[:-1])  # the frames with points: one block each
    return point2d_row_blocks(p_m, J, xy_m, sigma, cols[seen], np.append(bounds[seen], f.size), group=k)


def hips_seen(
    xy: NDArray, confidence: NDArray, settings: KeypointFitSettings, joints: Sequence[str] = FIT_JOINTS
) -> bool:
    """Whether a hip is seen by two cameras, as :func:`initial_state` needs (keypoints (K, J, 2), (K, J))."""
    at = [joints.index("hip_l"), joints.index("hip_r")]
    return bool(np.any(np.sum(_observation_mask(confidence[:, at], xy[:, at], settings), axis=0) >= 2))


def initial_state(
    model: BodyModel,
    cameras: Sequence[Camera],
    lengths: NDArray,
    xy: NDArray,
    confidence: NDArray,
    settings: KeypointFitSettings,
    joints: Sequence[str] = FIT_JOINTS,
    *,
    hips_only: bool = False,
) -> NDArray | None:
    """Starting values from the triangulated hips: pelvis position and heading (ch. 6.3, 9.3).

    With ``hips_only`` only the hips are triangulated and only the pelvis position is meant (the
    chain's start after frames it could not fit: it keeps the last fit's heading and angles); the
    heading is then the hips' alone.
    Returns None when neither hip is seen by two cameras.
    """
    j = {name: i for i, name in enumerate(joints)}
    if hips_only:  # the feet give only the heading
        at = [j["hip_l"], j["hip_r"]]
        xy, confidence, j = xy[:, at], confidence[:, at], {"hip_l": 0, "hip_r": 1}
    mask = _observation_mask(confidence, xy, settings)
    weights = np.where(mask, np.sqrt(np.where(mask, confidence, 0.0)), 0.0)  # 1/σ ∝ √c, as in the fit
    pts = triangulate(list(cameras), np.swapaxes(xy, 0, 1), np.swapaxes(weights, 0, 1)).points  # (J, 3)
    hl, hr = pts[j["hip_l"]], pts[j["hip_r"]]
    x = model.default_state()
    if np.all(np.isfinite(hl)) and np.all(np.isfinite(hr)):
        mid = 0.5 * (hl + hr)
        d = hl - hr
        x[model.dof_index("pelvis_rz")] = np.arctan2(-d[0], d[1])
    elif np.all(np.isfinite(hl)) or np.all(np.isfinite(hr)):
        mid = hl if np.all(np.isfinite(hl)) else hr
    else:
        return None
    x[model.dof_index("pelvis_tx")], x[model.dof_index("pelvis_ty")] = mid[0], mid[1]
    x[model.dof_index("pelvis_tz")] = np.clip(
        mid[2], model.dofs[model.dof_index("pelvis_tz")].lower, model.dofs[model.dof_index("pelvis_tz")].upper
    )
    if hips_only:
        return x
    # heading from the feet (toes in front of heels) when the hips are ambiguous
    feet = [(j[f"heel_{s}"], j[f"toe_{s}"]) for s in "lr"]
    fwd = [pts[t] - pts[h] for h, t in feet if np.all(np.isfinite(pts[[h, t]]))]
    if fwd:
        f = np.mean(fwd, axis=0)
        heading = np.arctan2(f[1], f[0])
        rz = x[model.dof_index("pelvis_rz")]
        if np.cos(heading - rz) < 0:  # hips labelled the other way round than the feet say
            x[model.dof_index("pelvis_rz")] = heading
    return x


class _LimitGuard:
    """Step update that keeps joint angles inside their limits (ch. 3.6, R3.7).

    Limits are not constraints of the adjustment: a step is applied, then the DOFs of the first
    ``n_frames`` frames are clipped into their limits. The violations of the last step are kept,
    so a limit still pushed against at convergence can be reported as a failed fit.
    """

    def __init__(self, model: BodyModel, n_frames: int = 1) -> None:
        self.model = model
        self.n_frames = n_frames
        self.last_violations: list = []

    def __call__(self, z: NDArray, dz: NDArray) -> NDArray:
        size = self.n_frames * len(self.model.dofs)
        new = z + dz
        frames = new[:size].reshape(self.n_frames, -1)
        self.last_violations = limit_violations(self.model, frames if self.n_frames > 1 else frames[0])
        new[:size] = clamp_to_limits(self.model, frames).ravel()
        return new


def fit_frame(
    model: BodyModel,
    cameras: Sequence[Camera],
    lengths: NDArray,
    xy: NDArray,
    confidence: NDArray,
    x0: NDArray,
    settings: KeypointFitSettings,
    joints: Sequence[str] = FIT_JOINTS,
) -> tuple[AdjustmentResult, list]:
    """Fit one frame (12 DOFs, lengths fixed) to its keypoints (6.4–6.7).

    Returns the adjustment result and the joint limits the last step still pushed beyond
    (non-empty means a failed fit, R3.7).
    """

    def evaluate(x: NDArray) -> list[RowBlock]:
        return keypoint_rows(model, cameras, x, lengths, xy, confidence, settings, joints=joints)

    guard = _LimitGuard(model)
    result = adjust(
        evaluate,
        np.asarray(x0, dtype=float),
        model.dof_names,
        max_iterations=settings.max_iterations,
        tol=settings.tol,
        robust=settings.robust,
        update=guard,
        rank_tol=1.0 / settings.max_condition,
    )
    return result, guard.last_violations


def reprojection_errors(
    model: BodyModel,
    cameras: Sequence[Camera],
    x: NDArray,
    lengths: NDArray,
    xy: NDArray,
    joints: Sequence[str] = FIT_JOINTS,
) -> NDArray:
    """|p^k(w_j(x)) − z_j^k| in px, shape (F, K, J), for states x (F, n_dof) and keypoints (F, K, J, 2)."""
    w = landmark_positions(model, x, lengths, joints)  # (F, J, 3)
    out = np.full(xy.shape[:-1], np.nan)
    for k, cam in enumerate(cameras):
        out[:, k] = np.linalg.norm(cam.project(w) - xy[:, k], axis=-1)
    return out
