"""Checks of a calibration's geometry and its quality figures (app. G).

* :func:`preflight` — before the adjustment: every camera sees enough points, not all on a line,
  and the known coordinates fix the world frame; a failure is a
  :class:`~gaitfit.errors.MeasurementError` naming the camera and why.
* :func:`image_coverage` — the share of the image the points cover (convex hull).
* :func:`volume_error` — the expected 3-D error across the walking volume from the covariance of
  the cameras: a point X triangulated by the cameras that see it moves by dX = G·dθ,
  G = −(AᵀA)⁻¹AᵀB (A = ∂p/∂X, B = ∂p/∂θ stacked over those cameras), so Σ_X = G·K_θ·Gᵀ.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from gaitfit.calibration.bundle import BundleResult, camera_rows
from gaitfit.camera.model import INTERIOR_NAMES, Camera
from gaitfit.errors import MeasurementError

__all__ = [
    "check_result",
    "rms_px",
    "MIN_POINTS_WARN",
    "MIN_COVERAGE",
    "image_coverage",
    "min_points",
    "preflight",
    "volume_error",
]

#: Fewer points than this in a camera is a warning.
MIN_POINTS_WARN = 12
#: Points covering less than this share of the image is a warning.
MIN_COVERAGE = 0.25
_COLLINEAR = 0.01  # second singular value / first of a camera's centred points


def min_points(n_interior: int) -> int:
    """Points a camera must see for its 6 + n_interior unknowns: max(6, (6 + n)/2 + 1)."""
    return max(6, math.ceil((6 + n_interior) / 2) + 1)


def image_coverage(xy_px: NDArray, size: tuple[int, int]) -> float:
    """Area of the convex hull of image points over the image area (0 for < 3 points)."""
    xy = np.asarray(xy_px, dtype=np.float32).reshape(-1, 2)
    if len(xy) < 3:
        return 0.0
    hull = cv2.convexHull(xy)
    return float(cv2.contourArea(hull)) / float(size[0] * size[1])


def preflight(
    cameras: Sequence[str],
    seen_xyz: Mapping[str, NDArray],
    seen_xy: Mapping[str, NDArray],
    sizes: Mapping[str, tuple[int, int]],
    n_interior: int,
    known_xyz: NDArray,
    what: str = "LED positions",
    total: int | None = None,
) -> list[str]:
    """Check the geometry before adjusting; return warnings, raise on what cannot be solved.

    Parameters
    ----------
    cameras : sequence of str
        Camera ids.
    seen_xyz : mapping camera → ndarray (n, 3)
        Approximate world coordinates of the points each camera sees.
    seen_xy : mapping camera → ndarray (n, 2)
        Their image coordinates.
    sizes : mapping camera → (width, height)
    n_interior : int
        Interior parameters adjusted per camera.
    known_xyz : ndarray, shape (P, 3)
        Known coordinates of all points (nan unknown).
    what : str
        What the points are, for messages.
    total : int, optional
        Number of points in the calibration (for messages; default the rows of ``known_xyz``).

    Raises
    ------
    MeasurementError
        A camera sees none or too few points, or only points on a line; the known coordinates
        cannot fix the world frame.
    """
    total = len(known_xyz) if total is None else total
    need = min_points(n_interior)
    warnings: list[str] = []
    for cam in cameras:
        xyz = seen_xyz[cam]
        n = len(xyz)
        if n == 0:
            raise MeasurementError(f"{cam} sees none of the {total} {what}; check that it films them "
                                   "(and that the LED is bright enough there)")  # fmt: skip
        if n < need:
            raise MeasurementError(f"{cam} sees only {n} of the {total} {what}; its {6 + n_interior} "
                                   f"unknowns need at least {need}")  # fmt: skip
        s = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False)
        if s[1] < _COLLINEAR * s[0]:
            raise MeasurementError(
                f"{cam}: its {n} points lie on a line ({s[0] / math.sqrt(n) * 2:.2f} m long, "
                f"{s[1] / math.sqrt(n) * 2 * 1000:.0f} mm wide), so its rotation about that line is "
                "undetermined; add points off the line"
            )
        if n < MIN_POINTS_WARN:
            warnings.append(f"{cam} sees only {n} points (at least {MIN_POINTS_WARN} are advisable)")
        cover = image_coverage(seen_xy[cam], sizes[cam])
        if cover < MIN_COVERAGE:
            warnings.append(f"{cam}: the points cover only {cover:.0%} of the image (poor spread; "
                            f"{MIN_COVERAGE:.0%} or more advisable)")  # fmt: skip
    full = np.all(np.isfinite(known_xyz), axis=1)
    if known_xyz.size and np.isfinite(known_xyz).sum() < 7:
        raise MeasurementError(f"the world frame is not fixed: the {what} give "
                               f"{int(np.isfinite(known_xyz).sum())} known coordinates, at least 7 "
                               "are needed (e.g. three control points not on a line)")  # fmt: skip
    if full.sum() >= 3 and np.isfinite(known_xyz[:, 0]).sum() == full.sum():
        xyz = known_xyz[full]
        s = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False)
        if s[1] < _COLLINEAR * s[0]:
            raise MeasurementError("the world frame is not fixed: the control points lie on a line")
    return warnings


def _grid(x_m: Sequence[float], y_m: Sequence[float], heights_m: Sequence[float], n_xy: int) -> NDArray:
    xs = np.linspace(x_m[0], x_m[1], n_xy)
    ys = np.linspace(y_m[0], y_m[1], max(n_xy * 2 // 3, 2))
    g = np.array(np.meshgrid(xs, ys, heights_m, indexing="ij")).reshape(3, -1).T
    return g


def _sees(cam: Camera, X: NDArray) -> NDArray:
    p = cam.project(X)
    return (
        cam.in_front(X)
        & (p[:, 0] >= 0)
        & (p[:, 0] <= cam.width - 1)
        & (p[:, 1] >= 0)
        & (p[:, 1] <= cam.height - 1)
    )


def volume_error(
    result: BundleResult,
    x_m: Sequence[float],
    y_m: Sequence[float],
    heights_m: Sequence[float] = (0.0, 0.5, 1.0, 1.5, 1.8),
    n_xy: int = 9,
) -> dict:
    """Expected 3-D error (mm) of triangulated points across the walking volume.

    Parameters
    ----------
    result : BundleResult
        The adjusted cameras with their covariance.
    x_m, y_m : (float, float)
        Extent of the walking volume on the floor, metres.
    heights_m : sequence of float
        Heights of the grid's layers, metres.
    n_xy : int
        Grid points along x (and 2/3 of it along y).

    Returns
    -------
    dict
        ``x_m``, ``y_m``, ``heights_m``, ``n_points`` (grid points seen by ≥ 2 cameras),
        ``error_mm`` {median, p95, max} of sqrt(trace Σ_X), ``by_height`` [{z_m, median_mm, max_mm}].
    """
    cams = result.cameras
    offsets = np.concatenate([[0], np.cumsum([c.size for c in result.camera_cols])])
    K = result.camera_covariance
    X = _grid(x_m, y_m, heights_m, n_xy)
    seen = np.array([_sees(c, X) for c in cams])  # (K, G)
    err = np.full(len(X), np.nan)
    for g in np.flatnonzero(seen.sum(axis=0) >= 2):
        ks = np.flatnonzero(seen[:, g])
        A, B, idx = [], [], []
        for k in ks:
            interior = [INTERIOR_NAMES.index(n) for n in result.interior[k]]
            _, Jc, Jw = camera_rows(cams[k], interior, X[g : g + 1])
            A.append(Jw[0])
            B.append(Jc[0])
            idx.append(np.arange(offsets[k], offsets[k + 1]))
        Am = np.vstack(A)
        Bm = np.zeros((Am.shape[0], sum(b.shape[1] for b in B)))
        col = 0
        for i, b in enumerate(B):
            Bm[2 * i : 2 * i + 2, col : col + b.shape[1]] = b
            col += b.shape[1]
        G = -np.linalg.solve(Am.T @ Am, Am.T @ Bm)
        ii = np.concatenate(idx)
        S = G @ K[np.ix_(ii, ii)] @ G.T
        err[g] = 1000.0 * math.sqrt(max(float(np.trace(S)), 0.0))
    ok = np.isfinite(err)
    by_height = []
    for z in heights_m:
        sel = ok & np.isclose(X[:, 2], z)
        by_height.append({"z_m": float(z), "n_points": int(sel.sum()),
                          "median_mm": float(np.median(err[sel])) if sel.any() else None,
                          "max_mm": float(np.max(err[sel])) if sel.any() else None})  # fmt: skip
    return {
        "x_m": [float(x_m[0]), float(x_m[1])], "y_m": [float(y_m[0]), float(y_m[1])],
        "heights_m": [float(z) for z in heights_m], "n_points": int(ok.sum()),
        "error_mm": {"median": float(np.median(err[ok])) if ok.any() else None,
                     "p95": float(np.percentile(err[ok], 95)) if ok.any() else None,
                     "max": float(np.max(err[ok])) if ok.any() else None},
        "by_height": by_height,
    }  # fmt: skip


def check_result(result: BundleResult) -> None:
    """Raise MeasurementError for a rank defect (naming the parameters by camera) or no convergence."""
    adj = result.adjustment
    if adj.rank_defect:
        by_cam: dict[str, list[str]] = {}
        for name in adj.undetermined:
            who, what = name.rsplit(".", 1)
            by_cam.setdefault(who, []).append(what)
        detail = "; ".join(f"{who}: {' '.join(w)}" for who, w in list(by_cam.items())[:6])
        raise MeasurementError(f"the calibration is undetermined (rank defect {adj.rank_defect}): {detail}")
    if adj.status != "converged":
        raise MeasurementError(f"the bundle adjustment did not converge ({adj.status}: {adj.message})")


def rms_px(r: NDArray) -> float:
    """RMS length of 2-D residuals (n, 2); nan for none."""
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) if len(r) else math.nan
