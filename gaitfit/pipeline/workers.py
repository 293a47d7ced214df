"""Worker processes of ``gaitfit analyze``: what every frame's fit shares, and the per-frame tasks.

The pool starts after the segmentation; every worker gets the :class:`FitContext` — model,
cameras, settings, every frame's bit-packed masks and keypoints — once, when it starts
(inherited with the ``fork`` start method, pickled with ``spawn``: the results are the same), and
tasks carry only frame indices, states and shapes. Workers never decode video: PyAV's frame
conversion hung in a child forked from a process that had decoded before. Chunks of consecutive
frames are the tasks; results never depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from gaitfit.body import BodyModel
from gaitfit.estimation.normal import (
    NormalBlock,
    jackknife_sd,
    leave_one_group_out,
    normal_block,
    robust_scale,
)
from gaitfit.fit.contour_frame import contour_fit_frame
from gaitfit.fit.contour_model import FittingModel
from gaitfit.fit.contour_rows import contour_serial_sums, frame_rows
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.correspondences import correspondences
from gaitfit.shape import Cone, TemplateAttachment

__all__ = [
    "CHUNK",
    "MAX_JOBS",
    "START_METHODS",
    "FitContext",
    "FrameResult",
    "fit_frames",
    "normal_chunk",
    "poor_fits",
    "refit_poor_frames",
    "run_chunks",
    "search_chunk",
    "serial_chunk",
    "unpack_masks",
    "worker_pool",
]

CHUNK = 4  # frames per task of the per-frame fit (a failed frame restarts from the one before)
MAX_JOBS = 8


@dataclass(frozen=True)
class FitContext:
    """What every per-frame fit of a trial shares; workers inherit it when they are forked."""

    model: BodyModel
    cameras: tuple
    settings: ContourFitSettings
    shapes: list[tuple[int, int]]
    packed: list[list[np.ndarray]]  # every frame's bit-packed masks, one per camera
    keypoints: list[tuple[np.ndarray, np.ndarray] | None]  # every frame's keypoint rows' data, or None


# the process's FitContext: set by worker_pool here, and by _init_worker in every worker
_CONTEXT: FitContext | None = None
#: Start methods of the worker processes.
START_METHODS = ("fork", "spawn", "forkserver")


@dataclass(frozen=True)
class FrameResult:
    """One per-frame contour fit, or why it is not a measurement (``failure``).

    State, σ̂, σ̂0, redundancy, iterations, per-camera residual RMS and matched edges, and the
    serial sums of :func:`gaitfit.fit.contour_rows.contour_serial_sums`.
    """

    x: np.ndarray | None = None
    sd: np.ndarray | None = None
    sigma0: float = float("nan")
    redundancy: int = 0
    iterations: int = 0
    rms: np.ndarray | None = None
    n_found: np.ndarray | None = None
    failure: str | None = None
    serial: tuple[float, float, int] = (0.0, 0.0, 0)


def unpack_masks(packed: Sequence[np.ndarray], shapes: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    """The bool masks of one frame from their ``np.packbits`` form, one per camera (h, w)."""
    return [
        np.unpackbits(m, count=h * w).reshape(h, w).astype(bool)
        for m, (h, w) in zip(packed, shapes, strict=True)
    ]


def _fitting(
    ctx: FitContext, cones: Sequence[Cone], templates: Sequence[TemplateAttachment], lengths: np.ndarray
) -> FittingModel:
    """The fitting model of a task: the context's body model with the task's shapes and lengths.

    The foot templates only with ``settings.use_feet``.
    """
    return FittingModel(ctx.model, tuple(cones), tuple(templates), lengths).with_feet(ctx.settings.use_feet)


def _init_worker(context: FitContext) -> None:
    global _CONTEXT
    _CONTEXT = context
    # a forked worker inherits the parent's progress-bar proxies of stdout/stderr, not the thread
    # that draws them: what a worker writes goes to the real streams
    sys.stdout, sys.stderr = sys.__stdout__, sys.__stderr__
    # One thread per worker. The fits' normal matrices are small (12–150 unknowns), so BLAS threads
    # only contend for the cores; OpenCV runs without its thread pool, whose threads a forked child
    # does not inherit (a precaution). The workers never decode video: PyAV's frame conversion hung
    # in a child forked from a process that had decoded before.
    threadpool_limits(limits=1, user_api="blas")
    cv2.setNumThreads(0)


def fit_chunk(task: tuple) -> list[tuple[int, FrameResult]]:
    """Fit consecutive frames; a frame without starting values starts from the one before."""
    ctx = _CONTEXT
    assert ctx is not None
    cones, templates, lengths, frames, starts = task
    fitting = _fitting(ctx, cones, templates, lengths)
    out = []
    previous = None
    for f, start in zip(frames, starts, strict=True):
        kp = ctx.keypoints[f]
        if not np.all(np.isfinite(start)):
            if previous is None:
                out.append(
                    (f, FrameResult(failure="no starting values (the keypoint fit failed in this frame)"))
                )
                continue
            start = previous
        masks = unpack_masks(ctx.packed[f], ctx.shapes)
        fit = contour_fit_frame(fitting, ctx.cameras, masks, start, ctx.settings, keypoints=kp)
        if fit.failure is not None:
            out.append((f, FrameResult(failure=fit.failure)))
        else:
            res = fit.adjustment
            previous = np.asarray(res.x)
            fr = FrameResult(
                np.asarray(res.x), np.asarray(res.sd), float(res.sigma0), int(res.redundancy),
                int(fit.iterations), fit.residual_rms_px, fit.n_found, serial=fit.serial_sums,
            )  # fmt: skip
            out.append((f, fr))
    return out


ROBUST_KINDS = ("contour", "point2d")  # the floor condition is not an outlier candidate


def _normal(rows: list, scale: float | None, n: int) -> NormalBlock | None:
    return normal_block(rows, n, scale=scale, robust_kinds=ROBUST_KINDS) if rows else None


def search_chunk(task: tuple) -> list[tuple[int, tuple]]:
    """Correspondences, robust scale and normal equations of consecutive frames at given states.

    The task is (cones, templates, lengths, frames, states, length_names): the normal equations
    are over the DOFs and then the lengths named (estimated in the sequence adjustment).
    """
    ctx = _CONTEXT
    assert ctx is not None
    cones, templates, lengths, frames, states, length_names = task
    fitting = _fitting(ctx, cones, templates, lengths)
    out = []
    for f, x in zip(frames, states, strict=True):
        masks = unpack_masks(ctx.packed[f], ctx.shapes)
        obs = correspondences(fitting, ctx.cameras, masks, x, ctx.settings)
        rows = frame_rows(
            fitting, ctx.cameras, x, obs, ctx.settings, ctx.keypoints[f], length_names=length_names
        )
        scale = robust_scale(rows, ROBUST_KINDS) if ctx.settings.robust else None
        out.append((f, ((obs, scale), _normal(rows, scale, len(ctx.model.dofs) + len(length_names)))))
    return out


def normal_chunk(task: tuple) -> list[tuple[int, NormalBlock | None]]:
    """Each frame's rows at its state with fixed correspondences, reduced to normal equations.

    The task is (cones, templates, lengths, frames, states, correspondences, length_names), as
    :func:`search_chunk`'s with the correspondences it found.
    """
    ctx = _CONTEXT
    assert ctx is not None
    cones, templates, lengths, frames, states, corr, length_names = task
    fitting = _fitting(ctx, cones, templates, lengths)
    out: list[tuple[int, NormalBlock | None]] = []
    for f, x, (obs, scale) in zip(frames, states, corr, strict=True):
        rows = frame_rows(
            fitting, ctx.cameras, x, obs, ctx.settings, ctx.keypoints[f], length_names=length_names
        )
        out.append((f, _normal(rows, scale, len(ctx.model.dofs) + len(length_names))))
    return out


def serial_chunk(task: tuple) -> list[tuple[int, tuple[float, float, int]]]:
    """:func:`contour_serial_sums` of consecutive frames at their states and correspondences."""
    ctx = _CONTEXT
    assert ctx is not None
    cones, templates, lengths, frames, states, corr = task
    fitting = _fitting(ctx, cones, templates, lengths)
    return [
        (f, contour_serial_sums(fitting, ctx.cameras, x, obs, ctx.settings))
        for f, x, (obs, _) in zip(frames, states, corr, strict=True)
    ]


def run_chunks(
    pool: ProcessPoolExecutor | None, fn: Callable[[tuple], list], tasks: Sequence[tuple]
) -> Iterator[list]:
    """``fn`` of every task, in ``pool`` (as they complete) or here (in order)."""
    if pool is None:
        return (fn(t) for t in tasks)
    return (fut.result() for fut in as_completed([pool.submit(fn, t) for t in tasks]))


def fit_frames(
    pool: ProcessPoolExecutor | None,
    fitting: FittingModel,
    frames: Sequence[int],
    starts: np.ndarray,
    *,
    chunk: int = CHUNK,
    progress: Callable[[int], None] | None = None,
) -> dict[int, FrameResult]:
    """Per-frame fits of ``frames`` (indices into the per-frame sequences), in ``pool`` or here.

    Chunks of ``chunk`` consecutive frames are the tasks; results do not depend on the pool.
    The tasks carry the fitting model's shapes and lengths; its body model is the context's.
    """
    frames = list(frames)
    chunks = [frames[a : a + chunk] for a in range(0, len(frames), chunk)]
    cones, templates, lengths = fitting.cones, fitting.templates, fitting.lengths
    tasks = [(cones, templates, lengths, c, starts[c]) for c in chunks]
    out: dict[int, FrameResult] = {}
    for outcome in run_chunks(pool, fit_chunk, tasks):
        out.update(outcome)
        if progress is not None:
            progress(len(out))
    return out


def frame_jackknife(
    pool: ProcessPoolExecutor | None,
    fitting: FittingModel,
    results: dict[int, FrameResult],
    length_shifts: dict[int, np.ndarray] | None = None,
) -> dict[int, np.ndarray]:
    """The camera jackknife of the per-frame fits (``--motion-model none``): σ per frame and DOF.

    At each frame's fit the rows are built once more (correspondences at the solution), and each
    camera is left out in turn — its rows, and the segment lengths moved as the shape fit's
    jackknife moved them without that camera (``length_shifts``, camera index → ΔL) —, one
    Gauss–Newton step each (:func:`gaitfit.estimation.normal.leave_one_group_out`). The σ is
    sqrt((K−1)/K·Σ_k (x_(−k) − x̄)²) over the K cameras whose leaving out leaves the frame
    determined; a frame with fewer than three gets none (no entry).
    """
    model = fitting.model
    frames = sorted(f for f, fr in results.items() if fr.failure is None)
    shifts = length_shifts or {}
    moved = sorted({model.length_names[i] for d in shifts.values() for i in np.flatnonzero(d)})
    li = np.array([model.length_index(nm) for nm in moved], dtype=int)
    chunks = [frames[a : a + CHUNK] for a in range(0, len(frames), CHUNK)]
    cones, templates, lengths = fitting.cones, fitting.templates, fitting.lengths
    tasks = [
        (cones, templates, lengths, c, np.array([results[f].x for f in c]), tuple(moved)) for c in chunks
    ]
    n = len(model.dofs)
    out: dict[int, np.ndarray] = {}
    for outcome in run_chunks(pool, search_chunk, tasks):
        for f, (_, nb) in outcome:
            if nb is None:
                continue
            steps = leave_one_group_out(nb, n, {k: d[li] for k, d in shifts.items()} if moved else None)
            if len(steps) < 3:
                continue
            out[f] = jackknife_sd(np.stack(list(steps.values())))
    return out


POOR_FIT_Z = 4.0
"""A frame's σ̂0 this many robust σ above the median of the trial's frames marks a poor fit …"""
POOR_FIT_RATIO = 1.25
"""… if it is also this many times the median (a trial whose frames all fit alike has a tiny MAD)."""


def poor_fits(results: dict[int, FrameResult]) -> list[int]:
    """Frames whose fit explains its contours clearly worse than the trial's other frames do.

    A per-frame fit can converge into a local minimum — typically a swinging leg pulled onto the
    standing one when the swinging foot is lost in some masks — and still find edges for most of
    its contour points. Such a fit stands out by its σ̂0 (1.3 against 0.6–0.9 for the other frames
    of the trial where this was found): above the median by more than ``POOR_FIT_Z`` robust σ
    (1.4826 MAD) and by a factor ``POOR_FIT_RATIO``. Needs five or more fitted frames.
    """
    s0 = {f: r.sigma0 for f, r in results.items() if r.failure is None and np.isfinite(r.sigma0)}
    if len(s0) < 5:
        return []
    s = np.array(list(s0.values()))
    med = float(np.median(s))
    mad = 1.4826 * float(np.median(np.abs(s - med)))
    limit = max(med + POOR_FIT_Z * mad, POOR_FIT_RATIO * med)
    return sorted(f for f, v in s0.items() if v > limit)


def refit_poor_frames(
    pool: ProcessPoolExecutor | None,
    fitting: FittingModel,
    results: dict[int, FrameResult],
) -> tuple[dict[int, FrameResult], dict[str, Any]]:
    """Poor (:func:`poor_fits`) and failed frames fitted again from their neighbours' fits.

    Each such frame is fitted from the fitted state of the nearest good frame before it and of
    the nearest good frame after it (tracking, as the source's fits started from the frame
    before); the fit with the smallest σ̂0 is kept if it is a measurement and better than the
    frame's own. Returns the updated results and, per frame retried, what was done (fit.json).
    """
    poor = set(poor_fits(results))
    retry = sorted(
        f for f, r in results.items()
        if f in poor or (r.failure is not None and not r.failure.startswith("no starting values"))
    )  # fmt: skip
    good = np.array(sorted(f for f, r in results.items() if r.failure is None and f not in poor), dtype=int)
    if not retry or good.size == 0:
        return results, {}
    n = len(next(r.x for r in results.values() if r.x is not None))
    candidates: dict[int, list[tuple[int, FrameResult]]] = {f: [] for f in retry}
    for side in ("before", "after"):
        starts = np.full((max(results) + 1, n), np.nan)
        frames = []
        for f in retry:
            near = good[good < f] if side == "before" else good[good > f]
            if near.size:
                g = int(near[-1] if side == "before" else near[0])
                starts[f] = results[g].x
                frames.append((f, g))
        if not frames:
            continue
        fits = fit_frames(pool, fitting, [f for f, _ in frames], starts, chunk=1)
        for f, g in frames:
            candidates[f].append((g, fits[f]))
    out = dict(results)
    report: dict[str, Any] = {}
    for f in retry:
        own = results[f]
        ok = [(g, r) for g, r in candidates[f] if r.failure is None]
        best = min(ok, key=lambda gr: gr[1].sigma0, default=None)
        before = None if own.failure is not None else round(float(own.sigma0), 3)
        entry: dict[str, Any] = {"why": "poor fit" if f in poor else own.failure, "sigma0_before": before}
        if best is not None and (own.failure is not None or best[1].sigma0 < own.sigma0):
            out[f] = best[1]
            entry.update(started_from_frame=best[0], sigma0_after=round(float(best[1].sigma0), 3))
        else:
            entry.update(started_from_frame=None, sigma0_after=before)
        report[str(f)] = entry
    return out, report


def worker_pool(
    jobs: int, context: FitContext, start_method: str = "fork"
) -> AbstractContextManager[ProcessPoolExecutor | None]:
    """``jobs`` worker processes sharing ``context``, or None (work here) for one job.

    ``start_method`` is :mod:`multiprocessing`'s: ``fork`` (the default here: the context is
    inherited, no copy), ``spawn`` or ``forkserver`` (the context is pickled to every worker once).

    Raises
    ------
    ValueError
        Another start method (a programming error: :class:`AnalyzeOptions` checks the option).
    """
    global _CONTEXT
    _CONTEXT = context
    if jobs <= 1:
        return nullcontext(None)
    if start_method not in START_METHODS:
        raise ValueError(f"start_method: expected one of {START_METHODS}, got {start_method!r}")
    method = multiprocessing.get_context(start_method)
    return ProcessPoolExecutor(jobs, mp_context=method, initializer=_init_worker, initargs=(context,))
