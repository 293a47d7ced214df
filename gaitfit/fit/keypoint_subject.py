"""Which detected person is the subject, per frame and camera, and their left/right labels.

A 2D detector gives every person it sees; the keypoint fit (:mod:`gaitfit.fit.keypoints`) needs the
subject's joints in every camera. With the previous frame's fit the person nearest its projection
is taken, without one the cameras agree on a person by triangulation; a camera whose detector
swapped the subject's sides is corrected (:mod:`gaitfit.fit.left_right`).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera, triangulate
from gaitfit.fit.left_right import exchange_left_right, find_left_right_swaps, left_right_permutation
from gaitfit.io.keypoints import choose_person

__all__ = ["choose_subject", "frame_subject"]

log = logging.getLogger(__name__)


def choose_subject(
    people: Sequence[NDArray],
    predicted: NDArray | None,
    cameras: Sequence[Camera],
    joints: Sequence[str],
    min_confidence: float,
) -> tuple[NDArray, NDArray]:
    """The subject's joints in every camera: xy (K, J, 2), confidence (K, J).

    With a prediction (the previous frame's fit projected), each camera takes the person nearest
    to it, but none farther than one projected leg length (hip to ankle): a view that shows only
    somebody else gives no observations. Nearest counts the prediction as it is or mirrored
    (left and right exchanged), whichever is nearer: a view whose detector swapped the subject's
    sides is still the subject (the swap is caught afterwards, :mod:`gaitfit.fit.left_right`).
    Without a prediction each camera first takes its most confident person; then every camera
    with several people takes the one nearest the projection of what the *other* cameras
    triangulate, so a bystander is not picked in one view while the subject is picked in the
    others.
    """
    K = len(people)
    J = people[0].shape[1] if K else 0
    idx = np.arange(J)
    if predicted is None:
        predicted = _cross_view_prediction(people, cameras, min_confidence)
    xy = np.full((K, J, 2), np.nan)
    conf = np.zeros((K, J))
    j = {n: i for i, n in enumerate(joints)}
    perm = left_right_permutation(joints)
    for k, cand in enumerate(people):
        if cand.shape[0] == 0:
            continue
        pred = None if predicted is None else predicted[k]
        i = choose_person(cand, pred, idx, min_confidence=min_confidence)
        if i is None:
            continue
        if pred is not None:
            mirrored = choose_person(cand, pred[perm], idx, min_confidence=min_confidence)
            dist = _median_distance(cand[i], pred, min_confidence)
            dist_mirrored = _median_distance(cand[mirrored], pred[perm], min_confidence)
            if dist_mirrored < dist:
                i, dist = mirrored, dist_mirrored
            legs = [float(np.linalg.norm(pred[j[f"hip_{s}"]] - pred[j[f"ankle_{s}"]])) for s in "lr"]
            limit = _median(legs)
            if np.isfinite(dist) and np.isfinite(limit) and dist > limit:
                log.debug("camera %d: nearest person %.0f px from the prediction (limit %.0f px); none taken",
                          k, dist, limit)  # fmt: skip
                continue
        xy[k], conf[k] = cand[i, :, :2], cand[i, :, 2]
    conf = np.where(np.all(np.isfinite(xy), axis=-1), conf, 0.0)
    return xy, conf


def _median_distance(person: NDArray, pred: NDArray, min_confidence: float) -> float:
    """Median px distance of one person's keypoints (J, 3) to predicted points (J, 2); nan if none shared."""
    ok = (person[:, 2] >= min_confidence) & np.all(np.isfinite(pred), axis=-1)
    ok &= np.all(np.isfinite(person), axis=-1)
    return _median(np.linalg.norm(person[ok, :2] - pred[ok], axis=-1))


def _median(values: NDArray | Sequence[float]) -> float:
    """The median of the values that are not nan (nan if none): ``np.nanmedian``'s, for a tenth.

    The middle value, or the mean (a + b)/2 of the two middle ones, as numpy's median takes it.
    """
    v = np.sort(np.asarray(values, dtype=float))  # nan sorts last
    n = int(np.count_nonzero(~np.isnan(v)))
    if n == 0:
        return float("nan")
    return float(v[n // 2]) if n % 2 else float((v[n // 2 - 1] + v[n // 2]) / 2.0)


#: Cameras' people combined at most this many ways when the cameras agree on a person (ch. 9.3).
MAX_COMBINATIONS = 256


def _cross_view_prediction(
    people: Sequence[NDArray], cameras: Sequence[Camera], min_confidence: float
) -> NDArray | None:
    """Per camera, the projection of the person the cameras agree on (K, J, 2); None with one each.

    Every way of taking one person per camera (up to :data:`MAX_COMBINATIONS`) is triangulated;
    the combinations whose median reprojection error is within twice the best one (or 5 px of
    it) are consistent — one person seen by every camera —, and of those the most confident is
    taken. A person listed in only some views, or an inconsistent mix of people, reprojects far
    worse than the same person in all views. With more combinations the most confident person
    of each camera is triangulated instead.
    """
    if all(c.shape[0] <= 1 for c in people):
        return None
    K = len(people)
    J = next(c.shape[1] for c in people if c.shape[0])
    options = [range(c.shape[0]) if c.shape[0] else range(-1, 0) for c in people]
    if int(np.prod([len(o) for o in options])) > MAX_COMBINATIONS:
        best = [int(np.argmax(np.nansum(c[:, :, 2], axis=1))) if c.shape[0] else -1 for c in people]
        combos = [tuple(best)]
    else:
        combos = list(itertools.product(*options))
    chosen = np.full((len(combos), K, J, 3), np.nan)
    for n, combo in enumerate(combos):
        for k, i in enumerate(combo):
            if i >= 0:
                chosen[n, k] = people[k][i]
    conf = chosen[..., 2]
    weights = np.where(conf >= min_confidence, np.sqrt(np.clip(np.nan_to_num(conf), 0, None)), 0.0)
    tri = triangulate(list(cameras), np.swapaxes(chosen[..., :2], 1, 2), np.swapaxes(weights, 1, 2))
    err = np.where(np.swapaxes(weights, 1, 2) > 0, tri.reprojection_px, np.nan)  # (C, J, K)
    with np.errstate(all="ignore"):
        score = np.array([np.nanmedian(e) if np.isfinite(e).any() else np.inf for e in err])
    if not np.isfinite(score).any():
        return None
    top = float(np.min(score))
    consistent = np.flatnonzero(score <= max(2.0 * top, top + 5.0))
    total = np.nansum(np.where(weights > 0, conf, 0.0), axis=(1, 2))
    pick = int(consistent[np.argmax(total[consistent])])
    points = tri.points[pick]  # (J, 3)
    return np.stack([cam.project(points) for cam in cameras])


def frame_subject(
    people: Sequence[NDArray],
    predicted: NDArray | None,
    reference: NDArray | None,
    cameras: Sequence[Camera],
    joints: Sequence[str],
    min_confidence: float,
    check_left_right: bool = True,
) -> tuple[NDArray, NDArray, NDArray]:
    """The subject's keypoints of one frame, left/right corrected, and the cameras exchanged.

    Parameters
    ----------
    people : sequence of ndarray, one (P, J, 3) per camera
        The frame's candidates (:class:`KeypointCandidates` ``people[f]``).
    predicted : ndarray, shape (K, J, 2), or None
        Chooses the person (:func:`choose_subject`).
    reference : ndarray, shape (K, J, 2), or None
        Judges left and right (:func:`gaitfit.fit.left_right.find_left_right_swaps`): a
        prediction for this very frame (the previous frame's fit, the frame's start state), not
        an older one, which has moved on; None compares the cameras with each other.
    check_left_right : bool, optional
        False: labels as the detector gave them.

    Returns
    -------
    xy : ndarray, shape (K, J, 2)
    confidence : ndarray, shape (K, J)
    exchanged : ndarray of bool, shape (K,)
    """
    xy, conf = choose_subject(people, predicted, cameras, joints, min_confidence)
    flip = np.zeros(len(cameras), bool)
    if check_left_right:
        flip = find_left_right_swaps(xy, conf, cameras, joints, min_confidence, reference)
    if flip.any():
        xy, conf = exchange_left_right(xy, conf, flip, joints)
    return xy, conf, flip
