"""Stage 7 of ``gaitfit analyze``: the measured states, their σ̂ and the fit's diagnostics.

From the per-frame contour fits (``--motion-model none``) or from the motion model's sequence
adjustment, with every part of the σ̂ (:mod:`gaitfit.pipeline.uncertainty`): the rows' σ̂ times
the serial-correlation factor, the camera jackknife (or the frames' disagreement with fewer than
three cameras) and the contour model's own error. A frame the motion model interpolates without
observations of its own is not a measurement of that frame: it stays NaN.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gaitfit.body import BodyModel
from gaitfit.fit.contour_rows import serial_variance_factor
from gaitfit.pipeline.motion_stage import MotionResult, compare_per_frame
from gaitfit.pipeline.uncertainty import (
    add_frame_disagreement,
    add_model_error,
    add_per_frame_jackknife,
    jackknife_summary,
)
from gaitfit.pipeline.workers import FrameResult

__all__ = ["Measurement", "measurement", "per_frame_serial_factor"]

_NOTE_ROWS = (
    "σ̂ from the rows times sqrt((1 + ρ)/(1 − ρ)), ρ the lag-one correlation of the contour residuals "
    "along each line (docs/motion-model.md)"
)
_NOTE_JACKKNIFE = (
    "σ̂ = sqrt(σ̂_rows² + σ̂_jackknife²): σ̂ from the rows times sqrt((1 + ρ)/(1 − ρ)), ρ the lag-one "
    "correlation of the contour residuals along each line, and the scatter of the solutions with one "
    "camera left out in turn (docs/motion-model.md)"
)


@dataclass(frozen=True)
class Measurement:
    """The trial's measured states with σ̂ and what ``fit.json`` says of the adjustment.

    ``x``, ``sd`` (F, n_dof) rad / m (NaN where not measured); ``phase`` (F,) strides since a right
    heel strike (None without the motion model); ``failed`` frame → why it is not measured, and
    ``per_frame_failed`` the same of the per-frame fits; ``rms`` / ``n_obs`` (F, K) the contour
    residual RMS (px) and the observations per frame and camera; ``sigma0`` the σ̂0 of the
    adjustments (one per frame, or the sequence's), their ``redundancy``, ``iterations`` (the
    most of any) and ``rank_defect``; ``uncertainty`` the ``fit.json`` record of the σ̂'s parts;
    ``lengths``, ``lengths_sd`` (L,) m and ``lengths_source``.
    """

    x: np.ndarray
    sd: np.ndarray
    phase: np.ndarray | None
    failed: dict[int, str]
    per_frame_failed: dict[int, str]
    rms: np.ndarray
    n_obs: np.ndarray
    sigma0: list[float]
    redundancy: int
    iterations: int
    rank_defect: int
    uncertainty: dict[str, Any]
    lengths: np.ndarray
    lengths_sd: np.ndarray
    lengths_source: dict[str, str]


def _per_frame(
    model: BodyModel,
    results: dict[int, FrameResult],
    n_frames: int,
    n_cameras: int,
    serial: tuple[float, float],
    frame_jk: dict[int, np.ndarray] | None,
    lengths: tuple[np.ndarray, np.ndarray, dict[str, str]],
) -> Measurement:
    """The per-frame fits' states, σ̂ (times the serial factor, with their jackknife) and diagnostics."""
    n = len(model.dofs)
    x, sd = np.full((n_frames, n), np.nan), np.full((n_frames, n), np.nan)
    rms, n_obs = np.full((n_frames, n_cameras), np.nan), np.zeros((n_frames, n_cameras), int)
    failed: dict[int, str] = {}
    sigma0, redundancy, iterations = [], 0, 0
    for f, fr in sorted(results.items()):
        if fr.failure is not None:
            failed[f] = fr.failure
            continue
        x[f], sd[f] = fr.x, fr.sd
        sigma0.append(fr.sigma0)
        redundancy += fr.redundancy
        iterations = max(iterations, fr.iterations)
        rms[f] = fr.rms
        n_obs[f] = fr.n_found
    rho, factor = serial_variance_factor(
        [fr.serial for _, fr in sorted(results.items()) if fr.failure is None]
    )
    sd *= np.sqrt(factor)
    uncertainty = {
        "residual_serial_correlation": rho,
        "sd_inflation": float(np.sqrt(factor)),
        "note": _NOTE_ROWS,
    }
    if frame_jk:  # per-frame mode: the scatter of the fits with each camera left out, in quadrature
        sd = add_per_frame_jackknife(uncertainty, model, sd, frame_jk)
    rank_defect = int(sum("rank defect" in m for m in failed.values()))
    return Measurement(x, sd, None, failed, failed, rms, n_obs, sigma0, redundancy, iterations, rank_defect,
                       uncertainty, *lengths)  # fmt: skip


def _sequence(model: BodyModel, frames: Measurement, seq: MotionResult) -> Measurement:
    """The motion model's states and σ̂ in place of the per-frame fits' (R10.3 compares the two)."""
    uncertainty = dict(frames.uncertainty)
    rho, factor = serial_variance_factor(seq.serial)
    sd = seq.sd * np.sqrt(factor)
    uncertainty.update(residual_serial_correlation=rho, sd_inflation=float(np.sqrt(factor)))
    # the precision of the two (R10.3): the σ̂ of their rows, before the jackknife
    seq.summary["per_frame_vs_sequence"] = compare_per_frame(model, frames.x, frames.sd, seq.x, sd)
    if seq.sd_jackknife is not None:  # errors shared by the frames but not by the views (docs)
        sd_rows = sd
        sd = np.sqrt(sd_rows**2 + seq.sd_jackknife**2)
        uncertainty.update(
            camera_jackknife=jackknife_summary(model, sd_rows, seq.sd_jackknife), note=_NOTE_JACKKNIFE
        )
    else:  # no jackknife (fewer than three cameras): the frames' disagreement stands in
        sd = add_frame_disagreement(uncertainty, model, sd, frames.x, seq.x)
    x, phase = seq.x.copy(), seq.phase.copy()
    lengths, lengths_sd, source = frames.lengths, frames.lengths_sd.copy(), dict(frames.lengths_source)
    if seq.lengths_estimated and seq.lengths is not None and seq.lengths_sd is not None:
        lengths = seq.lengths.copy()
        for nm in seq.lengths_estimated:
            i = model.length_index(nm)
            lengths_sd[i] = seq.lengths_sd[i] * np.sqrt(factor)
            source[nm] = "sequence adjustment"
    rms, n_obs = np.full_like(frames.rms, np.nan), np.zeros_like(frames.n_obs)
    failed = {}
    for f, nb in enumerate(seq.frame_blocks):
        if nb is None or not nb.group_ss:
            failed[f] = "no contour observations in any camera"
            continue
        for k, (ss, c) in nb.group_ss.items():
            rms[f, k], n_obs[f, k] = np.sqrt(ss / c), c
    for f in failed:  # a state the model interpolates is not a measurement of that frame
        x[f], sd[f], phase[f] = np.nan, np.nan, np.nan
    return replace(
        frames, x=x, sd=sd, phase=phase, failed=failed, rms=rms, n_obs=n_obs, sigma0=[seq.sigma0],
        redundancy=seq.redundancy, iterations=seq.summary["iterations"], rank_defect=len(seq.undetermined),
        uncertainty=uncertainty, lengths=lengths, lengths_sd=lengths_sd, lengths_source=source,
    )  # fmt: skip


def per_frame_serial_factor(results: dict[int, FrameResult]) -> tuple[float, float]:
    """ρ and the variance factor (1 + ρ)/(1 − ρ) of the per-frame fits' contour residuals."""
    return serial_variance_factor([fr.serial for _, fr in sorted(results.items()) if fr.failure is None])


def measurement(
    model: BodyModel,
    results: dict[int, FrameResult],
    shape: tuple[int, int],
    lengths: tuple[np.ndarray, np.ndarray, dict[str, str]],
    frame_jk: dict[int, np.ndarray] | None = None,
    seq: MotionResult | None = None,
) -> Measurement:
    """The measurement of a trial from its per-frame fits (``results``) and the motion model (``seq``).

    ``shape`` is (frames, cameras) of the trial; ``lengths`` the segment lengths (m), their σ̂ and
    sources the fits used; ``frame_jk`` the per-frame fits' camera jackknife (frame → σ (n_dof,)),
    for ``--motion-model none``. The σ̂ get the contour model's own error last.
    """
    m = _per_frame(model, results, *shape, per_frame_serial_factor(results), frame_jk, lengths)
    if seq is not None:
        m = _sequence(model, m, seq)
    return replace(m, sd=add_model_error(m.uncertainty, model, m.sd))
