"""The parts of an analysis' σ̂ beyond its rows, and fit.json's record of them (docs/motion-model.md).

σ̂² = σ̂_rows² (times the serial-correlation factor) + σ̂_jackknife² (the cameras left out in turn:
the sequence's with the motion model, each frame's without; with fewer than three cameras the
per-frame fits' disagreement with the motion model instead) + σ_model² (the contour model's own
error, :mod:`gaitfit.fit.model_error`). Each ``add_*`` takes the σ̂ so far and the ``uncertainty``
record of ``fit.json``, records its part and returns the σ̂ with it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel
from gaitfit.fit.model_error import length_model_error_sd, model_error_sd
from gaitfit.pipeline.motion_stage import frame_disagreement

__all__ = [
    "add_frame_disagreement",
    "add_model_error",
    "add_per_frame_jackknife",
    "jackknife_summary",
    "reported_lengths",
    "uncertainty_warnings",
]


def _deg_mm(model: BodyModel, values: NDArray, *, nonzero: bool = False) -> dict[str, float]:
    """Per DOF a σ in fit.json's units: deg for rotations, mm for translations (3 decimals)."""
    return {
        d.name: round(math.degrees(v), 3) if d.kind == "rotation" else round(1000.0 * v, 3)
        for d, v in zip(model.dofs, values, strict=True)
        if not nonzero or v > 0
    }


def jackknife_summary(model: BodyModel, sd_rows: NDArray, sd_jk: NDArray) -> dict[str, Any]:
    """fit.json's record of the camera jackknife: per DOF the RMS of both σ̂ parts (deg / m)."""
    out: dict[str, Any] = {}
    for i, d in enumerate(model.dofs):
        scale = math.degrees(1.0) if d.kind == "rotation" else 1.0
        unit = "deg" if d.kind == "rotation" else "m"
        rows, jk = sd_rows[:, i], sd_jk[:, i]
        ok = np.isfinite(rows) & np.isfinite(jk)
        out[d.name] = {
            f"rows_sd_{unit}": float(np.sqrt(np.mean(rows[ok] ** 2)) * scale) if ok.any() else None,
            f"jackknife_sd_{unit}": float(np.sqrt(np.mean(jk[ok] ** 2)) * scale) if ok.any() else None,
        }
    return out


def add_per_frame_jackknife(
    uncertainty: dict[str, Any], model: BodyModel, sd: NDArray, frame_jk: dict[int, NDArray]
) -> NDArray:
    """σ̂ (F, n_dof) of the per-frame fits with their camera jackknife (frame → σ) in quadrature."""
    sd = sd.copy()
    sd_jk = np.full_like(sd, np.nan)
    for f, s in frame_jk.items():
        sd_jk[f] = s
    has = np.isfinite(sd_jk).all(axis=1) & np.isfinite(sd).all(axis=1)
    uncertainty["camera_jackknife"] = jackknife_summary(model, sd[has], sd_jk[has])
    uncertainty["camera_jackknife_frames"] = int(has.sum())
    uncertainty["note"] += (
        "; and the scatter of each frame's fit with one camera left out in turn (camera_jackknife)"
    )
    sd[has] = np.sqrt(sd[has] ** 2 + sd_jk[has] ** 2)
    return sd


def add_frame_disagreement(
    uncertainty: dict[str, Any], model: BodyModel, sd: NDArray, x_frames: NDArray, x_seq: NDArray
) -> NDArray:
    """σ̂ of the motion model with the per-frame fits' RMS disagreement with it (no jackknife)."""
    scatter = np.nan_to_num(frame_disagreement(x_frames, x_seq))
    uncertainty["frame_disagreement_sd"] = _deg_mm(model, scatter)
    uncertainty["note"] += (
        "; and, with fewer than three cameras (no camera jackknife), the RMS disagreement of the "
        "per-frame fits with the motion model (frame_disagreement_sd, deg / mm)"
    )
    return np.sqrt(sd**2 + scatter[None, :] ** 2)


def add_model_error(uncertainty: dict[str, Any], model: BodyModel, sd: NDArray) -> NDArray:
    """σ̂ with the contour model's own error: what every view shares and no trial shows."""
    floor = model_error_sd(model)
    uncertainty["model_error_sd"] = _deg_mm(model, floor, nonzero=True)
    uncertainty["note"] += (
        "; and, in quadrature, the contour model's own error σ_model (model_error_sd, deg / mm)"
    )
    return np.sqrt(sd**2 + floor**2)


#: where a length comes from when the contours estimated it (its σ̂ then holds the model's error)
CONTOUR_LENGTH_SOURCES = ("shape fit", "sequence adjustment")


def reported_lengths(
    model: BodyModel, lengths: NDArray, lengths_sd: NDArray, source: dict[str, str]
) -> dict[str, dict[str, Any]]:
    """fit.json ``segment_lengths_m``: value, σ̂ and where each length comes from.

    A length the contours estimated has the contour model's own length error in its σ̂
    (:data:`gaitfit.fit.model_error.LENGTH_MODEL_ERROR_SD`, recorded as ``model_error_sd``).
    """
    floor = length_model_error_sd(model)
    out = {}
    for i, nm in enumerate(model.length_names):
        entry: dict[str, Any] = {"value": float(lengths[i]), "sd": float(lengths_sd[i])}
        entry["estimated_in"] = source[nm]
        if source[nm] in CONTOUR_LENGTH_SOURCES and floor[i] > 0:
            entry["sd"] = float(np.hypot(lengths_sd[i], floor[i]))
            entry["model_error_sd"] = float(floor[i])
        out[nm] = entry
    return out


def uncertainty_warnings(
    seq: Any,  # noqa: ANN401 - MotionResult or None
    n_cameras: int,
    frame_jackknife: bool = False,
) -> list[str]:
    """What the σ̂ of these results leave out, for fit.json ``warnings`` and the report."""
    shared = "errors the frames share (a segment length, a shoe lost in one view) are not in them"
    if seq is None and frame_jackknife:
        return []
    if seq is None:
        return [
            f"σ̂ of the per-frame fit without a camera jackknife (it needs three cameras, this trial has "
            f"{n_cameras}): {shared}"
        ]
    if seq.sd_jackknife is None:
        return [
            f"no camera jackknife: it needs three cameras, this trial has {n_cameras}; σ̂ hold the rows, "
            f"the per-frame fits' disagreement with the motion model and the contour model's own "
            f"error instead, which measure errors the frames share only roughly"
        ]
    return []
