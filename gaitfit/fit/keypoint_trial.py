"""The keypoint fit of a whole trial: the per-frame chain, then the lengths of all frames together.

Frames are fitted one after the other, each starting from the previous fit and choosing the
subject by its projection (:func:`fit_trial`); then the segment lengths can be estimated with all
frames in one adjustment (R6.2, 6.4–6.7), whose normal equations a frame's DOFs and the common
lengths give the arrowhead form (``adjust(..., frames=...)``: time linear in the frames).

**The chain in chunks.** The chain is interpreter work on one core. With ``chunk_frames`` it is
cut into chunks of that many frames, each tracked on its own from a *warm-up* of
:data:`WARM_UP_FRAMES` frames before it (started as a trial's first frame is), so that the chunks
can be fitted at the same time (``run_chunks``, e.g. in forked processes). A chunk is kept where
its warm-up ends where the chain before it ends: the last frame before the chunk fitted in both,
from the same keypoints (the same person and labels in every camera), with every joint within
:data:`AGREE_M`. From there on both fit the same frames from the same start, and they agree to
the fits' tolerance (on the Pose2Sim demo within 1e-14 m). A chunk that does not agree is fitted
again from the chain before it, as one chain fits it. The chunks' bounds depend only on the
number of frames, so the results do not depend on how many processes fit them.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, landmark_positions
from gaitfit.body.kinematics import landmark_chain
from gaitfit.camera import Camera
from gaitfit.camera.stack import camera_stack
from gaitfit.errors import MeasurementError
from gaitfit.estimation import AdjustmentResult, RowBlock, adjust, prior_rows
from gaitfit.fit.keypoint_subject import frame_subject
from gaitfit.fit.keypoints import (
    KeypointCandidates,
    KeypointFitSettings,
    KeypointObservations,
    _LimitGuard,
    _observation_mask,
    fit_frame,
    hips_seen,
    initial_state,
    reprojection_errors,
    trial_keypoint_rows,
)

__all__ = ["AGREE_M", "WARM_UP_FRAMES", "RunChunks", "TrialFit", "fit_trial"]

log = logging.getLogger(__name__)

#: Frames a chunk of the chain is tracked before its first frame (their fits are not kept).
WARM_UP_FRAMES = 3
#: A chunk is kept where its warm-up's last frame and the chain's agree this closely at every joint (m).
AGREE_M = 1e-4

#: ``tick()``: one more frame of the chain fitted (for the progress).
Tick = Callable[[], None]
#: ``run_chunks(chunks, tick)``: every ``chunk(tick)`` computed, the results in order.
RunChunks = Callable[[Sequence[Callable[[Tick | None], Any]], Tick | None], list[Any]]


@dataclass(frozen=True)
class TrialFit:
    """Result of fitting a whole trial.

    Attributes
    ----------
    frames : ndarray, shape (F,)
    x : ndarray, shape (F, n_dof)
        States (nan for frames that could not be fitted).
    sd : ndarray, shape (F, n_dof)
        σ̂ of every DOF (nan where undetermined or not fitted).
    lengths : ndarray, shape (n_lengths,)
    lengths_sd : ndarray, shape (n_lengths,)
        σ̂ of the estimated lengths (0 for lengths held fixed).
    reprojection_px : ndarray, shape (F, K, J)
        Distance between fitted model joints and keypoints (nan where not observed).
    frame_results : tuple
        The per-frame adjustment results.
    trial_result : AdjustmentResult or None
        The joint adjustment of all frames and the lengths, when lengths were estimated.
    observations : KeypointObservations
        The keypoints the fit used: the chosen person per camera, left/right labels corrected.
    failed : dict of int to str
        Frame number → reason, for frames not fitted.
    swapped : dict of int to tuple of str
        Frame number → the cameras whose left/right labels were exchanged in that frame.
    """

    frames: NDArray
    x: NDArray
    sd: NDArray
    lengths: NDArray
    lengths_sd: NDArray
    reprojection_px: NDArray
    frame_results: tuple[AdjustmentResult | None, ...]
    trial_result: AdjustmentResult | None
    observations: KeypointObservations
    failed: dict[int, str] = field(default_factory=dict)
    swapped: dict[int, tuple[str, ...]] = field(default_factory=dict)


def fit_trial(
    model: BodyModel,
    cameras: Sequence[Camera],
    candidates: KeypointCandidates | KeypointObservations,
    lengths: NDArray,
    settings: KeypointFitSettings,
    progress: Callable[[int], None] | None = None,
    on_frame: Callable[[int, NDArray, NDArray], None] | None = None,
    *,
    chunk_frames: int | None = None,
    run_chunks: RunChunks | None = None,
) -> TrialFit:
    """Fit every frame, then (optionally) the lengths and all frames together.

    In frames with several detected people, each camera takes the person nearest the projection
    of the previous frame's fit (the most confident one before the first fit). Frames whose fit
    fails (hips not seen by two cameras, rank defect, a joint limit still violated at
    convergence) are reported in ``failed`` with the reason and left out of the joint
    adjustment — never returned as numbers without warning. With
    ``settings.check_left_right`` a camera whose detector swapped left and right in a frame has
    its labels exchanged before the fit (:func:`gaitfit.fit.left_right.find_left_right_swaps`;
    the reference is the previous frame's fit when that frame was fitted, else the other
    cameras); ``swapped`` records them and ``observations`` holds the corrected keypoints.

    ``on_frame(f, x, lengths)`` is called as every frame is fitted, with its state as tracked (nan
    where it failed) and the lengths of the per-frame fits — before the joint adjustment moves it.

    ``chunk_frames``: the chain in chunks of that many frames (module docstring), computed by
    ``run_chunks`` (default: one after the other here); ``on_frame`` and ``progress`` then see the
    frames once the chunks are joined. None: one chain.

    Raises
    ------
    ValueError
        If ``candidates`` and ``cameras`` differ in their number of cameras, or ``chunk_frames``
        is not above :data:`WARM_UP_FRAMES` (a programming error).
    """
    if isinstance(candidates, KeypointObservations):
        candidates = KeypointCandidates.from_observations(candidates)
    cand = candidates
    F, K = len(cand.frames), len(cand.cameras)
    if K != len(cameras):
        raise ValueError(f"candidates have {K} cameras, cameras {len(cameras)}")
    if chunk_frames is not None and chunk_frames <= WARM_UP_FRAMES:
        raise ValueError(f"chunk_frames must be above {WARM_UP_FRAMES}, got {chunk_frames}")
    track = partial(_track, model, cameras, cand, lengths, settings)
    if chunk_frames is None or F <= chunk_frames:
        chain = track(0, F, progress=progress, on_frame=on_frame, log_frames=True)
    else:
        done = [0]

        def tick() -> None:
            done[0] += 1
            if progress is not None:
                progress(done[0] - 1)

        chain = _chunked(track, F, chunk_frames, run_chunks or _one_after_another, tick, model, lengths, cand)
        for f in range(F):
            _log_frame(cand, chain.failed, chain.swapped, f)
            if on_frame is not None:
                on_frame(f, chain.x[f].copy(), lengths)
    x_all, sd_all = chain.x.copy(), chain.sd.copy()
    failed = {int(cand.frames[f]): why for f, why in chain.failed.items()}
    swapped = {int(cand.frames[f]): names for f, names in chain.swapped.items()}
    obs = KeypointObservations(cand.cameras, cand.joints, cand.frames, chain.xy, chain.conf)
    _log_swaps(cand.cameras, swapped, F)
    good = np.flatnonzero(np.all(np.isfinite(x_all), axis=1))
    lengths_sd = np.zeros(len(lengths))
    trial_result = None
    if settings.estimate_lengths and good.size:
        trial_result, lengths, lengths_sd = _trial_adjustment(
            model, cameras, obs, x_all, sd_all, lengths, good, settings, failed
        )
    reproj = np.full(obs.confidence.shape, np.nan)
    if good.size:
        errs = reprojection_errors(model, cameras, x_all[good], lengths, obs.xy[good], obs.joints)
        mask = _observation_mask(obs.confidence[good], obs.xy[good], settings)
        reproj[good] = np.where(mask, errs, np.nan)
    return TrialFit(
        cand.frames, x_all, sd_all, lengths, lengths_sd, reproj, chain.results, trial_result, obs, failed,
        swapped,
    )  # fmt: skip


@dataclass(frozen=True)
class _Track:
    """The chain's fits of the trial's frames ``first`` … ``first + n − 1``; dicts keyed by frame index."""

    first: int
    xy: NDArray  # (n, K, J, 2) the subject's keypoints, labels corrected
    conf: NDArray  # (n, K, J)
    x: NDArray  # (n, n_dof), nan where not fitted
    sd: NDArray  # (n, n_dof)
    results: tuple[AdjustmentResult | None, ...]
    failed: dict[int, str]
    swapped: dict[int, tuple[str, ...]]

    def last_fitted(self) -> tuple[NDArray | None, int]:
        """The last fitted state and its frame index, (None, −1) where no frame was fitted."""
        fitted = np.flatnonzero(np.all(np.isfinite(self.x), axis=1))
        if not fitted.size:
            return None, -1
        return self.x[fitted[-1]], self.first + int(fitted[-1])


def _track(
    model: BodyModel,
    cameras: Sequence[Camera],
    cand: KeypointCandidates,
    lengths: NDArray,
    settings: KeypointFitSettings,
    a: int,
    b: int,
    tick: Tick | None = None,
    *,
    keep_from: int | None = None,
    start: tuple[NDArray | None, int] = (None, -1),
    progress: Callable[[int], None] | None = None,
    on_frame: Callable[[int, NDArray, NDArray], None] | None = None,
    log_frames: bool = False,
) -> _Track:
    """The chain over frames a … b − 1 from ``start`` (the last fitted state and its frame index).

    ``tick`` is called for every frame from ``keep_from`` on; ``progress(f)`` and ``on_frame`` after
    every frame; with ``log_frames`` a frame's failure is logged as it happens.
    """
    n, K, J = len(model.dofs), len(cand.cameras), len(cand.joints)
    xy_all, conf_all = np.full((b - a, K, J, 2), np.nan), np.zeros((b - a, K, J))
    x_all, sd_all = np.full((b - a, n), np.nan), np.full((b - a, n), np.nan)
    results: list[AdjustmentResult | None] = [None] * (b - a)
    failed: dict[int, str] = {}
    swapped: dict[int, tuple[str, ...]] = {}
    previous, previous_index = start
    translation = np.isin(np.arange(n), [model.dof_index(d) for d in ("pelvis_tx", "pelvis_ty", "pelvis_tz")])
    for f in range(a, b):
        i = f - a
        predicted = None
        if previous is not None:  # the joints from the compiled chain (within 1e-16 m of landmark_positions)
            w = landmark_chain(model, cand.joints).jacobian(previous, lengths).w
            predicted = camera_stack(cameras).project(w)  # (K, J, 2)
        reference = predicted if previous_index == f - 1 else None
        xy, conf, flip = frame_subject(
            cand.people[f], predicted, reference, cameras, cand.joints, settings.min_confidence,
            settings.check_left_right,
        )  # fmt: skip
        if flip.any():
            swapped[f] = tuple(cand.cameras[k] for k in np.flatnonzero(flip))
        xy_all[i], conf_all[i] = xy, conf
        if previous is not None and previous_index == f - 1:  # the fit of the frame before starts it
            x0 = previous if hips_seen(xy, conf, settings, cand.joints) else None
        else:  # the first frame, or after frames not fitted: the pelvis where the hips are now
            x0 = initial_state(
                model, cameras, lengths, xy, conf, settings, cand.joints, hips_only=previous is not None
            )
            if x0 is not None and previous is not None:
                x0 = np.where(translation, x0, previous)
        if x0 is None:
            failed[f] = "hips not seen by two cameras"
        else:
            res, violations = fit_frame(model, cameras, lengths, xy, conf, x0, settings, cand.joints)
            results[i] = res
            if not res.success:
                failed[f] = res.message
            elif violations:
                failed[f] = "joint limit at convergence: " + "; ".join(str(v) for v in violations)
            else:
                x_all[i], sd_all[i] = res.x, res.sd
                previous, previous_index = res.x, f
        if log_frames:
            _log_frame(cand, failed, swapped, f)
        if on_frame is not None:
            on_frame(f, x_all[i].copy(), lengths)
        if progress is not None:
            progress(f)
        if tick is not None and f >= (a if keep_from is None else keep_from):
            tick()
    return _Track(a, xy_all, conf_all, x_all, sd_all, tuple(results), failed, swapped)


def _log_frame(
    cand: KeypointCandidates, failed: Mapping[int, str], swapped: Mapping[int, tuple[str, ...]], f: int
) -> None:
    """Frame index f's exchanged labels (debug) and failure (warning), as the chain fits it."""
    frame = int(cand.frames[f])
    if f in swapped:
        log.debug("frame %d: left/right labels exchanged in %s", frame, ", ".join(swapped[f]))
    if f in failed:
        log.warning("frame %d not fitted: %s", frame, failed[f])


def _one_after_another(chunks: Sequence[Callable[[Tick | None], Any]], tick: Tick | None) -> list[Any]:
    return [chunk(tick) for chunk in chunks]


def _chunked(
    track: Callable[..., _Track],
    F: int,
    chunk_frames: int,
    run_chunks: RunChunks,
    tick: Tick,
    model: BodyModel,
    lengths: NDArray,
    cand: KeypointCandidates,
) -> _Track:
    """The chain of F frames in chunks, each from its warm-up, joined where they agree (module docstring)."""
    bounds = [(a, min(a + chunk_frames, F)) for a in range(0, F, chunk_frames)]
    chunks = [partial(track, max(0, a - WARM_UP_FRAMES), b, keep_from=a) for a, b in bounds]
    parts = run_chunks(chunks, tick)
    chain = parts[0]
    for (a, b), part in zip(bounds[1:], parts[1:], strict=True):
        if not _agree(chain, part, a - 1, model, lengths, cand.joints):
            start = chain.last_fitted()
            after = f"the fit of frame {int(cand.frames[start[1]])}" if start[1] >= 0 else "no fitted frame"
            log.info("frames %d–%d fitted again after %s: their chunk's warm-up did not end as the frames "
                     "before them", int(cand.frames[a]), int(cand.frames[b - 1]), after)  # fmt: skip
            part = track(a, b, start=start)
        chain = _joined(chain, part, a)
    return chain


def _agree(
    chain: _Track, part: _Track, f: int, model: BodyModel, lengths: NDArray, joints: Sequence[str]
) -> bool:
    """Whether frame index f was fitted in both from the same keypoints, every joint within AGREE_M."""
    i, j = f - chain.first, f - part.first
    xa, xb = chain.x[i], part.x[j]
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(xb))):
        return False
    same = np.array_equal(chain.xy[i], part.xy[j], equal_nan=True)
    if not (same and np.array_equal(chain.conf[i], part.conf[j])):
        return False
    w = landmark_positions(model, np.stack([xa, xb]), lengths, joints)
    return bool(np.max(np.abs(w[0] - w[1])) <= AGREE_M)


def _joined(chain: _Track, part: _Track, a: int) -> _Track:
    """``chain`` (up to frame index a − 1) followed by ``part``'s frames from a on."""
    keep = a - part.first
    return _Track(
        chain.first,
        np.concatenate([chain.xy, part.xy[keep:]]),
        np.concatenate([chain.conf, part.conf[keep:]]),
        np.concatenate([chain.x, part.x[keep:]]),
        np.concatenate([chain.sd, part.sd[keep:]]),
        chain.results + part.results[keep:],
        chain.failed | {f: why for f, why in part.failed.items() if f >= a},
        chain.swapped | {f: names for f, names in part.swapped.items() if f >= a},
    )


def _trial_adjustment(
    model: BodyModel,
    cameras: Sequence[Camera],
    obs: KeypointObservations,
    x_all: NDArray,
    sd_all: NDArray,
    lengths: NDArray,
    good: NDArray,
    settings: KeypointFitSettings,
    failed: dict[int, str],
) -> tuple[AdjustmentResult, NDArray, NDArray]:
    """The joint adjustment of the good frames and the lengths; returns it, lengths and their σ̂.

    Writes the frames' new states and σ̂ into ``x_all`` and ``sd_all`` (F, n_dof) and the frames
    the trial fit pushed against a joint limit into ``failed`` (their rows become nan).
    """
    n = len(model.dofs)
    trial_result, violations = _fit_lengths(model, cameras, obs, x_all, lengths, good, settings)
    if not trial_result.success:
        raise MeasurementError(f"trial fit with estimated lengths failed: {trial_result.message}")
    for v in violations:  # a frame pushed against a joint limit in the trial fit fails too
        frame = int(obs.frames[good[v.frame if v.frame is not None else 0]])
        failed[frame] = f"joint limit at convergence of the trial fit: {v}"
        log.warning("frame %d not fitted: %s", frame, failed[frame])
    li = [model.length_index(name) for name in settings.estimate_lengths]
    z, zsd = trial_result.x, trial_result.sd
    x_all[good] = z[: good.size * n].reshape(-1, n)
    sd_all[good] = zsd[: good.size * n].reshape(-1, n)
    bad = [i for i, f in enumerate(obs.frames) if int(f) in failed]
    x_all[bad], sd_all[bad] = np.nan, np.nan
    lengths, lengths_sd = lengths.copy(), np.zeros(len(lengths))
    lengths[li] = z[good.size * n :]
    lengths_sd[li] = zsd[good.size * n :]
    return trial_result, lengths, lengths_sd


def _log_swaps(camera_names: Sequence[str], swapped: Mapping[int, tuple[str, ...]], n_frames: int) -> None:
    """One INFO line per camera with exchanged labels: in how many (and which first) frames."""
    for name in camera_names:
        frames = [f for f, names in sorted(swapped.items()) if name in names]
        if not frames:
            continue
        shown = ", ".join(str(f) for f in frames[:10]) + (" …" if len(frames) > 10 else "")
        what = "camera %s: left/right labels exchanged in %d of %d frames (%s)"
        log.info(what, name, len(frames), n_frames, shown)


def _fit_lengths(
    model: BodyModel,
    cameras: Sequence[Camera],
    obs: KeypointObservations,
    x_all: NDArray,
    lengths: NDArray,
    good: NDArray,
    settings: KeypointFitSettings,
) -> tuple[AdjustmentResult, list]:
    """One adjustment of all good frames' DOFs and the chosen lengths (arrowhead normal equations).

    Returns the result and the joint-limit violations left at convergence.
    """
    n, G = len(model.dofs), good.size
    li = [model.length_index(name) for name in settings.estimate_lengths]
    length_cols = {i: G * n + k for k, i in enumerate(li)}
    prior_sigma = settings.length_prior_rel * lengths[li]
    names = tuple(f"{d}[{int(obs.frames[f])}]" for f in good for d in model.dof_names) + tuple(
        settings.estimate_lengths
    )

    xy, confidence = obs.xy[good], obs.confidence[good]

    def evaluate(z: NDArray) -> list[RowBlock]:
        L = lengths.copy()
        L[li] = z[G * n :]
        blocks = trial_keypoint_rows(
            model, cameras, z[: G * n].reshape(G, n), L, xy, confidence, settings, joints=obs.joints,
            length_cols=length_cols,
        )  # fmt: skip
        blocks.append(
            prior_rows(z, lengths[li], prior_sigma, np.arange(G * n, G * n + len(li)), kind="length_prior")
        )
        return blocks

    z0 = np.concatenate([x_all[good].ravel(), lengths[li]])
    guard = _LimitGuard(model, G)
    result = adjust(
        evaluate,
        z0,
        names,
        max_iterations=settings.max_iterations,
        tol=settings.tol,
        robust=settings.robust,
        robust_kinds=("point2d",),  # the length priors are not outlier candidates
        update=guard,
        frames=(G, n),  # a frame's rows touch its own DOFs and the lengths: the arrowhead solver
    )
    return result, guard.last_violations
