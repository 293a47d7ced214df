"""The subject's path, heading, side-view master camera and body height from the head (ch. 9.3, R9.4).

The head centres of all cameras that see the subject are triangulated frame by frame
(:func:`gaitfit.camera.triangulate`); the path on the floor is the triangulated head with z set
to 0, smoothed by a zero-phase local quadratic fit (Savitzky–Golay) over about one stride. The
velocity is the slope of a local straight-line fit over the same window: a quadratic's slope
follows the head's sideways sway at the trial's ends, where the window is one-sided (heading p95
4.8° → 1.9° on a 75-frame mean gait, 9.5° → 1.4° on test_small.c3d). The heading is the
velocity's direction (0 = towards +x, counter-clockwise positive, DESIGN §3). The master camera
sees the subject in most frames most nearly from the side: the largest mean over frames of |sin|
of the angle between its horizontal line of sight to the subject and the heading, a frame
counting only where the camera sees the head. The body height is the median height of the
triangulated top of the head. On a treadmill (the head travels slower than 0.25 m/s) the head
does not tell the heading.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera, triangulate
from gaitfit.errors import MeasurementError
from gaitfit.init.head import HeadObservation

__all__ = ["TREADMILL_SPEED", "HeadTrack", "track_head"]

TREADMILL_SPEED = 0.25
"""Below this median head speed (m/s) the subject walks on the spot: a treadmill."""
OUTLIER_PX = 5.0
"""A view's head further than this (px) and half a head from the triangulated one is left out."""


@dataclass(frozen=True)
class HeadTrack:
    """The head's track of a trial.

    ``head`` (F, 3): triangulated head centre (m; nan where fewer than two cameras see it);
    ``path`` (F, 2): the smoothed floor position; ``velocity`` (F, 2): m/s; ``heading`` (F,): rad;
    ``views`` (F,): cameras used; ``reprojection_px`` (F,): RMS reprojection error of the
    triangulation; ``master``: index of the master camera; ``side_view`` (K,): each camera's
    side-view score; ``height_m``: body height from the top of the head (nan if never seen);
    ``treadmill``: the head does not travel (median speed < :data:`TREADMILL_SPEED`); the head
    then cannot tell the heading: ``heading`` and ``side_view`` are nan and ``master`` is −1
    (:func:`gaitfit.init.phase.best_leg_view` picks a camera from the legs instead); ``seen``
    (F, K) bool: the views whose head was used — found, not cut by the image border, not left out
    as an outlier (in a frame with one such view nothing is triangulated).
    """

    head: NDArray
    path: NDArray
    velocity: NDArray
    heading: NDArray
    views: NDArray
    reprojection_px: NDArray
    master: int
    side_view: NDArray
    height_m: float
    treadmill: bool
    seen: NDArray


def _smooth(values: NDArray, fps: float, window_s: float, deriv: int) -> NDArray:
    n = values.shape[0]
    w = int(round(window_s * fps)) | 1
    w = min(w, n if n % 2 else n - 1)
    if w < 5:
        return np.gradient(values, axis=0) * fps if deriv else values.copy()
    order = 1 if deriv else 2  # the velocity from a straight line: see the module docstring
    from scipy.signal import savgol_filter  # 1.7 s to import: only where it is used

    return savgol_filter(values, w, order, deriv=deriv, delta=1.0 / fps, axis=0, mode="interp")


def track_head(
    cameras: Sequence[Camera],
    heads: Sequence[Sequence[HeadObservation]],
    fps: float,
    *,
    window_s: float = 1.2,
) -> HeadTrack:
    """Triangulate, smooth and orient the head track of a trial.

    Parameters
    ----------
    cameras : sequence of Camera, length K
    heads : sequence over F frames of sequences over K cameras of HeadObservation
    fps : float
    window_s : float
        Length of the smoothing window (s), about one stride.

    Raises
    ------
    MeasurementError
        Fewer than 2 frames in which two cameras see the head.
    """
    F, K = len(heads), len(cameras)
    xy = np.full((F, K, 2), np.nan)
    top = np.full((F, K, 2), np.nan)
    for f, row in enumerate(heads):
        for k, o in enumerate(row):
            if o.present:
                xy[f, k], top[f, k] = o.xy, o.top
    seen_per_camera = np.isfinite(xy[..., 0]).sum(axis=0)
    tri = triangulate(cameras, xy)
    # the view whose "head" is furthest off the triangulated one, if by more than half a head (a
    # silhouette cut by the image border, whose top is a shoulder), is left out and the head
    # triangulated again, until every view agrees or two are left
    rows = np.array([[o.rows if o.present else 0 for o in row] for row in heads], dtype=float)
    limit = np.maximum(OUTLIER_PX, 0.5 * rows)
    for _ in range(max(0, K - 2)):
        excess = np.nan_to_num(np.asarray(tri.reprojection_px, dtype=float) / limit, nan=0.0)
        worst = np.argmax(excess, axis=1)
        drop = (excess[np.arange(F), worst] > 1.0) & (np.isfinite(xy[..., 0]).sum(axis=1) > 2)
        if not drop.any():
            break
        xy[np.flatnonzero(drop), worst[drop]] = np.nan
        top[np.flatnonzero(drop), worst[drop]] = np.nan
        tri = triangulate(cameras, xy)
    head = np.asarray(tri.points, dtype=float)
    ok = np.all(np.isfinite(head), axis=1)
    if ok.sum() < 2:
        per_camera = ", ".join(f"{c.name} {int(n)}" for c, n in zip(cameras, seen_per_camera, strict=True))
        raise MeasurementError(
            f"the head is seen by two cameras in {int(ok.sum())} of {F} frames: no path of the subject "
            f"(frames with a head per camera: {per_camera}; is someone walking in view of two cameras?)"
        )
    frames = np.arange(F)
    floor = np.stack([np.interp(frames, frames[ok], head[ok, i]) for i in range(2)], axis=1)
    path = _smooth(floor, fps, window_s, 0)
    velocity = _smooth(floor, fps, window_s, 1)
    speed = float(np.median(np.linalg.norm(velocity, axis=1)))
    treadmill = speed < TREADMILL_SPEED
    # on a treadmill the head does not travel and cannot tell the heading (its sideways sway was
    # tried: 46° off on the treadmill_events trial, fore-aft drift dominates); nan, no master
    heading = np.full(F, np.nan) if treadmill else np.unwrap(np.arctan2(velocity[:, 1], velocity[:, 0]))
    side = np.zeros(K)
    seen = np.isfinite(xy[..., 0])
    for k, cam in enumerate(cameras):
        d = path - np.asarray(cam.position, float)[:2]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        u = np.stack([np.cos(heading), np.sin(heading)], axis=1)
        sin = np.abs(d[:, 0] * u[:, 1] - d[:, 1] * u[:, 0])
        side[k] = float(np.mean(np.where(seen[:, k], sin, 0.0)))
    if treadmill:
        side[:] = np.nan
    tops = np.asarray(triangulate(cameras, top).points, dtype=float)[:, 2]
    height = float(np.nanmedian(tops)) if np.isfinite(tops).any() else float("nan")
    rp = np.asarray(tri.reprojection_px, dtype=float)
    used = np.isfinite(rp).sum(axis=1)
    reproj = np.full(F, np.nan)
    reproj[ok] = np.sqrt(np.nansum(rp[ok] ** 2, axis=1) / np.maximum(used[ok], 1))
    return HeadTrack(
        head, path, velocity, heading, np.asarray(tri.n_views), reproj,
        -1 if treadmill else int(np.argmax(side)), side, height, treadmill, seen,
    )
