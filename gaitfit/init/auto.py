"""The automatic initialisation of a trial from its masks alone (Calow 2005, ch. 9; ``--init auto``).

Chain (fig. 9.2): the head in every camera's mask (:mod:`~gaitfit.init.head`) → the head track,
heading, master camera and body height (:mod:`~gaitfit.init.trajectory`) → the legs' spread in
the master camera and its Gabor phase (:mod:`~gaitfit.init.phase`) → θ_t and which leg leads, the
mean gait at θ_t on the track (:mod:`~gaitfit.init.start`). The result is a starting state for
every frame, the segment lengths from the body height, and the diagnostics ``fit.json`` records.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, lengths_from_height
from gaitfit.body.mean_gait import calibrate
from gaitfit.camera import Camera
from gaitfit.errors import MeasurementError
from gaitfit.init.head import HeadObservation
from gaitfit.init.phase import STEP_HZ, band_pass, best_leg_view, gabor_phase, key_frames, leg_spread
from gaitfit.init.start import (
    Hypothesis,
    choose_leading_leg,
    mean_gait_start,
    silhouette_disagreement,
    spread_phase_offset,
)
from gaitfit.init.trajectory import HeadTrack, track_head
from gaitfit.shape import cones_from_model, templates_from_model

__all__ = ["AutoStart", "automatic_start", "frame_ranges"]

log = logging.getLogger(__name__)

STEP_WIDTH_M = 0.1
"""Step width of the starting states (m): a typical adult's (the fit measures it)."""
TEST_FRAMES = 8
"""Frames with the legs open on which the hypotheses are compared."""
TREADMILL_HEADINGS = 12
"""Headings tried on a treadmill (every 30°), then refined."""


@dataclass(frozen=True)
class AutoStart:
    """Starting values of a trial from its images.

    ``x`` (F, n_dof) starting states; ``theta`` (F,) strides since a right heel strike;
    ``heading`` (F,) the walking direction (rad); ``lengths`` from the body height; ``track``;
    ``phase_camera`` the camera index whose legs gave the phase; ``cadence_steps_per_min`` from
    the phase's slope; ``hypotheses`` the chosen one and the other leg leading at its heading;
    ``summary`` for ``fit.json``.
    """

    x: NDArray
    theta: NDArray
    heading: NDArray
    lengths: NDArray
    height_m: float
    track: HeadTrack
    phase_camera: int
    cadence_steps_per_min: float
    hypotheses: list[Hypothesis]
    summary: dict[str, Any] = field(default_factory=dict)


def frame_ranges(frames: NDArray) -> str:
    """'3–7, 12' for the frames [3, 4, 5, 6, 7, 12]."""
    out, start = [], None
    for i, f in enumerate(frames):
        start = f if start is None else start
        if i + 1 == len(frames) or frames[i + 1] != f + 1:
            out.append(f"{start}" if start == f else f"{start}–{f}")
            start = None
    return ", ".join(out)


def _cadence(phase: NDArray, fps: float) -> float:
    """Steps per minute from the slope of the unwrapped Gabor phase away from the filter's edges."""
    F = phase.size
    t = np.arange(F) / fps
    edge = min(int(round(0.4 * fps)), max(0, (F - 8) // 2))
    inner = slice(edge, F - edge)
    return float(60.0 * np.polyfit(t[inner], phase[inner] / (2 * np.pi), 1)[0])


def automatic_start(
    model: BodyModel,
    cameras: Sequence[Camera],
    mask_of: Callable[[int, int], NDArray],
    heads: Sequence[Sequence[HeadObservation]],
    fps: float,
    *,
    height_m: float | None = None,
    theta: ArrayLike | None = None,
) -> AutoStart:
    """Starting states of every frame from the masks (fitting model ``model``, e.g. ``legs_cones``).

    The chain of fig. 9.2 as its steps: the head track (:func:`~gaitfit.init.trajectory.track_head`)
    → the body height, lengths and shapes (:func:`_body`) → the legs' spread and the gait phase
    (:func:`_gait_phase`) → θ_t with the mean gait's phase offset and the stride (:func:`_theta_start`)
    → which leg leads, on a treadmill also the stride and heading (:func:`_leading_leg`).

    Parameters
    ----------
    cameras : sequence of Camera, length K
    mask_of : callable
        ``mask_of(f, k)`` → the foreground mask (H, W) bool of frame f in camera k.
    heads : sequence over F frames of K HeadObservation
        :func:`gaitfit.init.find_head` of every mask.
    fps : float
    height_m : float, optional
        Body height (``trial.toml``); default the head track's.
    theta : array_like, shape (F,), optional
        The gait phase given by the user (strides since a right heel strike, e.g. from marked heel
        strikes, :func:`gaitfit.init.manual.manual_phase`, R9.5 c): no Gabor phase, and the leading
        leg is the user's (the silhouettes' disagreement of the other is still reported).

    Raises
    ------
    MeasurementError
        No person (the head seen by two cameras in fewer than two frames), a body height outside
        0.5–2.8 m, the legs seen by the phase camera in too few frames, or in no camera at the
        frames that decide the leading leg.
    ValueError
        ``theta`` has not one value per frame.
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    track = track_head(cameras, heads, fps)
    timings["track_s"] = time.perf_counter() - t0
    body = _body(model, track, height_m)
    t1 = time.perf_counter()
    phase = _gait_phase(cameras, mask_of, track, fps, theta)
    timings["phase_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    start = _theta_start(model, body, cameras, track, phase)
    timings["offset_s"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    lead = _leading_leg(model, body, cameras, mask_of, track, phase, start, fps)
    timings["leading_leg_s"] = time.perf_counter() - t3
    best, other = lead.best, lead.other
    margin = (other.score - best.score) / best.score if best.score > 0 else float("nan")
    if phase.given and margin < 0:
        log.warning("the given gait phase fits the silhouettes worse than the other leg leading "
                    "(disagreement %.4f vs %.4f): check the marked heel strikes",
                    best.score, other.score)  # fmt: skip
    elif not phase.given and not margin > 0.02:
        log.warning("automatic initialisation: which leg leads is uncertain (silhouette disagreement "
                    "%.4f vs %.4f)", best.score, other.score)  # fmt: skip
    summary = _summary(cameras, track, body, phase, start, lead, margin, timings)
    return AutoStart(lead.x, lead.theta, lead.heading, body.lengths, float(body.height_m), track,
                     int(phase.camera), phase.cadence, [best, other], summary)  # fmt: skip


@dataclass(frozen=True)
class _Body:
    """The body height (as given or from the head track), its lengths and the fitting model's shapes."""

    height_m: float
    source: str  # "trial.toml" or "head track"
    lengths: NDArray
    cones: Any
    templates: Any


def _body(model: BodyModel, track: HeadTrack, height_m: float | None) -> _Body:
    """Segment lengths, cones and templates from the given body height, else the head track's."""
    source = "trial.toml"
    if height_m is None:
        height_m, source = track.height_m, "head track"
    try:
        lengths = lengths_from_height(model, float(height_m))
    except ValueError:
        raise MeasurementError(
            f"body height from the {source} {height_m!r} m is not a person's (0.5–2.8 m); "
            "give subject_height_m in trial.toml"
        ) from None
    cones = cones_from_model(model, lengths, float(height_m))
    templates = templates_from_model(model, float(height_m))
    return _Body(height_m, source, lengths, cones, templates)


@dataclass(frozen=True)
class _Phase:
    """The legs' spread in the phase camera and the gait phase: Gabor (rad) or θ given (strides)."""

    camera: int  # index of the phase camera
    spread: NDArray  # (F,) the legs' spread in it, nan where not seen
    theta: NDArray | None  # (F,) the given θ, None when not given
    phase: NDArray | None  # (F,) the unwrapped Gabor phase of the spread, rad (None: θ given)
    f0: float | None  # the Gabor filter's centre frequency, Hz
    cadence: float  # steps/min

    @property
    def given(self) -> bool:
        """θ given by the user."""
        return self.theta is not None


def _gait_phase(
    cameras: Sequence[Camera],
    mask_of: Callable[[int, int], NDArray],
    track: HeadTrack,
    fps: float,
    theta: ArrayLike | None,
) -> _Phase:
    """The legs' spread in the master camera (on a treadmill the widest legs') and its Gabor phase.

    With a given ``theta`` the cadence is its slope and no Gabor phase is taken.

    Raises
    ------
    MeasurementError
        The legs seen by the phase camera in too few frames, or no Gabor phase of their spread.
    ValueError
        ``theta`` has not one value per frame.
    """
    F, K = len(track.path), len(cameras)

    def spread_of(k: int) -> NDArray:
        return leg_spread((mask_of(f, k) for f in range(F)), cameras[k], track.path)

    if track.master >= 0:
        phase_cam, spread = track.master, spread_of(track.master)
    else:  # a treadmill: the camera whose legs open widest
        spreads = [spread_of(k) for k in range(K)]
        phase_cam = best_leg_view(spreads)
        spread = spreads[phase_cam]
    if np.isfinite(spread).sum() < max(8, int(fps / STEP_HZ[0])):
        raise MeasurementError(
            f"the legs are seen by {cameras[phase_cam].name} in {int(np.isfinite(spread).sum())} of "
            f"{F} frames: too few for the gait phase"
        )
    if theta is not None:
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (F,):
            raise ValueError(f"theta: expected {F} values, one per frame, got shape {theta.shape}")
        cadence = float(120.0 * np.polyfit(np.arange(F) / fps, theta, 1)[0])
        return _Phase(phase_cam, spread, theta, None, None, cadence)
    try:
        phase, f0 = gabor_phase(spread, fps)
    except ValueError as exc:
        raise MeasurementError(f"gait phase: {exc}") from None
    return _Phase(phase_cam, spread, None, phase, f0, _cadence(phase, fps))


@dataclass(frozen=True)
class _ThetaStart:
    """θ_t before the leading-leg test, the walking speed and the mean gait's stride."""

    theta: NDArray  # (F,) strides since a right heel strike
    speed_m_s: float
    stride_m: float
    gait: tuple[float, float]  # :func:`gaitfit.body.mean_gait.calibrate` of the stride
    psi: float | None  # the spread's phase offset, rad (None: θ given)


def _theta_start(
    model: BodyModel, body: _Body, cameras: Sequence[Camera], track: HeadTrack, phase: _Phase
) -> _ThetaStart:
    """θ_t from the phase with the mean gait's own offset ψ; the stride length from the speed.

    On a treadmill the stride starts at the typical one of the body height (the silhouettes
    refine it, :func:`_leading_leg`).
    """
    height_m, lengths = body.height_m, body.lengths
    f_stride = phase.cadence / 120.0
    speed = float(np.median(np.linalg.norm(track.velocity, axis=1)))
    stride = speed / f_stride if not track.treadmill else 1.3 * np.sqrt(height_m / 1.75) / f_stride
    if not 0.4 < stride < 2.5:  # not a walk: the typical speed at this body height, within reason
        stride = float(np.clip(1.3 * np.sqrt(height_m / 1.75) / f_stride, 0.5, 2.0))
    gait = calibrate(model, lengths, stride, STEP_WIDTH_M)
    if phase.theta is not None:
        return _ThetaStart(phase.theta, speed, stride, gait, None)
    assert phase.phase is not None  # _gait_phase takes the Gabor phase whenever θ is not given
    # the middle of the frames in which the phase camera sees the legs
    seen_legs = np.flatnonzero(np.isfinite(phase.spread))
    mid = int(seen_legs[seen_legs.size // 2])
    heading0 = 0.0 if track.treadmill else float(track.heading[mid])
    camera = cameras[phase.camera]
    psi = spread_phase_offset(model, body.cones, body.templates, lengths, camera, track.path[mid],
                              heading0, *gait)  # fmt: skip
    if not np.isfinite(psi):
        raise MeasurementError(
            f"the mean gait's legs are not seen in {camera.name} at frame {mid}: no phase offset"
        )
    theta = (phase.phase - psi) / (4 * np.pi)
    theta -= np.floor(theta[0])
    return _ThetaStart(theta, speed, stride, gait, psi)


@dataclass(frozen=True)
class _Lead:
    """The leading-leg test's outcome and the starting states it gives."""

    best: Hypothesis
    other: Hypothesis  # the other leg leading at the best heading
    test_frames: NDArray
    stride_m: float
    x: NDArray  # (F, n_dof) starting states
    theta: NDArray  # (F,) θ with the best hypothesis' shift
    heading: NDArray  # (F,) walking direction, rad


def _leading_leg(
    model: BodyModel,
    body: _Body,
    cameras: Sequence[Camera],
    mask_of: Callable[[int, int], NDArray],
    track: HeadTrack,
    phase: _Phase,
    start: _ThetaStart,
    fps: float,
) -> _Lead:
    """Which leg leads (and on a treadmill the heading and stride): silhouettes with the legs open.

    The mean gait's silhouettes under both hypotheses are compared with the masks on up to
    :data:`TEST_FRAMES` key frames of the band-passed spread.
    """
    F, K, lengths = len(track.path), len(cameras), body.lengths
    theta, stride, gait = start.theta, start.stride_m, start.gait
    seen = track.seen.sum(axis=1)
    keys = np.rint(key_frames(band_pass(phase.spread, fps))).astype(int)
    keys = keys[(keys >= 0) & (keys < F)]
    keys = keys[seen[keys] >= 2] if (seen[keys] >= 2).any() else keys
    if keys.size == 0:
        keys = np.flatnonzero(seen >= 2)
    test = np.unique(keys[np.linspace(0, keys.size - 1, min(TEST_FRAMES, keys.size)).astype(int)])
    test_masks = [[mask_of(f, k) for k in range(K)] for f in test]
    heading = np.zeros(F) if track.treadmill else track.heading

    def states(shift: float, dh: float, gait: tuple[float, float], frames: Any = slice(None)) -> NDArray:
        th, h = theta[frames] + shift, heading[frames] + dh
        return mean_gait_start(model, lengths, th, track.path[frames], h, *gait)

    def score(shift: float, dh: float, gait: tuple[float, float] = gait) -> float:
        d = silhouette_disagreement(model, body.cones, body.templates, lengths, cameras, test_masks,
                                    states(shift, dh, gait, test), track.path[test])  # fmt: skip
        return float(np.nanmean(d)) if np.isfinite(d).any() else float("nan")

    grid = 2 * np.pi * np.arange(TREADMILL_HEADINGS) / TREADMILL_HEADINGS if track.treadmill else [0.0]
    best = choose_leading_leg(score, grid, (0.0,) if phase.given else (0.0, 0.5))[0]
    if track.treadmill:
        best, stride, gait = _treadmill_refine(model, lengths, score, best, stride)
    if not np.isfinite(best.score):
        raise MeasurementError(
            f"the legs are not seen in any camera at frames {frame_ranges(test)}: which leg leads is unknown"
        )
    other = Hypothesis(0.5 - best.theta_shift, best.heading_offset,
                       score(0.5 - best.theta_shift, best.heading_offset, gait))  # fmt: skip
    x = states(best.theta_shift, best.heading_offset, gait)
    return _Lead(best, other, test, stride, x, theta + best.theta_shift, heading + best.heading_offset)


def _treadmill_refine(
    model: BodyModel,
    lengths: NDArray,
    score: Callable[[float, float, tuple[float, float]], float],
    best: Hypothesis,
    stride: float,
) -> tuple[Hypothesis, float, tuple[float, float]]:
    """On a treadmill: the stride length that fits the silhouettes best, then the heading refined.

    The heading is refined about the best by halving steps. With the typical stride the model's
    legs open too wide for a slow treadmill walk and the heading leans to make up: 7° off on the
    treadmill_events trial, 1° after. Returns the hypothesis, the stride (m) and its mean gait.
    """
    shift = best.theta_shift
    from scipy.optimize import minimize_scalar  # slow to import: only on a treadmill

    res = minimize_scalar(
        lambda st: score(shift, best.heading_offset, calibrate(model, lengths, st, STEP_WIDTH_M)),
        bounds=(0.5 * stride, 1.3 * stride), method="bounded", options={"xatol": 0.01},
    )  # fmt: skip
    stride, gait = float(res.x), calibrate(model, lengths, float(res.x), STEP_WIDTH_M)
    best = Hypothesis(shift, best.heading_offset, float(res.fun))
    step = np.pi / TREADMILL_HEADINGS
    for _ in range(4):
        tried = best.heading_offset + np.r_[-step, step]
        near = [Hypothesis(shift, h, score(shift, h, gait)) for h in tried]
        best = min([best, *near], key=lambda h: np.nan_to_num(h.score, nan=np.inf))
        step /= 2
    return best, stride, gait


def _summary(
    cameras: Sequence[Camera],
    track: HeadTrack,
    body: _Body,
    phase: _Phase,
    start: _ThetaStart,
    lead: _Lead,
    margin: float,
    timings: dict[str, float],
) -> dict[str, Any]:
    """The diagnostics ``fit.json`` records of the automatic start."""
    given, best, other = phase.given, lead.best, lead.other
    return {
        "method": (
            "head track and the gait phase given (Calow 2005 ch. 9.4.1), mean gait"
            if given
            else "automatic (Calow 2005 ch. 9): head track, Gabor phase of the legs' spread, mean gait"
        ),
        "frames_seeing_the_head": {c.name: int(track.seen[:, k].sum()) for k, c in enumerate(cameras)},
        "cameras_per_frame": [int(v) for v in track.seen.sum(axis=1)],
        "frames_not_seen": {c.name: frame_ranges(np.flatnonzero(~track.seen[:, k]))
                            for k, c in enumerate(cameras) if not track.seen[:, k].all()},  # fmt: skip
        "head_track": {
            "reprojection_px_median": float(np.nanmedian(track.reprojection_px)),
            "reprojection_px_max": float(np.nanmax(track.reprojection_px)),
            "speed_m_s": start.speed_m_s,
            "treadmill": bool(track.treadmill),
        },
        "body_height_m": {"value": float(body.height_m), "source": body.source, "head_track": track.height_m},
        "master_camera": cameras[track.master].name if track.master >= 0 else None,
        "phase_camera": cameras[phase.camera].name,
        "phase_from": "heel strikes given" if given else "Gabor filter of the legs' spread",
        "gabor_centre_hz": phase.f0,
        "cadence_start_steps_per_min": phase.cadence,
        "spread_phase_offset_rad": start.psi,
        "stride_length_start_m": float(lead.stride_m),
        "heading_start_deg": float(np.degrees(np.nanmedian(lead.heading))),
        "leading_leg": {
            "test_frames": [int(f) for f in lead.test_frames],
            "disagreement_best": best.score,
            "disagreement_other": other.score,
            "relative_margin": margin,
            "theta_shift": best.theta_shift,
            "decided_by": "the given gait phase" if given else "silhouettes",
        },
        "timings_s": timings,
    }
