"""Triangulation of 2D observations from several calibrated cameras.

A linear DLT on undistorted normalised coordinates gives a start; a weighted Gauss–Newton
adjustment with the analytic ∂p/∂w (5.12) refines it (the point case of Calow 2005, ch. 10.1),
and the inverse normal matrix is the covariance of the point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera.model import Camera, undistort

__all__ = ["TriangulatedPoints", "triangulate"]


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
    cameras: Sequence[Camera], X: NDArray, obs: NDArray, w: NDArray
) -> tuple[NDArray, NDArray, NDArray]:
    """Return normal matrix (N,3,3), right side (N,3), residuals (N,K,2) at points X (N,3)."""
    n = X.shape[0]
    N = np.zeros((n, 3, 3))
    b = np.zeros((n, 3))
    res = np.zeros(obs.shape)
    for k, cam in enumerate(cameras):
        p, J = cam.project_jacobian(X)
        r = obs[:, k] - p
        r = np.where(w[:, k, None] > 0, r, 0.0)
        res[:, k] = r
        w2 = w[:, k] ** 2
        N += w2[:, None, None] * np.einsum("nij,nik->njk", J, J)
        b += w2[:, None] * np.einsum("nij,ni->nj", J, r)
    return N, b, res


def _inverse(N: NDArray) -> NDArray:
    """Inverse of normal matrices (n, 3, 3); pseudo-inverse where one is singular."""
    try:
        return np.linalg.inv(N)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(N)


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
        Maximum Gauss–Newton iterations.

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
    cameras = list(cameras)
    obs = np.asarray(points_2d, dtype=float)
    K = len(cameras)
    if obs.ndim < 2 or obs.shape[-2:] != (K, 2):
        raise ValueError(f"points_2d must have shape (..., {K}, 2) for {K} cameras, got {obs.shape}")
    batch = obs.shape[:-2]
    obs = obs.reshape(-1, K, 2)
    if weights is None:
        w = np.ones(obs.shape[:2])
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != batch + (K,):
            raise ValueError(f"weights must have shape {batch + (K,)}, got {w.shape}")
        w = w.reshape(-1, K).copy()
    if np.any(w < 0):
        raise ValueError("weights must be non-negative")
    valid = np.isfinite(w) & (w > 0) & np.all(np.isfinite(obs), axis=-1)
    w = np.where(valid, w, 0.0)
    obs = np.where(valid[..., None], obs, 0.0)
    n_views = valid.sum(axis=1)
    ok = n_views >= 2
    n = obs.shape[0]

    # Linear start (DLT) on undistorted normalised coordinates.
    A = np.zeros((n, 2 * K, 4))
    for k, cam in enumerate(cameras):
        Kmat, _, R, t = cam.to_opencv()
        P = np.column_stack([R, t])
        u = (obs[:, k, 0] - Kmat[0, 2]) / Kmat[0, 0]
        v = (obs[:, k, 1] - Kmat[1, 2]) / Kmat[1, 1]
        uv = undistort(np.stack([u, v], axis=-1), cam.distortion)
        wk = w[:, k, None]
        A[:, 2 * k] = wk * (uv[:, 0, None] * P[2] - P[0])
        A[:, 2 * k + 1] = wk * (uv[:, 1, None] * P[2] - P[1])
    X = np.full((n, 3), np.nan)
    if np.any(ok):
        _, _, Vt = np.linalg.svd(A[ok])
        Xh = Vt[:, -1, :]
        X[ok] = Xh[:, :3] / Xh[:, 3:4]

    Xs = X[ok]
    obs_ok, w_ok = obs[ok], w[ok]
    if refine and Xs.size:
        for _ in range(iterations):
            N, b, _ = _normal_equations(cameras, Xs, obs_ok, w_ok)
            dx = (_inverse(N) @ b[..., None])[..., 0]
            Xs = Xs + dx
            if np.max(np.abs(dx)) < 1e-12 * max(1.0, float(np.max(np.abs(Xs)))):
                break
    cov = np.full((n, 3, 3), np.nan)
    reproj = np.full((n, K), np.nan)
    if Xs.size:
        N, _, res = _normal_equations(cameras, Xs, obs_ok, w_ok)
        X[ok] = Xs
        cov[ok] = _inverse(N)
        err = np.linalg.norm(res, axis=-1)
        reproj[ok] = np.where(valid[ok], err, np.nan)
    return TriangulatedPoints(
        points=X.reshape(batch + (3,)),
        covariance=cov.reshape(batch + (3, 3)),
        n_views=n_views.reshape(batch),
        reprojection_px=reproj.reshape(batch + (K,)),
    )
