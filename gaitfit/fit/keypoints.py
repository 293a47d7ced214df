"""Fit the leg model to 2D joint positions in any subset of cameras (R6.2, R10.2; eq. 6.4–6.7).

Each detected joint j in camera k gives two observation equations
∂p^k/∂x · Δx = z_j^k − p^k(w_j(x)) (6.7) with ∂p/∂x = ∂p/∂w · ∂w/∂x (5.13); the detector's
confidence c becomes the weight p = c (σ = σ_px / √c). A joint seen by one camera still
contributes. Frames are fitted one by one (each starting from the previous result); the
segment lengths (thigh, shank, foot, hip width …) can then be estimated as unknowns common to
all frames in one sparse adjustment of the whole trial. The rows come from the model's compiled
kinematic chain (:class:`gaitfit.body.kinematics.LandmarkChain`) and all cameras at once
(:class:`gaitfit.camera.stack.CameraStack`); the trial adjustment's rows of all frames in one pass.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from gaitfit.body import BodyModel, clamp_to_limits, landmark_positions, limit_violations
from gaitfit.body.kinematics import landmark_chain
from gaitfit.camera import Camera, triangulate
from gaitfit.camera.stack import camera_stack
from gaitfit.errors import MeasurementError
from gaitfit.estimation import AdjustmentResult, RowBlock, adjust, point2d_rows, prior_rows
from gaitfit.fit.keypoint_subject import choose_subject, frame_subject
from gaitfit.io.results import JOINT_NAMES

__all__ = [
    "FIT_JOINTS",
    "KeypointCandidates",
    "KeypointFitSettings",
    "choose_subject",
    "KeypointObservations",
    "TrialFit",
    "fit_frame",
    "fit_trial",
    "frame_subject",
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
    return [
        point2d_rows(p_m[a:b], J[a:b], xy_m[a:b], sigma[a:b], cols[g], group=k[a:b])
        for g, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True))
        if b > a
    ]


def initial_state(
    model: BodyModel,
    cameras: Sequence[Camera],
    lengths: NDArray,
    xy: NDArray,
    confidence: NDArray,
    settings: KeypointFitSettings,
    joints: Sequence[str] = FIT_JOINTS,
) -> NDArray | None:
    """Starting values from the triangulated hips: pelvis position and heading (ch. 6.3, 9.3).

    Returns None when neither hip is seen by two cameras.
    """
    mask = _observation_mask(confidence, xy, settings)
    weights = np.where(mask, np.sqrt(np.where(mask, confidence, 0.0)), 0.0)  # 1/σ ∝ √c, as in the fit
    pts = triangulate(list(cameras), np.swapaxes(xy, 0, 1), np.swapaxes(weights, 0, 1)).points  # (J, 3)
    j = {name: i for i, name in enumerate(joints)}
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


@dataclass(frozen=True)
class TrialFit:
    """Result of fitting a whole trial.

    Attributes
    ----------
    frames : ndarray, shape (F,)
    x : ndarray, shape (F, n_dof)
        States (nan for frames that could not be fitted).
    sd : ndarray, shape (F, n_dof)
        σ̂ of every DOF (nan where undetermined or not fitted).
    lengths : ndarray, shape (n_lengths,)
    lengths_sd : ndarray, shape (n_lengths,)
        σ̂ of the estimated lengths (0 for lengths held fixed).
    reprojection_px : ndarray, shape (F, K, J)
        Distance between fitted model joints and keypoints (nan where not observed).
    frame_results : tuple
        The per-frame adjustment results.
    trial_result : AdjustmentResult or None
        The joint adjustment of all frames and the lengths, when lengths were estimated.
    observations : KeypointObservations
        The keypoints the fit used: the chosen person per camera, left/right labels corrected.
    failed : dict of int to str
        Frame number → reason, for frames not fitted.
    swapped : dict of int to tuple of str
        Frame number → the cameras whose left/right labels were exchanged in that frame.
    """

    frames: NDArray
    x: NDArray
    sd: NDArray
    lengths: NDArray
    lengths_sd: NDArray
    reprojection_px: NDArray
    frame_results: tuple[AdjustmentResult | None, ...]
    trial_result: AdjustmentResult | None
    observations: KeypointObservations
    failed: dict[int, str] = field(default_factory=dict)
    swapped: dict[int, tuple[str, ...]] = field(default_factory=dict)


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


def fit_trial(
    model: BodyModel,
    cameras: Sequence[Camera],
    candidates: KeypointCandidates | KeypointObservations,
    lengths: NDArray,
    settings: KeypointFitSettings,
    progress: Callable[[int], None] | None = None,
    on_frame: Callable[[int, NDArray, NDArray], None] | None = None,
) -> TrialFit:
    """Fit every frame, then (optionally) the lengths and all frames together.

    In frames with several detected people, each camera takes the person nearest the projection
    of the previous frame's fit (the most confident one before the first fit). Frames whose fit
    fails (hips not seen by two cameras, rank defect, a joint limit still violated at
    convergence) are reported in ``failed`` with the reason and left out of the joint
    adjustment — never returned as numbers without warning. With
    ``settings.check_left_right`` a camera whose detector swapped left and right in a frame has
    its labels exchanged before the fit (:func:`gaitfit.fit.left_right.find_left_right_swaps`;
    the reference is the previous frame's fit when that frame was fitted, else the other
    cameras); ``swapped`` records them and ``observations`` holds the corrected keypoints.

    ``on_frame(f, x, lengths)`` is called as every frame is fitted, with its state as tracked (nan
    where it failed) and the lengths of the per-frame fits — before the joint adjustment moves it.

    Raises
    ------
    ValueError
        If ``candidates`` and ``cameras`` differ in their number of cameras (a programming error).
    """
    if isinstance(candidates, KeypointObservations):
        candidates = KeypointCandidates.from_observations(candidates)
    cand = candidates
    F, n, K, J = len(cand.frames), len(model.dofs), len(cand.cameras), len(cand.joints)
    if K != len(cameras):
        raise ValueError(f"candidates have {K} cameras, cameras {len(cameras)}")
    xy_all = np.full((F, K, J, 2), np.nan)
    conf_all = np.zeros((F, K, J))
    x_all = np.full((F, n), np.nan)
    sd_all = np.full((F, n), np.nan)
    results: list[AdjustmentResult | None] = [None] * F
    failed: dict[int, str] = {}
    swapped: dict[int, tuple[str, ...]] = {}
    previous: NDArray | None = None
    previous_index = -1
    translation = np.isin(np.arange(n), [model.dof_index(d) for d in ("pelvis_tx", "pelvis_ty", "pelvis_tz")])
    for f in range(F):
        frame = int(cand.frames[f])
        predicted = None
        if previous is not None:
            w = landmark_positions(model, previous, lengths, cand.joints)
            predicted = camera_stack(cameras).project(w)  # (K, J, 2)
        reference = predicted if previous_index == f - 1 else None
        xy, conf, flip = frame_subject(
            cand.people[f], predicted, reference, cameras, cand.joints, settings.min_confidence,
            settings.check_left_right,
        )  # fmt: skip
        if flip.any():
            swapped[frame] = tuple(cand.cameras[k] for k in np.flatnonzero(flip))
            log.debug("frame %d: left/right labels exchanged in %s", frame, ", ".join(swapped[frame]))
        xy_all[f], conf_all[f] = xy, conf
        start = initial_state(model, cameras, lengths, xy, conf, settings, cand.joints)
        if start is None:
            failed[frame] = "hips not seen by two cameras"
        else:
            if previous is not None:
                start = np.where(translation, start, previous)
            res, violations = fit_frame(model, cameras, lengths, xy, conf, start, settings, cand.joints)
            results[f] = res
            if not res.success:
                failed[frame] = res.message
            elif violations:
                failed[frame] = "joint limit at convergence: " + "; ".join(str(v) for v in violations)
            else:
                x_all[f], sd_all[f] = res.x, res.sd
                previous, previous_index = res.x, f
        if frame in failed:
            log.warning("frame %d not fitted: %s", frame, failed[frame])
        if on_frame is not None:
            on_frame(f, x_all[f].copy(), lengths)
        if progress is not None:
            progress(f)
    obs = KeypointObservations(cand.cameras, cand.joints, cand.frames, xy_all, conf_all)
    _log_swaps(cand.cameras, swapped, F)
    good = np.flatnonzero(np.all(np.isfinite(x_all), axis=1))
    lengths_sd = np.zeros(len(lengths))
    trial_result = None
    if settings.estimate_lengths and good.size:
        trial_result, lengths, lengths_sd = _trial_adjustment(
            model, cameras, obs, x_all, sd_all, lengths, good, settings, failed
        )
    reproj = np.full(obs.confidence.shape, np.nan)
    if good.size:
        errs = reprojection_errors(model, cameras, x_all[good], lengths, obs.xy[good], obs.joints)
        mask = _observation_mask(obs.confidence[good], obs.xy[good], settings)
        reproj[good] = np.where(mask, errs, np.nan)
    return TrialFit(
        cand.frames, x_all, sd_all, lengths, lengths_sd, reproj, tuple(results), trial_result, obs, failed,
        swapped,
    )  # fmt: skip


def _trial_adjustment(
    model: BodyModel,
    cameras: Sequence[Camera],
    obs: KeypointObservations,
    x_all: NDArray,
    sd_all: NDArray,
    lengths: NDArray,
    good: NDArray,
    settings: KeypointFitSettings,
    failed: dict[int, str],
) -> tuple[AdjustmentResult, NDArray, NDArray]:
    """The joint adjustment of the good frames and the lengths; returns it, lengths and their σ̂.

    Writes the frames' new states and σ̂ into ``x_all`` and ``sd_all`` (F, n_dof) and the frames
    the trial fit pushed against a joint limit into ``failed`` (their rows become nan).
    """
    n = len(model.dofs)
    trial_result, violations = _fit_lengths(model, cameras, obs, x_all, lengths, good, settings)
    if not trial_result.success:
        raise MeasurementError(f"trial fit with estimated lengths failed: {trial_result.message}")
    for v in violations:  # a frame pushed against a joint limit in the trial fit fails too
        frame = int(obs.frames[good[v.frame if v.frame is not None else 0]])
        failed[frame] = f"joint limit at convergence of the trial fit: {v}"
        log.warning("frame %d not fitted: %s", frame, failed[frame])
    li = [model.length_index(name) for name in settings.estimate_lengths]
    z, zsd = trial_result.x, trial_result.sd
    x_all[good] = z[: good.size * n].reshape(-1, n)
    sd_all[good] = zsd[: good.size * n].reshape(-1, n)
    bad = [i for i, f in enumerate(obs.frames) if int(f) in failed]
    x_all[bad], sd_all[bad] = np.nan, np.nan
    lengths, lengths_sd = lengths.copy(), np.zeros(len(lengths))
    lengths[li] = z[good.size * n :]
    lengths_sd[li] = zsd[good.size * n :]
    return trial_result, lengths, lengths_sd


def _log_swaps(camera_names: Sequence[str], swapped: Mapping[int, tuple[str, ...]], n_frames: int) -> None:
    """One INFO line per camera with exchanged labels: in how many (and which first) frames."""
    for name in camera_names:
        frames = [f for f, names in sorted(swapped.items()) if name in names]
        if not frames:
            continue
        shown = ", ".join(str(f) for f in frames[:10]) + (" …" if len(frames) > 10 else "")
        what = "camera %s: left/right labels exchanged in %d of %d frames (%s)"
        log.info(what, name, len(frames), n_frames, shown)


def _fit_lengths(
    model: BodyModel,
    cameras: Sequence[Camera],
    obs: KeypointObservations,
    x_all: NDArray,
    lengths: NDArray,
    good: NDArray,
    settings: KeypointFitSettings,
) -> tuple[AdjustmentResult, list]:
    """One adjustment of all good frames' DOFs and the chosen lengths (sparse normal system).

    Returns the result and the joint-limit violations left at convergence.
    """
    n, G = len(model.dofs), good.size
    li = [model.length_index(name) for name in settings.estimate_lengths]
    length_cols = {i: G * n + k for k, i in enumerate(li)}
    prior_sigma = settings.length_prior_rel * lengths[li]
    names = tuple(f"{d}[{int(obs.frames[f])}]" for f in good for d in model.dof_names) + tuple(
        settings.estimate_lengths
    )

    xy, confidence = obs.xy[good], obs.confidence[good]

    def evaluate(z: NDArray) -> list[RowBlock]:
        L = lengths.copy()
        L[li] = z[G * n :]
        blocks = trial_keypoint_rows(
            model, cameras, z[: G * n].reshape(G, n), L, xy, confidence, settings, joints=obs.joints,
            length_cols=length_cols,
        )  # fmt: skip
        blocks.append(
            prior_rows(z, lengths[li], prior_sigma, np.arange(G * n, G * n + len(li)), kind="length_prior")
        )
        return blocks

    z0 = np.concatenate([x_all[good].ravel(), lengths[li]])
    guard = _LimitGuard(model, G)
    # σ̂ of every unknown solves the sparse LU for all of them: BLAS threads gain nothing there
    # (0.15 s for 100 frames either way) and spin when another process holds a core (7 s).
    with threadpool_limits(limits=1, user_api="blas"):
        result = adjust(
            evaluate,
            z0,
            names,
            max_iterations=settings.max_iterations,
            tol=settings.tol,
            robust=settings.robust,
            robust_kinds=("point2d",),  # the length priors are not outlier candidates
            update=guard,
            # σ̂ of every unknown, the covariance block of the lengths only: the full one solves the
            # LU for all G·n + L columns a second time (a fifth of the keypoint start) and nobody reads it
            covariance_cols=list(range(G * n, G * n + len(li))),
        )
    return result, guard.last_violations
