"""The automatic-initialisation stage of ``gaitfit analyze`` (``--init auto``, Calow 2005 ch. 9).

Nothing is known of the subject before it: every camera image is segmented whole against its
background (no region of interest), the masks are kept bit-packed for the fits, and in each the
head is looked for and the person-sized blobs are counted. Then :func:`gaitfit.init.auto.
automatic_start` turns the masks into a starting state for every frame. A trial in which nobody
is seen, or in which a second person walks, ends here with a :class:`MeasurementError` (exit 1)
rather than in a fit of noise.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gaitfit.body import BodyModel
from gaitfit.camera import Camera
from gaitfit.errors import MeasurementError
from gaitfit.image import BackgroundModel, ColourSegmenter, IlluminationTracker
from gaitfit.image.masks import MaskFolder
from gaitfit.init.auto import AutoStart, automatic_start, frame_ranges
from gaitfit.init.head import HeadObservation, find_head, people_in_mask
from gaitfit.pipeline.workers import unpack_masks

__all__ = ["SegmentedTrial", "check_people", "run_automatic_start", "segment_whole"]

TWO_PEOPLE_SHARE = 0.25
"""A second person in this share of the camera images that show someone ends the analysis."""


@dataclass
class SegmentedTrial:
    """Every frame's bit-packed masks (one per camera), heads, person counts and overlay images."""

    packed: list[list[np.ndarray]]
    heads: list[list[HeadObservation]]
    people: np.ndarray  # (F, K) person-sized blobs per image
    overlay_images: dict[int, dict[str, np.ndarray]]
    seconds: float  # segmentation (with reading the video)
    head_seconds: float  # heads and person counts


def segment_whole(
    streams,  # noqa: ANN001 - gaitfit.image.TrialStreams
    backgrounds: dict[str, BackgroundModel],
    overlay_at: set[int],
    progress: Callable[[int], None] | None = None,
    given: MaskFolder | None = None,
) -> SegmentedTrial:
    """Segment every camera image whole (or take ``given`` silhouettes); find the heads, count the people."""
    t0 = time.perf_counter()
    t_head = 0.0
    segmenter = ColourSegmenter()
    light = {c: IlluminationTracker(backgrounds[c]) for c in streams.cameras}
    packed, heads, people = [], [], []
    overlays: dict[int, dict[str, np.ndarray]] = {}
    for f, images in streams.frames():
        row_p, row_h, row_n = [], [], []
        for k, c in enumerate(streams.cameras):
            if given is not None:
                mask = raw = given.mask(f, k)
            else:
                seg = segmenter.segment(images[c], light[c].model)
                light[c].update(images[c], seg.mask_)
                mask, raw = seg.mask_, seg.raw_mask_
            row_p.append(np.packbits(mask))
            t1 = time.perf_counter()
            row_h.append(find_head(mask))
            row_n.append(people_in_mask(raw))
            t_head += time.perf_counter() - t1
        packed.append(row_p)
        heads.append(row_h)
        people.append(row_n)
        if f in overlay_at:
            overlays[f] = {c: images[c] for c in streams.cameras}
        if progress is not None:
            progress(f + 1)
    seconds = time.perf_counter() - t0 - t_head
    return SegmentedTrial(packed, heads, np.array(people, dtype=int), overlays, seconds, t_head)


def check_people(trial: str, seg: SegmentedTrial, cameras: Sequence[Camera]) -> None:
    """Raise MeasurementError when nobody is seen, or a second person in ≥ 25 % of the images.

    R9.1: one walking person in the volume. Nobody: no camera image holds a head.
    """
    present = np.array([[o.present for o in row] for row in seg.heads], dtype=bool)
    if not present.any():
        raise MeasurementError(f"{trial}: no person in any camera image (no head-topped silhouette found)")
    two = seg.people >= 2
    shown = seg.people >= 1
    if two.sum() >= TWO_PEOPLE_SHARE * max(1, shown.sum()):
        worst = int(np.argmax(two.sum(axis=0)))
        raise MeasurementError(
            f"{trial}: two or more people in view ({int(two.sum())} of {int(shown.sum())} camera images; "
            f"{cameras[worst].name} in frames {frame_ranges(np.flatnonzero(two[:, worst]))}); gaitfit "
            "analyses one walking person"
        )


def run_automatic_start(
    trial: str,
    model: BodyModel,
    cameras: Sequence[Camera],
    seg: SegmentedTrial,
    fps: float,
    height_m: float | None,
    theta: np.ndarray | None = None,
) -> AutoStart:
    """:func:`check_people`, then :func:`automatic_start` on the segmented trial (``theta``: given)."""
    check_people(trial, seg, cameras)
    def mask_of(f: int, k: int) -> np.ndarray:
        return unpack_masks([seg.packed[f][k]], [(cameras[k].height, cameras[k].width)])[0]

    try:
        return automatic_start(model, cameras, mask_of, seg.heads, fps, height_m=height_m, theta=theta)
    except MeasurementError as exc:
        raise MeasurementError(f"{trial}: automatic initialisation: {exc}") from None
