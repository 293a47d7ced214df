"""Which detected person is the subject, per frame and camera, and their left/right labels.

A 2D detector gives every person it sees; the keypoint fit (:mod:`gaitfit.fit.keypoints`) needs the
subject's joints in every camera. With the previous frame's fit the person nearest its projection
is taken, without one the cameras agree on a person by triangulation; a camera whose detector
swapped the subject's sides is corrected (:mod:`gaitfit.fit.left_right`).
"""

from __future__ import annotations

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


def _cross_view_prediction(
    people: Sequence[NDArray], cameras: Sequence[Camera], min_confidence: float
) -> NDArray | None:
    """Per camera, the projection of what the other cameras triangulate (K, J, 2).

    The most confident person of every *other* camera is triangulated; None when no camera shows
    several people.
    """
    if all(c.shape[0] <= 1 for c in people):
        return None
    K = len(people)
    J = next(c.shape[1] for c in people if c.shape[0])
    best = np.full((K, J, 3), np.nan)
    for k, cand in enumerate(people):
        if cand.shape[0]:
            best[k] = cand[np.argmax(np.nansum(cand[:, :, 2], axis=1))]
    weights = np.where(best[..., 2] >= min_confidence, np.sqrt(np.clip(best[..., 2], 0, None)), 0.0)
    predicted = np.full((K, J, 2), np.nan)
    for k in range(K):
        others = [m for m in range(K) if m != k]
        if len(others) < 2:
            continue
        pts = triangulate(
            [cameras[m] for m in others],
            np.swapaxes(best[others, :, :2], 0, 1),
            np.swapaxes(weights[others], 0, 1),
        ).points
        predicted[k] = cameras[k].project(pts)
    return predicted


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
