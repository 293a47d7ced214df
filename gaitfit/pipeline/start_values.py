"""Stage 2 of ``gaitfit analyze``: the starting state of every frame and the segment lengths.

From the keypoint fit of ``keypoints/`` (in memory, with its segment lengths), from an
``angles.csv`` (``--init FILE``), or from the images alone (``--init auto``, ch. 9: every image
segmented whole, the heads tracked, the phase of the legs, the mean gait on the track; with the
heel strikes marked by hand for ``manual``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.camera.checks import check_cameras_clear_of_path
from gaitfit.camera.stack import camera_stack
from gaitfit.errors import InputError
from gaitfit.init.auto import AutoStart
from gaitfit.io.results import read_angles_csv
from gaitfit.pipeline.analyze_inputs import AnalyzeInputs
from gaitfit.pipeline.auto_stage import SegmentedTrial, run_automatic_start, segment_whole
from gaitfit.pipeline.fit_keypoints import FitKeypointsOptions, fit_keypoints
from gaitfit.pipeline.frame_observations import tracking_boxes
from gaitfit.pipeline.options import AnalyzeOptions
from gaitfit.pipeline.start_process import OnBoxes, PendingStart, ReadyStart, StartProcess

__all__ = ["StartValues", "pending_start", "start_values"]


@dataclass(frozen=True)
class StartValues:
    """The analysis's starting point, in the DOFs and lengths of the ``legs`` model.

    ``x`` (F, n_dof) rad / m, NaN in frames without a start; ``lengths`` (L,) m with their σ̂
    ``lengths_sd`` (0 where not estimated) and ``lengths_source`` (where each came from);
    ``height_m`` the body height; ``auto`` the automatic start (ch. 9) and ``segmented`` the
    whole-image segmentation it came from (both None unless from the images alone); ``timings``
    seconds of its steps for ``fit.json``.
    """

    x: np.ndarray
    lengths: np.ndarray
    lengths_sd: np.ndarray
    lengths_source: dict[str, str]
    height_m: float
    auto: AutoStart | None
    segmented: SegmentedTrial | None
    timings: dict[str, float]


def _from_images(
    inputs: AnalyzeInputs, overlay_at: set[int], progress: Callable[[int, int], None] | None
) -> StartValues:
    """The automatic start (ch. 9): nothing is known of the subject, every image is segmented whole."""
    F = inputs.n_frames
    half = None if progress is None else (lambda d: progress(d, 2 * F))  # segmentation: the first half
    seg = segment_whole(inputs.streams, inputs.backgrounds, overlay_at, half, inputs.given)
    t1 = time.perf_counter()
    model = load_model("legs_cones")
    auto = run_automatic_start(
        str(inputs.trial), model, list(inputs.cameras), seg, inputs.fps, inputs.meta.subject_height_m,
        inputs.manual,
    )  # fmt: skip
    legs = load_model("legs")
    where = auto.summary["body_height_m"]["source"]
    timings = {"segmentation_s": seg.seconds, "heads_s": seg.head_seconds, "init_s": time.perf_counter() - t1}
    lengths_source = {n: f"body height ({where})" for n in legs.length_names}
    sd = np.zeros(len(legs.length_names))
    return StartValues(auto.x, auto.lengths, sd, lengths_source, auto.height_m, auto, seg, timings)


def _from_keypoints_or_file(
    inputs: AnalyzeInputs, init: str | Path | None, on_boxes: OnBoxes | None = None
) -> StartValues:
    """The keypoint fit's states and lengths, or an ``angles.csv`` (with the keypoint fit's lengths).

    ``on_boxes(f, boxes)`` gets every frame's segmentation boxes as the keypoint fit tracks the
    subject (:func:`~gaitfit.pipeline.frame_observations.tracking_boxes`; keypoint start only).
    """
    t1 = time.perf_counter()
    legs = load_model("legs")
    height = float(inputs.meta.subject_height_m or 1.75)
    kp_dir = inputs.keypoints_dir
    kp_run = None
    if inputs.start == "keypoints" or kp_dir.is_dir():
        # one chain: it runs beside the segmentation, which takes every frame's boxes as it comes
        kp_options = FitKeypointsOptions(fps=inputs.fps, height_m=height, chunk_frames=None)
        on_frame = None
        if on_boxes is not None and inputs.start == "keypoints":
            boxes_at = tracking_boxes(inputs.cameras, height)
            on_frame = lambda f, x, lengths: on_boxes(f, boxes_at(x, lengths))  # noqa: E731
        kp_run = fit_keypoints(kp_dir, inputs.cameras_path, kp_options, on_frame=on_frame)
        x0 = kp_run.result.x
        lengths, lengths_sd, lengths_source = kp_run.lengths_start()
    if inputs.start == "file":
        assert init is not None
        x0 = read_angles_csv(init, legs)["x"]
        if kp_run is None:
            lengths = lengths_from_height(legs, height)
            lengths_sd = np.zeros(len(legs.length_names))
            lengths_source = {n: "body height" for n in legs.length_names}
    timings = {"init_s": time.perf_counter() - t1}
    return StartValues(x0, lengths, lengths_sd, lengths_source, height, None, None, timings)


def start_values(
    inputs: AnalyzeInputs,
    options: AnalyzeOptions,
    overlay_at: set[int],
    progress: Callable[[int, int], None] | None = None,
    on_boxes: OnBoxes | None = None,
) -> StartValues:
    """The starting state of every frame (``inputs.start``) and the segment lengths.

    The frames of the images alone are segmented whole on the way (the first half of
    ``progress``); the overlay frames' images are kept (``overlay_at``). ``on_boxes`` as
    :func:`_from_keypoints_or_file`'s.

    Raises
    ------
    InputError
        The starting values have another number of frames than the videos, or a camera stands on
        the subject's path (a calibration error).
    MeasurementError
        The automatic start found nobody to follow.
    """
    if inputs.images_only:
        start = _from_images(inputs, overlay_at, progress)
    else:
        start = _from_keypoints_or_file(inputs, options.init, on_boxes)
    if start.x.shape[0] != inputs.n_frames:
        source = options.init or inputs.keypoints_dir
        raise InputError(
            f"{source}: {start.x.shape[0]} frames of starting values, the videos have {inputs.n_frames}"
        )
    # the subject's path is known now: a camera standing on it is a calibration error, not a pose
    pelvis = landmark_positions(load_model("legs"), start.x, start.lengths, ("pelvis",))[
        :, 0
    ]  # nan where no start
    check_cameras_clear_of_path(list(inputs.cameras), pelvis, str(inputs.cameras_path))
    return start


def _load_kernels(inputs: AnalyzeInputs) -> None:
    """The compiled kernels the keypoint fit starts with, loaded here before the child is forked.

    Loading numba's first kernel of a process costs 0.3–0.4 s: the child inherits them instead of
    loading them while the segmentation waits for its first boxes, and this process needs numba
    for the segmentation anyway.
    """
    legs = load_model("legs")
    w = landmark_positions(legs, legs.default_state(), lengths_from_height(legs, 1.75), ("pelvis", "knee_l"))
    camera_stack(inputs.cameras).project(w)


def pending_start(
    inputs: AnalyzeInputs,
    options: AnalyzeOptions,
    overlay_at: set[int],
    progress: Callable[[int, int], None] | None = None,
    fork: bool = False,
) -> PendingStart:
    """:func:`start_values`, with the keypoint start's tracked segmentation boxes.

    With ``fork`` the keypoint start runs in a child process while the caller segments
    (:class:`~gaitfit.pipeline.start_process.StartProcess`); otherwise, and for the other starts,
    it is computed here first. The boxes and the start values are the same either way.
    """
    if inputs.images_only or inputs.start != "keypoints":
        return ReadyStart(start_values(inputs, options, overlay_at, progress), None)
    if fork:
        _load_kernels(inputs)
        return StartProcess(lambda on_boxes: start_values(inputs, options, overlay_at, None, on_boxes))
    boxes: dict[int, list] = {}
    start = start_values(inputs, options, overlay_at, progress, boxes.__setitem__)
    return ReadyStart(start, boxes)
