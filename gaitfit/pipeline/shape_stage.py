"""Stage 4 of ``gaitfit analyze``: segment lengths and cone radii from a few frames (4.12).

A dozen frames spread over the trial are fitted each on its own from its starting state; those
whose fits explain the contours poorly (a local minimum would take the lengths with it) are left
out, and the shape fit adjusts the hip width, thigh and shank lengths, the thigh and shank radii
(left and right shared) and the feet's upper contour over the rest together.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gaitfit.camera import Camera
from gaitfit.fit.contour_model import FittingModel
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.shape_fit import contour_fit_shape
from gaitfit.pipeline.workers import fit_frames, poor_fits, unpack_masks

__all__ = ["ShapeStage", "fit_shape"]

log = logging.getLogger(__name__)

# cones that share their radii in the shape fit (4.12): left and right are one person
RADIUS_GROUPS: dict[str, Sequence[str]] = {"thigh": ("thigh_l", "thigh_r"), "shank": ("shank_l", "shank_r")}
# feet whose upper contour the shape fit estimates
TEMPLATE_GROUPS: dict[str, Sequence[str]] = {"foot": ("foot_l", "foot_r")}
SHAPE_LENGTHS = ("hip_half_width", "thigh", "shank")  # the lengths the shape fit estimates


@dataclass(frozen=True)
class ShapeStage:
    """The body's shape after the shape fit, or as given where it was not run or not determined.

    ``summary`` the ``fit.json`` entry (None where not run); ``fitting`` the fitting model (its
    cones, foot templates and lengths); ``lengths_sd`` (L,) m the lengths' σ̂ and
    ``lengths_source`` where each came from; ``length_shifts`` the lengths' changes without each
    camera (camera index → (L,) m).
    """

    summary: dict[str, Any] | None
    fitting: FittingModel
    lengths_sd: np.ndarray
    lengths_source: dict[str, str]
    length_shifts: dict[int, np.ndarray]


def _shape(
    given: ShapeStage,
    cameras: Sequence[Camera],
    masks: list[list[np.ndarray]],
    frames: list[int],
    xs: np.ndarray,
    settings: ContourFitSettings,
) -> ShapeStage:
    """The shape fit (4.12) over ``frames`` (states ``xs``), starting from ``given``.

    In this process: the frames' rows evaluated in the worker processes took longer (f100's
    shape fit 1.48–1.51 s against 0.97–1.03 s here) — each of its ~50 evaluations sent the
    unknowns' layout, cameras and correspondences to the workers, which rebuilt the fitting model
    for them.

    Lengths the frames leave undetermined (named by the rank check) are dropped from the unknowns
    and kept as given; ``lengths_source`` names the shape fit for those estimated.
    """
    free = list(SHAPE_LENGTHS)
    dropped: list[str] = []
    while True:
        sf = contour_fit_shape(
            given.fitting, cameras, masks, xs, settings, free=free, radius_groups=RADIUS_GROUPS,
            template_groups=TEMPLATE_GROUPS,
        )  # fmt: skip
        drop = [nm for nm in free if nm in sf.result.undetermined]
        if not sf.result.rank_defect or not drop:
            break
        # e.g. a few frames of one pose do not fix the thigh length: keep its start value
        log.warning("shape fit: %s undetermined over frames %s; kept as given", ", ".join(drop), frames)
        dropped += drop
        free = [nm for nm in free if nm not in drop]
    summary: dict[str, Any] = {"frames": frames, "rounds": sf.rounds, "not_determined": dropped}
    if sf.result.rank_defect:
        log.warning(
            "shape fit: rank defect (%s); keeping the starting lengths and radii",
            ", ".join(sf.result.undetermined),
        )
        summary["status"] = f"rank defect ({', '.join(sf.result.undetermined)}); not used"
        return ShapeStage(summary, given.fitting, given.lengths_sd, given.lengths_source, {})
    summary.update(
        status="estimated",
        sigma0=float(sf.result.sigma0),
        radii_m={g: {"r_o": r[0], "r_u": r[1], "sd": list(sf.radii_sd[g])} for g, r in sf.radii.items()},
        foot_upper_contour_m={
            g: {"control_points": c, "sd": sf.control_points_sd[g]} for g, c in sf.control_points.items()
        },
    )
    source = given.lengths_source | {nm: "shape fit" for nm in sf.free}
    lengths_sd = np.where(sf.lengths_sd > 0, sf.lengths_sd, given.lengths_sd)
    return ShapeStage(summary, sf.fitting, lengths_sd, source, sf.lengths_jackknife)


def fit_shape(
    pool: Any,
    cameras: Sequence[Camera],
    packed: list[list[np.ndarray]],
    x0: np.ndarray,
    given: ShapeStage,
    settings: ContourFitSettings,
    n_frames: int,
) -> ShapeStage:
    """The shape fit over up to ``n_frames`` frames with a start spread over the trial.

    ``pool`` the worker pool of the per-frame fits (:func:`gaitfit.pipeline.workers.worker_pool`),
    which fits the chosen frames each on its own first.
    ``given`` is returned unchanged where fewer than three frames have a start or a good fit.
    """
    starts_ok = np.flatnonzero(np.all(np.isfinite(x0), axis=1))
    if starts_ok.size < 3:
        return given
    pick = np.linspace(0, starts_ok.size - 1, min(n_frames, starts_ok.size)).astype(int)
    sel = starts_ok[np.unique(pick)].tolist()
    # each chosen frame on its own (a failed one does not start from a neighbour)
    fits = fit_frames(pool, given.fitting, sel, x0, chunk=1)
    used = [f for f in sel if fits[f].failure is None]
    poor = poor_fits({f: fits[f] for f in used})
    if poor:  # a local minimum would take the lengths with it
        log.info("shape fit: frames %s left out, their fits explain the contours poorly", poor)
        used = [f for f in used if f not in poor]
    if len(used) < 3:
        return given
    shapes = [(cam.height, cam.width) for cam in cameras]
    xs = np.array([fits[f].x for f in used])
    masks = [unpack_masks(packed[f], shapes) for f in used]
    return _shape(given, cameras, masks, used, xs, settings)
