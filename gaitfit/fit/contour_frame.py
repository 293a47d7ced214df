"""The per-frame contour fit: one frame's state from the silhouette masks of all cameras (R6.3, ch. 6.4, 10).

The fit alternates the correspondence search (:func:`gaitfit.fit.correspondences.correspondences`:
contours, visibility, fixed edge points z_i) with a robust Gauss–Newton / Levenberg–Marquardt
adjustment (:func:`gaitfit.estimation.adjust`) of the frame's rows (:func:`gaitfit.fit.
contour_rows.frame_rows`, (6.10)), re-searching the edges from the new state, until the state no
longer changes. It returns a :class:`ContourFrameFit`, which also says whether the fit is a
measurement (:attr:`ContourFrameFit.failure`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera import Camera
from gaitfit.estimation import AdjustmentResult, RowBlock, adjust
from gaitfit.fit.contour_model import FittingModel
from gaitfit.fit.contour_rows import contour_serial_sums, frame_rows
from gaitfit.fit.contour_settings import DEFAULT_SETTINGS, ContourFitSettings, keypoint_rows_settings
from gaitfit.fit.correspondences import ContourObservations, correspondences
from gaitfit.fit.keypoints import FIT_JOINTS, KeypointFitSettings, _LimitGuard

__all__ = ["ContourFrameFit", "contour_fit_frame"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ContourFrameFit:
    """Outcome of :func:`contour_fit_frame`.

    Attributes
    ----------
    adjustment : AdjustmentResult
        The last adjustment (state ``x``, σ̂0, σ̂, rank, condition, undetermined DOFs).
    violations : tuple of LimitViolation
        Joint limits still pushed beyond by the last step (non-empty means a failed fit, R3.7).
    rounds : int
        Outer rounds (correspondence searches) done.
    iterations : int
        Gauss–Newton iterations summed over the rounds.
    converged : bool
        The state change of the last round was below the tolerance.
    n_points, n_visible, n_found : ndarray of int, shape (K,)
        Per camera in the last round: contour points, visible ones, matched edges.
    residual_rms_px : ndarray, shape (K,)
        RMS of the contour residuals per camera at the solution (px).
    time_s : float
        Wall time of the fit.
    serial_sums : (float, float, int)
        :func:`gaitfit.fit.contour_rows.contour_serial_sums` at the solution (for the trial's
        serial correlation).
    """

    adjustment: AdjustmentResult
    violations: tuple
    rounds: int
    iterations: int
    converged: bool
    n_points: NDArray
    n_visible: NDArray
    n_found: NDArray
    residual_rms_px: NDArray
    time_s: float
    serial_sums: tuple[float, float, int] = (0.0, 0.0, 0)

    @property
    def failure(self) -> str | None:
        """Why the fit is not a measurement (R3.7, app. B), or None when it is."""
        res = self.adjustment
        if res.rank_defect:
            return res.message
        if res.status == "diverged":
            return res.message
        if not self.converged:
            return f"not converged after {self.rounds} rounds of edge search"
        if self.violations:
            return "joint limit at convergence: " + "; ".join(str(v) for v in self.violations)
        return None


def _adjust_round(
    fitting: FittingModel,
    cameras: Sequence[Camera],
    x: NDArray,
    obs: list[ContourObservations],
    settings: ContourFitSettings,
    keypoints: tuple[NDArray, NDArray] | None,
    joints: Sequence[str],
    kp_settings: KeypointFitSettings,
    guard: _LimitGuard,
) -> AdjustmentResult:
    """One round's robust adjustment of the frame's rows from x with the correspondences fixed."""

    def evaluate(z: NDArray) -> list[RowBlock]:
        return frame_rows(fitting, cameras, z, obs, settings, keypoints, joints, kp_settings)

    return adjust(
        evaluate,
        x,
        fitting.model.dof_names,
        max_iterations=settings.max_iterations,
        tol=1e-6,  # µm and µrad: the robust weights change step by step (as the keypoint fit)
        robust=settings.robust,
        robust_kinds=("contour", "point2d"),  # the floor condition is not an outlier candidate
        update=guard,
        rank_tol=1.0 / settings.max_condition,
    )


def _residual_rms(result: AdjustmentResult, n_cameras: int) -> NDArray:
    """RMS of the contour residuals of each camera (px), nan for a camera without any."""
    rms = np.full(n_cameras, np.nan)
    res = np.asarray(result.residuals)
    kinds = np.asarray(result.kinds)
    groups = np.asarray(result.groups)
    for k in range(n_cameras):
        m = (kinds == "contour") & (groups == k)
        if m.any():
            rms[k] = float(np.sqrt(np.mean(res[m] ** 2)))
    return rms


def contour_fit_frame(
    fitting: FittingModel,
    cameras: Sequence[Camera],
    masks: Sequence[NDArray],
    x0: ArrayLike,
    settings: ContourFitSettings = DEFAULT_SETTINGS,
    *,
    keypoints: tuple[NDArray, NDArray] | None = None,
    joints: Sequence[str] = FIT_JOINTS,
) -> ContourFrameFit:
    """Fit one frame (12 DOFs, lengths fixed) to the silhouette masks of all cameras (6.8–6.10).

    Outer loop: model contours and their visibility at the current state, edge search along the
    normals on every mask (fixed edge points z_i), then a robust adjustment of the scalar rows
    n_iᵀ·∂p/∂x·Δx = n_iᵀ(z_i − p_i(x)) (6.10, :func:`gaitfit.estimation.contour_rows`,
    σ = ``settings.sigma_px``), the joint limits kept by the keypoint fit's guard. The edges are
    searched again from the new state until the state changes less than the tolerance: a change
    below ``settings.tol_rad`` / ``tol_m`` or below ``settings.converge_sd`` times its σ̂ (the
    correspondences' noise: edges and visibility flip between rounds).

    Parameters
    ----------
    fitting : FittingModel
        Body model, cones, foot templates (used only with ``settings.use_feet``), segment lengths.
    cameras : sequence of Camera, length K
    masks : sequence of ndarray, shape (H_k, W_k), bool
        Foreground masks of the K cameras.
    x0 : array_like, shape (n_dof,)
        Starting values (e.g. the keypoint fit or the previous frame), m and rad.
    settings : ContourFitSettings
    keypoints : (xy (K, J, 2), confidence (K, J)), optional
        2D keypoints added as rows (6.7) with weight ``settings.keypoint_weight``.
    joints : sequence of str
        Landmark names of the keypoints' axis J.

    Returns
    -------
    ContourFrameFit
        The last adjustment, the limits still violated, rounds, iterations, point counts,
        residual RMS, time.

    Raises
    ------
    ValueError
        Not one mask per camera.
    """
    t_start = time.perf_counter()
    if len(masks) != len(cameras):
        raise ValueError(f"{len(cameras)} cameras but {len(masks)} masks")
    model = fitting.model
    fitting = fitting.with_feet(settings.use_feet)
    rot = np.array([d.kind == "rotation" for d in model.dofs])
    tol = np.where(rot, settings.tol_rad, settings.tol_m)
    kp_settings = keypoint_rows_settings(settings)
    x = np.asarray(x0, dtype=float).copy()
    guard = _LimitGuard(model)
    result: AdjustmentResult | None = None
    iterations = 0
    converged = False
    rounds = 0
    obs: list[ContourObservations] = []
    for rounds in range(1, settings.max_rounds + 1):
        obs = correspondences(fitting, cameras, masks, x, settings)
        result = _adjust_round(fitting, cameras, x, obs, settings, keypoints, joints, kp_settings, guard)
        iterations += result.iterations
        step = np.abs(result.x - x)
        x = np.array(result.x, dtype=float)
        log.debug(
            "round %d: %d iterations, largest change %.3g (%s)",
            rounds,
            result.iterations,
            float(np.max(step / tol)),
            model.dof_names[int(np.argmax(step / tol))],
        )
        sd = np.nan_to_num(np.asarray(result.sd), nan=0.0)
        if np.all(step <= np.maximum(tol, settings.converge_sd * sd)):
            converged = True
            break
    assert result is not None
    if not converged:
        log.debug("contour fit: state still changing after %d rounds", rounds)
    return ContourFrameFit(
        adjustment=result,
        violations=tuple(guard.last_violations),
        rounds=rounds,
        iterations=iterations,
        converged=converged,
        n_points=np.array([o.n_points for o in obs]),
        n_visible=np.array([o.n_visible for o in obs]),
        n_found=np.array([o.index.size for o in obs]),
        residual_rms_px=_residual_rms(result, len(cameras)),
        time_s=time.perf_counter() - t_start,
        serial_sums=contour_serial_sums(fitting, cameras, x, obs, settings),
    )
