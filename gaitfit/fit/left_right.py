"""Per-camera left/right label swaps of 2D keypoint detectors, caught by the other cameras.

A 2D detector (MediaPipe BlazePose, OpenPose) can label the subject's legs the other way round
in one view, typically one that faces the subject: there ``hip_l … toe_l`` are really the right
leg's keypoints and vice versa. Fitted as they are, the robust adjustment averages the swapped
view in (a bias, not an outlier: all its joints are consistently wrong). Each camera's labels are
therefore compared with a reference and exchanged when that agrees *clearly* better:

- with a prediction (the previous frame's fit projected into every camera), the reference of
  every camera is the prediction;
- without one, the reference of camera k is the projection of what the *other* cameras
  triangulate. A swapped camera would contaminate the others' triangulation, so the cameras are
  flipped greedily, one at a time: of the cameras that pass the test against the others, the one
  whose exchange lowers the joint triangulation's residual most (cameras facing each other see
  nearly mirror images, and both can pass), re-triangulating after each flip. Fewer than half of
  the cameras are ever flipped: when a further flip would make it half or more, the frame is a
  mirror tie and nothing is flipped (without a prediction the majority's labels are kept). Fewer
  than three cameras seeing the legs: nothing is decided.

"Clearly better" (:class:`SwapRule`) with d = the median distance (px) over a camera's observed
joints to the reference: d_swapped < ``ratio`` · d_as_is, and d_as_is above ``min_px`` and above
``min_leg_fraction`` of the camera's projected leg length (hip to ankle in the reference). The
thresholds are measured (200 frames of the mean gait, two 4-camera rigs, Gaussian noise 1–4 px;
the Pose2Sim demo's OpenPose detections, 1088 × 1920 px): in views with correct labels
d_swapped / d_as_is was never below 0.88 (cross-view reference) or 0.96 (prediction of the
previous frame at 50 Hz), so ``ratio`` 0.5 leaves a wide margin; a swapped view was 30–50 px
(0.3–0.5 leg lengths) from its reference in the median, and the few swaps below 0.1 leg length
are those of overlapping legs (a side view in mid-stance), where the exchange hardly matters.
Real detections sit 15–35 px (≈ 0.1 leg length) from the cross-view reference in the Pose2Sim
demo, none of them closer when swapped. With one camera of four swapped in half of 300 frames
(1–4 px noise) 86–99 % of the swaps were found and no correct view was flipped; the misses are
overlapping legs. Cost per frame (4 cameras): 0.2 ms with a prediction, 3–7 ms without (one or
two batched triangulations).

Limit: without a prediction, two swapped cameras that face each other can be read as one
consistent other pose (12 of 100 frames with two of five cameras swapped at once, default
5-camera rig); the greedy search then flips a correct camera.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera, triangulate
from gaitfit.errors import InputError

__all__ = ["SwapRule", "exchange_left_right", "find_left_right_swaps", "left_right_permutation"]


@dataclass(frozen=True)
class SwapRule:
    """When a camera's exchanged left/right labels count as clearly better.

    Attributes
    ----------
    ratio : float
        The exchanged labels' median distance to the reference must be below ``ratio`` times the
        labels' own.
    min_px : float
        The labels' own median distance must exceed this (px): below, noise.
    min_leg_fraction : float
        … and this fraction of the camera's projected leg length (hip to ankle): a smaller
        disagreement is within a real detector's scatter and hardly moves the fit.
    min_joints : int
        A camera "sees the legs" with at least this many observed left/right joints.
    """

    ratio: float = 0.5
    min_px: float = 4.0
    min_leg_fraction: float = 0.1
    min_joints: int = 4

    def __post_init__(self) -> None:
        if not 0 < self.ratio < 1:
            raise InputError(f"SwapRule.ratio: must lie in (0, 1), got {self.ratio}")
        if self.min_px < 0 or self.min_leg_fraction < 0 or self.min_joints < 1:
            raise InputError(
                "SwapRule: min_px and min_leg_fraction must be ≥ 0 and min_joints ≥ 1, got "
                f"{self.min_px}, {self.min_leg_fraction}, {self.min_joints}"
            )


def left_right_permutation(joints: Sequence[str]) -> NDArray:
    """Index of every joint's other-side counterpart, shape (J,), int.

    ``hip_l`` ↔ ``hip_r`` and so on for every name ending in ``_l`` whose ``_r`` twin is among
    ``joints``; a joint without a twin maps to itself.
    """
    index = {n: i for i, n in enumerate(joints)}
    twin = {"_l": "_r", "_r": "_l"}
    return np.array(
        [index.get(n[:-2] + twin[n[-2:]], i) if n[-2:] in twin else i for i, n in enumerate(joints)],
        dtype=int,
    )


def exchange_left_right(
    xy: NDArray, confidence: NDArray, flip: NDArray, joints: Sequence[str]
) -> tuple[NDArray, NDArray]:
    """The keypoints with the left/right labels of the cameras ``flip`` exchanged (new arrays).

    Parameters
    ----------
    xy : ndarray, shape (K, J, 2)
        Keypoints (px).
    confidence : ndarray, shape (K, J)
    flip : ndarray of bool, shape (K,)
        Cameras whose labels are exchanged.
    joints : sequence of str, length J
    """
    perm = left_right_permutation(joints)
    flip = np.asarray(flip, bool)
    xy, confidence = np.array(xy, dtype=float), np.array(confidence, dtype=float)
    xy[flip] = xy[flip][:, perm]
    confidence[flip] = confidence[flip][:, perm]
    return xy, confidence


def find_left_right_swaps(
    xy: NDArray,
    confidence: NDArray,
    cameras: Sequence[Camera],
    joints: Sequence[str],
    min_confidence: float,
    predicted: NDArray | None = None,
    rule: SwapRule = SwapRule(),
) -> NDArray:
    """Cameras whose left/right labels are swapped in this frame, shape (K,), bool.

    Parameters
    ----------
    xy : ndarray, shape (K, J, 2)
        The subject's keypoints in every camera (px; nan where not detected).
    confidence : ndarray, shape (K, J)
    cameras : sequence of Camera, length K
    joints : sequence of str, length J
        Joint names; left/right twins end in ``_l`` / ``_r``.
    min_confidence : float
        Keypoints below it are not compared.
    predicted : ndarray, shape (K, J, 2), optional
        The previous frame's fit projected into every camera (px). Without it the cameras are
        compared with each other (see the module docstring).
    rule : SwapRule

    Returns
    -------
    ndarray of bool, shape (K,)
        True for the cameras whose labels should be exchanged; never all cameras that see the
        legs (then the prediction, not the detector, is the mirror image).
    """
    K, J = len(cameras), len(joints)
    xy, confidence = np.asarray(xy, float), np.asarray(confidence, float)
    if xy.shape != (K, J, 2) or confidence.shape != (K, J):
        raise InputError(
            f"xy must be (K, J, 2) = ({K}, {J}, 2) and confidence (K, J); got {xy.shape}, {confidence.shape}"
        )
    if predicted is not None and np.shape(predicted) != (K, J, 2):
        raise InputError(f"predicted must be (K, J, 2) = ({K}, {J}, 2), got {np.shape(predicted)}")
    perm = left_right_permutation(joints)
    paired = perm != np.arange(len(joints))
    ok = (confidence >= min_confidence) & (confidence > 0) & np.all(np.isfinite(xy), axis=-1)
    seeing = (ok & paired).sum(axis=1) >= rule.min_joints
    flip = np.zeros(K, bool)
    if predicted is not None:
        flip = _clearly_swapped(xy, ok, np.asarray(predicted, float), perm, joints, rule) & seeing
        return flip if flip.sum() < seeing.sum() else np.zeros_like(flip)
    if seeing.sum() < 3:
        return flip
    weights = np.where(ok & seeing[:, None], np.sqrt(np.clip(confidence, 0.0, None)), 0.0)
    while (k := _next_flip(xy, ok, weights, flip, seeing, cameras, perm, joints, rule)) is not None:
        if 2 * (flip.sum() + 1) >= seeing.sum():
            return np.zeros_like(flip)  # half or more would disagree with the rest: a mirror tie
        flip[k] = True
    return flip


def _next_flip(
    xy: NDArray,
    ok: NDArray,
    weights: NDArray,
    flip: NDArray,
    seeing: NDArray,
    cameras: Sequence[Camera],
    perm: NDArray,
    joints: Sequence[str],
    rule: SwapRule,
) -> int | None:
    """One greedy step: the camera whose exchange lowers the joint residual most and is clear.

    With the flips so far applied, one batched triangulation gives (a) the joint triangulation of
    all cameras as they are and with each candidate camera exchanged — its cost is the sum over
    the cameras of their median reprojection error (px), so every view counts once and a few bad
    joints do not decide — and (b) for each candidate the triangulation of the *other* cameras,
    the reference of the :class:`SwapRule` test. Of the candidates that lower the cost and pass
    the test, the one with the lowest cost is returned; None when there is none.
    """
    cur = np.where(flip[:, None, None], xy[:, perm], xy)
    cur_ok = np.where(flip[:, None], ok[:, perm], ok)
    cur_w = np.where(flip[:, None], weights[:, perm], weights)
    cand = np.flatnonzero(seeing & ~flip)
    n = cand.size
    pts2d = np.repeat(np.swapaxes(cur, 0, 1)[None], 1 + 2 * n, axis=0)  # (B, J, K, 2)
    w = np.repeat(cur_w.T[None], 1 + 2 * n, axis=0)  # (B, J, K)
    for i, k in enumerate(cand):
        pts2d[1 + i, :, k], w[1 + i, :, k] = cur[k, perm], cur_w[k, perm]  # camera k exchanged
        w[1 + n + i, :, k] = 0.0  # camera k left out
    tri = triangulate(list(cameras), pts2d, w, iterations=2)
    per_view = np.stack([_row_median(tri.reprojection_px[b].T) for b in range(1 + n)])  # (1 + n, K)
    cost = np.where(np.isfinite(per_view) & seeing, per_view, 0.0).sum(axis=1)
    ref = np.full(cur.shape, np.nan)
    for i, k in enumerate(cand):
        ref[k] = cameras[int(k)].project(tri.points[1 + n + i])
    clear = _clearly_swapped(cur, cur_ok, ref, perm, joints, rule)[cand] & (cost[1:] < cost[0])
    if not clear.any():
        return None
    return int(cand[np.argmin(np.where(clear, cost[1:], np.inf))])


def _clearly_swapped(
    xy: NDArray,
    ok: NDArray,
    ref: NDArray,
    perm: NDArray,
    joints: Sequence[str],
    rule: SwapRule,
) -> NDArray:
    """Which cameras (K,) agree clearly better with ``ref`` (K, J, 2) exchanged, by :class:`SwapRule`."""
    ref_ok = np.all(np.isfinite(ref), axis=-1)
    as_is = _row_median(np.where(ok & ref_ok, np.linalg.norm(xy - ref, axis=-1), np.nan))
    swapped = _row_median(np.where(ok[:, perm] & ref_ok, np.linalg.norm(xy[:, perm] - ref, axis=-1), np.nan))
    j = {n: i for i, n in enumerate(joints)}
    sides = [s for s in "lr" if f"hip_{s}" in j and f"ankle_{s}" in j]
    legs = [np.full(len(xy), np.nan)] + [
        np.linalg.norm(ref[:, j[f"hip_{s}"]] - ref[:, j[f"ankle_{s}"]], axis=-1) for s in sides
    ]
    leg_px = _row_median(np.stack(legs, axis=1))
    threshold = np.maximum(rule.min_px, rule.min_leg_fraction * np.nan_to_num(leg_px))
    with np.errstate(invalid="ignore"):
        clear = (swapped < rule.ratio * as_is) & (as_is > threshold)
    return clear


def _row_median(d: NDArray) -> NDArray:
    """Median over the last axis ignoring nan, nan for rows without a finite value (no warning)."""
    s = np.sort(d, axis=-1)  # nan sorts last
    n = np.isfinite(d).sum(axis=-1)
    rows = np.arange(d.shape[0])
    lo = s[rows, np.maximum(n - 1, 0) // 2]
    hi = s[rows, np.maximum(n // 2, 0)]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)
