"""Stage 3 of ``gaitfit analyze``: what every frame is fitted to — silhouettes and keypoints.

The silhouettes of every camera image, bit-packed (a 640×480 mask is 38 kB): segmented inside the
box that holds the subject at its starting state (or taken from the whole-image segmentation of the
automatic start, or given with ``--masks``); with ``--observations contours+keypoints`` also the
subject's 2D keypoints, the person nearest the starting state in every camera.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from gaitfit.body import BodyModel, landmark_positions, load_model
from gaitfit.camera import Camera
from gaitfit.errors import InputError
from gaitfit.fit.keypoints import frame_subject
from gaitfit.image import ColourSegmenter, IlluminationTracker
from gaitfit.pipeline.analyze_inputs import AnalyzeInputs

if TYPE_CHECKING:
    from gaitfit.pipeline.start_process import PendingStart

__all__ = ["FrameObservations", "frame_observations", "subject_boxes", "subject_keypoints", "tracking_boxes"]

log = logging.getLogger(__name__)

#: One frame's keypoints of the subject: xy (K, J, 2) px and confidence (K, J), or None.
FrameKeypoints = tuple[np.ndarray, np.ndarray] | None
#: A segmentation box (x0, y0, x1, y1) px, or None: the whole image.
Box = tuple[int, int, int, int] | None


@dataclass(frozen=True)
class FrameObservations:
    """What the frames are fitted to.

    ``packed`` per frame and camera the bit-packed silhouette (``np.packbits`` of the mask);
    ``overlay_images`` the camera images of the overlay frames (frame → camera → RGB);
    ``keypoints`` per frame the subject's keypoints (all None without keypoint observations);
    ``seconds`` of the segmentation pass (None where the automatic start segmented).
    """

    packed: list[list[np.ndarray]]
    overlay_images: dict[int, dict[str, np.ndarray]]
    keypoints: list[FrameKeypoints]
    seconds: float | None


def subject_boxes(
    model: BodyModel, cameras: Sequence[Camera], x: np.ndarray, lengths: np.ndarray, height_m: float
) -> list[Box]:
    """Image boxes (x0, y0, x1, y1) px that hold the whole subject at state x, one per camera.

    The projection of a body-sized box around the pelvis: ±0.8 m horizontally (arms swinging,
    a foot a step ahead), from 0.1 m below the floor to 1.2 body heights, plus 8 px. None
    for a camera the box reaches behind (segment the whole image there).
    """
    p = landmark_positions(model, x, lengths, ("pelvis",))[0]
    dx = np.array([-0.8, 0.8])
    corners = np.array(
        [[p[0] + a, p[1] + b, z] for a in dx for b in dx for z in (-0.1, 1.2 * height_m)], dtype=float
    )
    out: list[Box] = []
    for cam in cameras:
        if np.any(cam.world_to_camera(corners)[:, 2] <= 0.05):
            out.append(None)
            continue
        q = cam.project(corners)
        x0, y0 = np.floor(q.min(axis=0)).astype(int) - 8
        x1, y1 = np.ceil(q.max(axis=0)).astype(int) + 8
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cam.width), min(y1, cam.height)
        out.append((int(x0), int(y0), int(x1), int(y1)) if x1 > x0 and y1 > y0 else None)
    return out


def tracking_boxes(
    cameras: Sequence[Camera], height_m: float
) -> Callable[[np.ndarray, np.ndarray], list[Box]]:
    """``boxes(x, lengths)``: a frame's segmentation boxes (:func:`subject_boxes`) at state x.

    All None where x is not finite (no state: segment the whole image).
    """
    legs = load_model("legs")
    none: list[Box] = [None] * len(cameras)

    def boxes(x: np.ndarray, lengths: np.ndarray) -> list[Box]:
        return subject_boxes(legs, cameras, x, lengths, height_m) if np.isfinite(x).all() else none

    return boxes


def subject_keypoints(
    kp_dir: Path,
    cameras: Sequence[Camera],
    n_frames: int,
    model: BodyModel,
    x0: np.ndarray,
    lengths: np.ndarray,
    min_confidence: float,
) -> list[FrameKeypoints]:
    """The subject's 2D keypoints (xy (K, J, 2), confidence (K, J)) per frame, for contours+keypoints.

    In every camera the person nearest the projection of the frame's starting state (the keypoint
    fit) is taken, and a camera whose left/right labels are swapped against it is corrected, as the
    keypoint fit does (:func:`gaitfit.fit.keypoints.frame_subject`).
    """
    from gaitfit.io.keypoints import read_keypoints_dir
    from gaitfit.pipeline.fit_keypoints import candidates_from_sequences

    seqs = read_keypoints_dir(kp_dir)
    missing = [c.name for c in cameras if c.name not in seqs]
    if missing:
        raise InputError(f"{kp_dir}: no keypoint folder for camera {missing[0]!r}")
    cand = candidates_from_sequences([seqs[c.name] for c in cameras])
    out: list[FrameKeypoints] = [None] * n_frames
    for i, f in enumerate(cand.frames):
        if not 0 <= f < n_frames:
            continue
        predicted = None
        if np.all(np.isfinite(x0[f])):
            w = landmark_positions(model, x0[f], lengths, cand.joints)
            predicted = np.stack([cam.project(w) for cam in cameras])
        people = cand.people[i]
        xy, conf, flip = frame_subject(people, predicted, predicted, cameras, cand.joints, min_confidence)
        if flip.any():
            names = [cameras[int(k)].name for k in np.flatnonzero(flip)]
            log.debug("frame %d: left/right labels exchanged in %s", f, names)
        out[f] = xy, conf
    return out


def _segment_camera(
    inputs: AnalyzeInputs,
    k: int,
    boxes: Callable[[int], list[Box]],
    overlay_at: set[int],
    done: Callable[[], None],
) -> tuple[list[np.ndarray], dict[int, np.ndarray]]:
    """One camera's images segmented in order (its illumination tracker follows the recording).

    ``boxes(f)`` gives frame f's boxes (one per camera). Returns every frame's bit-packed mask and
    the images of the overlay frames; ``done`` is called after every frame.
    """
    name = inputs.streams.cameras[k]
    packed, overlay_images = [], {}
    segmenter = ColourSegmenter()
    light = IlluminationTracker(inputs.backgrounds[name])
    frames = inputs.streams.streams[name].iter_frames(0, inputs.n_frames)
    try:
        for f, image in enumerate(frames):
            if inputs.given is not None:
                mask = inputs.given.mask(f, k)
            else:
                box = boxes(f)[k]
                mask = segmenter.segment(image, light.model, roi=box).mask_
                light.update(image, mask, box)
            packed.append(np.packbits(mask))
            if f in overlay_at:
                overlay_images[f] = image
            done()
    finally:
        frames.close()
    return packed, overlay_images


def _segment_in_boxes(
    inputs: AnalyzeInputs,
    boxes: Callable[[int], list[Box]],
    overlay_at: set[int],
    progress: Callable[[int, int], None] | None,
    threads: int = 1,
) -> tuple[list[list[np.ndarray]], dict[int, dict[str, np.ndarray]]]:
    """Every camera image segmented inside the subject's box ``boxes(f)[k]`` (or its given mask), bit-packed.

    The cameras are independent (each its own video and illumination tracker), so ``threads``
    of them are decoded and segmented at the same time (decoding, OpenCV and the segmenter's
    compiled kernel run without the interpreter lock); the masks do not depend on it.
    """
    F, K, names = inputs.n_frames, len(inputs.cameras), inputs.streams.cameras
    lock = threading.Lock()
    count = [0]

    def done() -> None:
        with lock:
            count[0] += 1
            if progress is not None and count[0] % K == 0:
                progress(count[0] // K, 2 * F)

    n_threads = max(1, min(threads, K))
    # the cameras are the parallel work: OpenCV's own thread pool in every camera thread only
    # contends for the cores (the same masks; f100's segmentation 5–10 % less CPU without it)
    opencv_threads = cv2.getNumThreads()
    if n_threads > 1:
        cv2.setNumThreads(0)
    try:
        with ThreadPoolExecutor(n_threads) as pool:
            cams = list(pool.map(lambda k: _segment_camera(inputs, k, boxes, overlay_at, done), range(K)))
    finally:
        cv2.setNumThreads(opencv_threads)
    packed = [[cams[k][0][f] for k in range(K)] for f in range(F)]
    overlay_images = {f: {names[k]: cams[k][1][f] for k in range(K)} for f in sorted(cams[0][1])}
    return packed, overlay_images


def frame_observations(
    inputs: AnalyzeInputs,
    pending: PendingStart,
    overlay_at: set[int],
    keypoints_min_confidence: float | None,
    progress: Callable[[int, int], None] | None = None,
    threads: int = 1,
) -> FrameObservations:
    """The silhouettes (and with ``keypoints_min_confidence``, the keypoints) of every frame.

    The segmentation boxes are the ones the start tracked the subject in where it gives them
    (the keypoint start: ``pending.boxes``, possibly while it still runs), else those of the
    start values. The segmentation pass is the first half of ``progress`` (skipped where the
    automatic start segmented every image already); ``threads`` cameras are segmented at a time.
    """
    F = inputs.n_frames
    none: list[Box] = [None] * len(inputs.cameras)
    seconds = None
    if pending.tracked:
        t = time.perf_counter()
        packed, overlay_images = _segment_in_boxes(
            inputs, lambda f: pending.boxes(f) or none, overlay_at, progress, threads
        )
        seconds = time.perf_counter() - t
    start = pending.result()
    if not pending.tracked and start.segmented is not None:
        packed, overlay_images = start.segmented.packed, start.segmented.overlay_images
    elif not pending.tracked:
        t = time.perf_counter()
        at = tracking_boxes(inputs.cameras, start.height_m)
        boxes = [at(x, start.lengths) for x in start.x]
        packed, overlay_images = _segment_in_boxes(inputs, boxes.__getitem__, overlay_at, progress, threads)
        seconds = time.perf_counter() - t
    keypoints: list[FrameKeypoints] = [None] * F
    if keypoints_min_confidence is not None:
        legs = load_model("legs")
        keypoints = subject_keypoints(
            inputs.keypoints_dir, inputs.cameras, F, legs, start.x, start.lengths, keypoints_min_confidence
        )
    return FrameObservations(packed, overlay_images, keypoints, seconds)
