"""Triangulation of 2D observations from several calibrated cameras.

A linear DLT on undistorted normalised coordinates gives a start; a weighted Gauss–Newton
adjustment with the analytic ∂p/∂w (5.12) refines it (the point case of Calow 2005, ch. 10.1),
and the inverse normal matrix is the covariance of the point. All cameras are evaluated together
(:mod:`gaitfit.camera.stack`); :func:`triangulate_frames` triangulates many frames in one pass with
the numbers of one call per frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera.model import Camera
from gaitfit.camera.stack import CameraStack, camera_stack

__all__ = ["TriangulatedPoints", "triangulate", "triangulate_frames"]


@dataclass(frozen=True, eq=False)
class TriangulatedPoints:
    """Result of :func:`triangulate`.

    Attributes
    ----------
    points : ndarray, shape (..., 3)
        World points, metres; nan where fewer than 2 views were usable.
    covariance : ndarray, shape (..., 3, 3)
        Covariance (m²) from the Gauss–Newton normal matrix, σ = 1 px / weight.
    n_views : ndarray, shape (...), int
        Number of views used per point.
    reprojection_px : ndarray, shape (..., K)
        Reprojection error |p_obs − p(w)| in px; nan for views not used.
    """

    points: NDArray
    covariance: NDArray
    n_views: NDArray
    reprojection_px: NDArray


def _normal_equations(
    stack: CameraStack, X: NDArray, obs: NDArray, w: NDArray
) -> tuple[NDArray, NDArray, NDArray]:
    """Return normal matrix (N,3,3), right side (N,3), residuals (N,K,2) at points X (N,3)."""
    p, J, _ = stack.project_jacobian(X)  # (K, N, 2), (K, N, 2, 3)
    r = np.where(np.swapaxes(w, 0, 1)[..., None] > 0, np.swapaxes(obs, 0, 1) - p, 0.0)  # (K, N, 2)
    w2 = np.swapaxes(w, 0, 1) ** 2
    JtJ = w2[..., None, None] * np.einsum("cnij,cnik->cnjk", J, J)
    Jtr = w2[..., None] * np.einsum("cnij,cni->cnj", J, r)
    N = np.zeros((X.shape[0], 3, 3))
    b = np.zeros((X.shape[0], 3))
    for k in range(len(stack)):  # camera by camera: the sums in a fixed order
        N += JtJ[k]
        b += Jtr[k]
    return N, b, np.swapaxes(r, 0, 1)


def _inverse(N: NDArray, group: NDArray) -> NDArray:
    """Inverse of normal matrices (n, 3, 3); pseudo-inverse for the groups where one is singular."""
    try:
        return np.linalg.inv(N)
    except np.linalg.LinAlgError:
        out = np.empty_like(N)
        for g in np.unique(group):
            m = group == g
            try:
                out[m] = np.linalg.inv(N[m])
            except np.linalg.LinAlgError:
                out[m] = np.linalg.pinv(N[m])
        return out


def _checked(
    cameras: Sequence[Camera], points_2d: ArrayLike, weights: ArrayLike | None
) -> tuple[NDArray, NDArray]:
    """Observations (..., K, 2) and weights (..., K) as float arrays, checked against K cameras.

    Raises
    ------
    ValueError
        If ``points_2d`` is not of shape (..., K, 2) for the K cameras, or ``weights`` not of
        shape (..., K) or negative.
    """
    obs = np.asarray(points_2d, dtype=float)
    K = len(cameras)
    if obs.ndim < 2 or obs.shape[-2:] != (K, 2):
        raise ValueError(f"points_2d must have shape (..., {K}, 2) for {K} cameras, got {obs.shape}")
    if weights is None:
        return obs, np.ones(obs.shape[:-1])
    w = np.array(weights, dtype=float)
    if w.shape != obs.shape[:-1]:
        raise ValueError(f"weights must have shape {obs.shape[:-1]}, got {w.shape}")
    if np.any(w < 0):
        raise ValueError("weights must be non-negative")
    return obs, w


def triangulate(
    cameras: Sequence[Camera],
    points_2d: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    refine: bool = True,
    iterations: int = 10,
) -> TriangulatedPoints:
    """Triangulate points observed by K cameras.

    Parameters
    ----------
    cameras : sequence of Camera, length K
        The cameras, in the order of axis −2 of ``points_2d``.
    points_2d : array_like, shape (..., K, 2)
        Observed pixel coordinates; nan marks a missing observation.
    weights : array_like, shape (..., K), optional
        Observation weights (1/σ in 1/px); 0 or nan ignores the view. Default 1.
    refine : bool
        Refine the linear (DLT) solution by Gauss–Newton on the full camera model.
    iterations : int
        Maximum Gauss–Newton iterations; they stop earlier when no point moves by more than
        1e-12 of the largest coordinate (or 1e-12 m).

    Returns
    -------
    TriangulatedPoints
        Points, covariance (σ = 1 px / weight, from (Σ wₖ²·Jₖᵀ·Jₖ)⁻¹ with Jₖ = ∂pₖ/∂w of
        (5.12)), number of views and reprojection errors. Points seen in fewer than 2 views
        are nan (not an error).

    Raises
    ------
    ValueError
        If ``points_2d`` is not of shape (..., K, 2) for the K cameras, or ``weights`` not of
        shape (..., K) or negative.

    Notes
    -----
    The DLT uses normalised OpenCV coordinates (u, v) of each view, undistorted by Newton's
    method, and solves the rows u·P₃ − P₁, v·P₃ − P₂ (P = [R_cv | t_cv]) weighted by the view
    weight, by SVD.
    """
    obs, w = _checked(list(cameras), points_2d, weights)
    batch = obs.shape[:-2]
    return _triangulate(camera_stack(cameras), obs, w, np.zeros(batch, np.intp), refine, iterations)


def triangulate_frames(
    cameras: Sequence[Camera],
    points_2d: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    refine: bool = True,
    iterations: int = 10,
) -> TriangulatedPoints:
    """:func:`triangulate` of F frames at once, each frame's refinement stopping by its own test.

    The result equals ``triangulate`` called on every ``points_2d[f]`` and stacked: the
    Gauss–Newton iterations of a frame stop when none of *its* points moves (1e-12 of its
    largest coordinate), as they would in a call of its own; only the cost of the calls is
    shared.

    Parameters
    ----------
    cameras : sequence of Camera, length K
    points_2d : array_like, shape (F, ..., K, 2)
        Observed pixel coordinates of F frames; nan marks a missing observation.
    weights : array_like, shape (F, ..., K), optional
        Observation weights (1/σ in 1/px); 0 or nan ignores the view. Default 1.
    refine, iterations
        As for :func:`triangulate`.

    Returns
    -------
    TriangulatedPoints
        Arrays of shape (F, ...) as in :func:`triangulate`.

    Raises
    ------
    ValueError
        If ``points_2d`` is not of shape (F, ..., K, 2) for the K cameras, or ``weights`` not of
        shape (F, ..., K) or negative.
    """
    obs, w = _checked(list(cameras), points_2d, weights)
    if obs.ndim < 3:
        raise ValueError(f"points_2d must have shape (F, ..., K, 2), got {obs.shape}")
    batch = obs.shape[:-2]
    group = np.broadcast_to(np.arange(batch[0]).reshape((-1,) + (1,) * (len(batch) - 1)), batch)
    return _triangulate(camera_stack(cameras), obs, w, group, refine, iterations)


def _linear(stack: CameraStack, obs: NDArray, w: NDArray) -> NDArray:
    """The DLT design matrices (n, 2K, 4) of points (n, K, 2) with view weights (n, K)."""
    n, K = w.shape
    A = np.zeros((n, 2 * K, 4))
    obs_k = np.swapaxes(obs, 0, 1)  # (K, n, 2)
    u = (obs_k[..., 0] - stack.h[:, 0, None]) / -stack.c[:, None]
    v = (obs_k[..., 1] - stack.h[:, 1, None]) / (-stack.c * stack.s_y)[:, None]
    uv = np.stack([u, v], axis=-1)
    uv = stack.undistort(uv)
    P = stack.opencv_projection  # (K, 3, 4)
    wk = np.swapaxes(w, 0, 1)[..., None]
    A[:, 0::2] = np.swapaxes(wk * (uv[..., 0, None] * P[:, None, 2] - P[:, None, 0]), 0, 1)
    A[:, 1::2] = np.swapaxes(wk * (uv[..., 1, None] * P[:, None, 2] - P[:, None, 1]), 0, 1)
    return A


def _refine(
    stack: CameraStack, X: NDArray, obs: NDArray, w: NDArray, group: NDArray, iterations: int
) -> NDArray:
    """Gauss–Newton steps of points X (n, 3); a group stops when its points no longer move."""
    X = X.copy()
    groups, at = np.unique(group, return_inverse=True)
    active = np.ones(X.shape[0], bool)
    for _ in range(iterations):
        idx = np.flatnonzero(active) if not active.all() else slice(None)
        N, b, _ = _normal_equations(stack, X[idx], obs[idx], w[idx])
        dx = (_inverse(N, group[idx]) @ b[..., None])[..., 0]
        X[idx] = X[idx] + dx
        step, size = np.max(np.abs(dx), axis=1), np.max(np.abs(X[idx]), axis=1)
        if groups.size == 1:  # one test over all points (triangulate)
            if np.max(step) < 1e-12 * max(1.0, float(np.max(size))):
                break
            continue
        group_step = np.full(groups.size, -np.inf)
        group_size = np.full(groups.size, -np.inf)
        np.maximum.at(group_step, at[idx], step)  # nan propagates: not converged
        np.maximum.at(group_size, at[idx], size)
        active[idx] = ~(group_step < 1e-12 * np.maximum(1.0, group_size))[at[idx]]
        if not active.any():
            break
    return X


def _triangulate(
    stack: CameraStack, obs: NDArray, w: NDArray, group: NDArray, refine: bool, iterations: int
) -> TriangulatedPoints:
    """The points (batch) of observations (batch, K, 2), weights (batch, K), refinement groups (batch)."""
    K = len(stack)
    batch = obs.shape[:-2]
    obs = obs.reshape(-1, K, 2)
    w = w.reshape(-1, K)
    group = np.asarray(group).reshape(-1)
    valid = np.isfinite(w) & (w > 0) & np.all(np.isfinite(obs), axis=-1)
    w = np.where(valid, w, 0.0)
    obs = np.where(valid[..., None], obs, 0.0)
    n_views = valid.sum(axis=1)
    ok = n_views >= 2
    n = obs.shape[0]

    # Linear start (DLT) on undistorted normalised coordinates.
    X = np.full((n, 3), np.nan)
    if np.any(ok):
        _, _, Vt = np.linalg.svd(_linear(stack, obs[ok], w[ok]))
        Xh = Vt[:, -1, :]
        X[ok] = Xh[:, :3] / Xh[:, 3:4]

    Xs = X[ok]
    obs_ok, w_ok = obs[ok], w[ok]
    if refine and Xs.size:
        Xs = _refine(stack, Xs, obs_ok, w_ok, group[ok], iterations)
    cov = np.full((n, 3, 3), np.nan)
    reproj = np.full((n, K), np.nan)
    if Xs.size:
        N, _, res = _normal_equations(stack, Xs, obs_ok, w_ok)
        X[ok] = Xs
        cov[ok] = _inverse(N, group[ok])
        err = np.linalg.norm(res, axis=-1)
        reproj[ok] = np.where(valid[ok], err, np.nan)
    return TriangulatedPoints(
        points=X.reshape(batch + (3,)),
        covariance=cov.reshape(batch + (3, 3)),
        n_views=n_views.reshape(batch),
        reprojection_px=reproj.reshape(batch + (K,)),
    )
