"""``gaitfit batch``: many trials as tasks on dask.distributed (docs/batch.md).

:func:`plan_batch` decides, before anything is submitted, what each trial needs (analysis, only its
report, nothing, or a refusal); :func:`run_batch` runs the tasks (:func:`~gaitfit.pipeline.
batch_task.analyze_trial`) on a ``LocalCluster`` or an existing scheduler, adds the finished trials
to the archive here in the client (the archive's only writer), and writes ``batch.json`` and
``batch.csv``.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text
from gaitfit.pipeline.batch_manifest import BatchEntry
from gaitfit.pipeline.batch_task import TrialOutcome, analyze_trial, results_figures, results_state
from gaitfit.pipeline.options import AnalyzeOptions

__all__ = ["BatchPlan", "BatchResult", "plan_batch", "run_batch"]

log = logging.getLogger(__name__)

#: A trial's status: analysed, up to date with its report written now, up to date, failed or refused.
STATUSES = ("done", "reported", "skipped", "failed")
#: Threads that hash the trials' files for the resume check.
PLAN_THREADS = 8
#: A trial whose worker dies is run once more (the LocalCluster's ``allowed-failures``).
ALLOWED_FAILURES = 1


def status_counts(outcomes: Sequence[TrialOutcome]) -> dict[str, int]:
    """Trials per status: done, reported (up to date, report written now), skipped, failed."""
    return {s: sum(o.status == s for o in outcomes) for s in STATUSES}


@dataclass(frozen=True)
class BatchPlan:
    """What a trial needs, and the options of its task.

    ``work`` is "analyze", "report" (results up to date, no report yet), "skip" (up to date) or
    "refuse" (``outcome`` says why).
    """

    entry: BatchEntry
    work: str
    options: AnalyzeOptions
    outcome: TrialOutcome | None = None


@dataclass(frozen=True)
class BatchResult:
    """The outcomes in the input's order, the wall time, and where the summary was written."""

    outcomes: list[TrialOutcome]
    seconds: float
    summary_json: Path
    summary_csv: Path

    @property
    def failed(self) -> list[TrialOutcome]:
        """The trials that failed (or were refused)."""
        return [o for o in self.outcomes if o.status == "failed"]

    @property
    def counts(self) -> dict[str, int]:
        """Trials per status (:func:`status_counts`)."""
        return status_counts(self.outcomes)

    @property
    def exit_code(self) -> int:
        """1 when any trial failed, else 0."""
        return 1 if self.failed else 0


def _plan_one(entry: BatchEntry, options: AnalyzeOptions, report: bool, force: bool) -> BatchPlan:
    try:
        state = results_state(entry, options)
    except InputError as exc:  # results exist, but the trial cannot be read now
        state, why = "other", str(exc)
    else:
        why = f"{entry.out}: results exist from other inputs, options or gaitfit version"
    if force or state == "missing":
        return BatchPlan(entry, "analyze", replace(options, force=force))
    if state == "current":
        wants_report = report and not (entry.out / "report.html").is_file()
        return BatchPlan(entry, "report" if wants_report else "skip", options)
    refused = TrialOutcome(
        entry.name, str(entry.trial), str(entry.out), "failed",
        error=f"{why}; --force to replace them", exit_code=2, attempts=0,
    )  # fmt: skip
    return BatchPlan(entry, "refuse", options, refused)


def plan_batch(
    entries: Sequence[BatchEntry], options: AnalyzeOptions, report: bool = False, force: bool = False
) -> list[BatchPlan]:
    """What each trial needs, from its results folder (docs/batch.md, *Resuming*).

    Raises
    ------
    InputError
        Options a batch cannot use (``--observations keypoints``, a per-trial ``--init`` file or
        keypoint folder).
    """
    if options.observations == "keypoints":
        raise InputError("gaitfit batch: --observations keypoints is gaitfit fit-keypoints, not an analysis")
    if options.init not in (None, "auto"):
        raise InputError(f"gaitfit batch: --init {options.init}: only auto (a file belongs to one trial)")
    if options.keypoints_dir is not None or options.masks_dir is not None:
        raise InputError(
            "gaitfit batch: each trial's keypoints/ is used; --keypoints and --masks are per trial"
        )
    # the trials' files hashed in threads (hashlib and the file reads release the GIL): hundreds
    # of trials on a shared file system would otherwise wait for each other's I/O
    with ThreadPoolExecutor(max_workers=PLAN_THREADS) as threads:
        return list(threads.map(lambda e: _plan_one(e, options, report, force), entries))


def _skipped(entry: BatchEntry) -> TrialOutcome:
    cadence, gps = results_figures(entry.out)
    return TrialOutcome(
        entry.name, str(entry.trial), str(entry.out), "skipped", cadence_steps_per_min=cadence, gps_deg=gps,
        attempts=0,
    )  # fmt: skip


def _archive(archive: Any, entry: BatchEntry) -> str | None:
    """Add the trial's results to the archive; the problem as text when that fails (not a duplicate)."""
    from gaitfit.errors import GaitfitError
    from gaitfit.store import DuplicateTrialError

    try:
        archive.add(entry.out, subject=entry.subject, session=entry.session, tags=entry.tags)
    except DuplicateTrialError as exc:
        there = archive.show(exc.existing_id)["results_path"]
        if Path(there).resolve() == entry.out.resolve():
            return None  # this analysis, archived by an earlier run (a resumed batch)
        return str(exc)  # another trial's results with the same angles and joints
    except GaitfitError as exc:
        return str(exc)
    return None


def _start_cluster(scheduler: str | None, workers: int | None, memory_limit: str | None) -> tuple[Any, Any]:
    """(client, cluster or None): a LocalCluster on the loopback interface, or the given scheduler."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        log.info("scheduler %s: %d workers", scheduler, len(client.scheduler_info()["workers"]))
        return client, None
    n = workers or os.cpu_count() or 1
    has_dashboard = importlib.util.find_spec("bokeh") is not None  # the dashboard needs it
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        # a free port for the scheduler's web server, which runs without bokeh too: two batches
        # at once do not compete for dask's default 8787
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
            memory_limit=memory_limit or "auto", dashboard_address="127.0.0.1:0",
        )  # fmt: skip
    client = Client(cluster)
    where = cluster.dashboard_link if has_dashboard else "none (pip install bokeh for it)"
    log.info("LocalCluster of %d workers (%s each); dashboard %s", n, memory_limit or "auto", where)
    return client, cluster


def _deaths(client: Any, key: str) -> int:
    """How often the task's worker died under it (the scheduler's count); 0 where it cannot say."""

    def suspicious(dask_scheduler: Any, key: str = key) -> int:
        ts = dask_scheduler.tasks.get(key)
        return int(ts.suspicious) if ts is not None else 0

    try:
        return int(client.run_on_scheduler(suspicious))
    except Exception:  # noqa: BLE001 - a scheduler that does not allow it: count unknown
        return 0


def _died(entry: BatchEntry, exc: BaseException, deaths: int) -> TrialOutcome:
    """The outcome of a task that returned none: its worker died too often, or it did not run."""
    from distributed import KilledWorker

    text = " ".join(str(exc).split())[:300]
    if isinstance(exc, KilledWorker):
        times = {1: "once", 2: "twice"}.get(deaths, f"{deaths} times")
        why = f"its worker died {times} (killed, or beyond its memory limit)"
    else:
        why = f"the task failed: {type(exc).__name__}: {text}"
    attempts = max(deaths, 1)
    return TrialOutcome(
        entry.name, str(entry.trial), str(entry.out), "failed", error=why, exit_code=1, attempts=attempts
    )


Progress = Callable[[int, int, int, int], None]  # (done, failed, running, total)


def _run_tasks(
    client: Any,
    plans: list[BatchPlan],
    report: bool,
    archive: Any,
    progress: Progress | None,
    out: dict[str, TrialOutcome],
) -> None:
    """Submit the plans' tasks, and put each outcome into ``out`` (by trial name) as it comes."""
    from distributed import as_completed

    n_workers = max(1, len(client.scheduler_info()["workers"]))
    futures = {}
    for p in plans:
        key = f"gaitfit-batch-{p.entry.name}-{os.urandom(4).hex()}"
        fut = client.submit(
            analyze_trial, p.entry, p.options, report, p.work == "analyze", key=key, pure=False
        )
        futures[fut] = p
    failed = 0
    if progress is not None:
        progress(0, 0, min(n_workers, len(futures)), len(futures))
    for fut in as_completed(list(futures)):
        p = futures[fut]
        deaths = _deaths(client, fut.key)
        try:
            outcome = replace(fut.result(), attempts=deaths + 1)
            if p.work == "report" and outcome.status == "done":
                outcome = replace(outcome, status="reported")
        except Exception as exc:  # noqa: BLE001 - the worker died twice, or the task did not run
            outcome = _died(p.entry, exc, deaths)
        for line in outcome.warnings:
            log.warning("%s: %s", p.entry.name, line)
        if outcome.status in ("done", "reported"):
            problem = _archive(archive, p.entry)
            if problem is not None:
                log.warning("%s: not archived: %s", p.entry.name, problem)
        else:
            failed += 1
            log.error("%s: %s", p.entry.name, outcome.error)
        if deaths:
            log.warning("%s: its worker died %d times during it", p.entry.name, deaths)
        out[p.entry.name] = outcome
        fut.release()
        if progress is not None:
            left = len(futures) - len(out)
            progress(len(out) - failed, failed, min(n_workers, left), len(futures))


def _write_summary(
    out_dir: Path, outcomes: list[TrialOutcome], seconds: float, where: str
) -> tuple[Path, Path]:
    rows = [o.row() for o in outcomes]
    counts = status_counts(outcomes)
    doc = {"software": "gaitfit", "cluster": where, "seconds": seconds, "counts": counts, "trials": rows}
    js = atomic_write_text(out_dir / "batch.json", json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["trial"], lineterminator="\n")
    writer.writeheader()
    writer.writerows([{k: ("" if v is None else v) for k, v in r.items()} for r in rows])
    return js, atomic_write_text(out_dir / "batch.csv", buf.getvalue())


def run_batch(
    plans: Sequence[BatchPlan],
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    memory_limit: str | None = None,
    db: str | None = None,
    report: bool = False,
    progress: Progress | None = None,
) -> BatchResult:
    """Run the plans' tasks; archive finished trials; write ``batch.json`` and ``batch.csv`` in ``out_dir``.

    ``db`` the archive (default ``out_dir/archive.sqlite``); ``scheduler`` an existing cluster's
    address, else a ``LocalCluster`` of ``workers`` processes of ``memory_limit`` each.

    Raises
    ------
    KeyboardInterrupt
        Interrupted: after the summary is written, the trials not finished in it as interrupted.
    """
    from gaitfit.store import Archive

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    todo = [p for p in plans if p.work in ("analyze", "report")]
    results: dict[str, TrialOutcome] = {}
    where, interrupted = "none", False
    with Archive(db or out_dir / "archive.sqlite") as archive:
        for p in plans:
            if p.work == "skip":  # up to date: archived if an earlier run did not get to it
                problem = _archive(archive, p.entry)
                if problem is not None:
                    log.warning("%s: not archived: %s", p.entry.name, problem)
        if not todo:
            log.info(
                "nothing to do: %d trials up to date, %d refused",
                len(plans) - _n_refused(plans),
                _n_refused(plans),
            )
        else:
            client, cluster = _start_cluster(scheduler, workers, memory_limit)
            where = scheduler or f"LocalCluster of {len(client.scheduler_info()['workers'])} workers"
            try:
                _run_tasks(client, todo, report, archive, progress, results)
            except KeyboardInterrupt:  # the summary still says what finished; then the interrupt
                interrupted = True
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    outcomes = []
    for p in plans:
        if p.work == "refuse":
            assert p.outcome is not None
            outcomes.append(p.outcome)
        elif p.work == "skip":
            outcomes.append(_skipped(p.entry))
        else:
            outcomes.append(results.get(p.entry.name) or _interrupted(p.entry))
    seconds = time.perf_counter() - t0
    js, cs = _write_summary(out_dir, outcomes, seconds, where)
    if interrupted:
        log.warning("interrupted: %d of %d trials finished; summary in %s", len(results), len(todo), js)
        raise KeyboardInterrupt
    return BatchResult(outcomes, seconds, js, cs)


def _interrupted(entry: BatchEntry) -> TrialOutcome:
    """A trial the batch was interrupted before (its results untouched: a re-run analyses it)."""
    return TrialOutcome(
        entry.name, str(entry.trial), str(entry.out), "failed",
        error="interrupted before it finished (a re-run analyses it)", exit_code=130, attempts=0,
    )  # fmt: skip


def _n_refused(plans: Sequence[BatchPlan]) -> int:
    return sum(p.work == "refuse" for p in plans)
