"""The task of one trial in ``gaitfit batch``, and whether its results are already up to date.

:func:`analyze_trial` runs on a dask worker (any process that imports gaitfit): its arguments and
its :class:`TrialOutcome` pickle, it forks nothing (``jobs = 1``), and it never raises — a failed
trial comes back as an outcome with its message and exit code (docs/batch.md).
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gaitfit
from gaitfit.errors import GaitfitError
from gaitfit.io.results import read_results_json
from gaitfit.pipeline.batch_manifest import BatchEntry
from gaitfit.pipeline.options import AnalyzeOptions

__all__ = ["COMPLETE_FILES", "TrialOutcome", "analyze_trial", "results_figures", "results_state"]

#: The files every analysis writes: results with all of them (and a readable fit.json) are complete.
COMPLETE_FILES = ("angles.csv", "joints.csv", "fit.json")
_STAGING = ".gaitfit-new-*"  # io/publish's staging folders


@dataclass(frozen=True)
class TrialOutcome:
    """What became of one trial: ``status`` "done", "reported", "skipped" (up to date) or "failed".

    ``exit_code`` is what ``gaitfit analyze`` would have exited with (0, 1 or 2); ``warnings`` the
    analysis's logged warnings; ``attempts`` how often the cluster ran the task (a worker that
    died counts).
    """

    name: str
    trial: str
    out: str
    status: str
    seconds: float | None = None
    cadence_steps_per_min: float | None = None
    gps_deg: float | None = None
    error: str | None = None
    exit_code: int = 0
    warnings: tuple[str, ...] = ()
    attempts: int = 1

    def row(self) -> dict[str, Any]:
        """The outcome as a row of ``batch.csv`` / ``batch.json``."""
        return {
            "trial": self.name, "trial_folder": self.trial, "results": self.out, "status": self.status,
            "seconds": self.seconds, "cadence_steps_per_min": self.cadence_steps_per_min,
            "gps_deg": self.gps_deg, "exit_code": self.exit_code, "attempts": self.attempts,
            "error": self.error,
        }  # fmt: skip


class _TaskLogs(logging.Handler):
    """The gaitfit warnings of each running task, by thread (a worker may run several at once)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.by_thread: dict[int, list[str]] = {}

    def emit(self, record: logging.LogRecord) -> None:
        lines = self.by_thread.get(record.thread or 0)
        if lines is not None:
            lines.append(f"{record.levelname.lower()}: {record.getMessage()}")


_LOGS_LOCK = threading.Lock()
_LOGS: _TaskLogs | None = None


def _task_logs() -> _TaskLogs:
    """The process's handler of the tasks' logs, installed once (gaitfit's logs stay off stderr)."""
    global _LOGS
    with _LOGS_LOCK:
        if _LOGS is None:
            _LOGS = _TaskLogs()
            logger = logging.getLogger("gaitfit")
            logger.addHandler(_LOGS)
            logger.setLevel(logging.INFO)
            logger.propagate = False  # the client logs them, with the trial's name
        return _LOGS


def _number(doc: dict[str, Any] | None, *keys: str) -> float | None:
    value: Any = doc
    for k in keys:
        value = value.get(k) if isinstance(value, dict) else None
    return float(value) if isinstance(value, int | float) else None


def _json_or_none(path: Path) -> dict[str, Any] | None:
    try:
        return read_results_json(path, nonfinite_as_none=True) if path.is_file() else None
    except (GaitfitError, OSError, ValueError):
        return None


def _remove_stale_staging(out: Path) -> None:
    """Staging folders a killed attempt left in ``out`` (only this trial's task writes there)."""
    if out.is_dir():
        for stale in out.glob(_STAGING):
            shutil.rmtree(stale, ignore_errors=True)


def analyze_trial(
    entry: BatchEntry, options: AnalyzeOptions, report: bool, analyze: bool = True
) -> TrialOutcome:
    """Analyse one trial into ``entry.out`` (and write its report); the outcome, never an exception.

    ``analyze`` False only writes the report of up-to-date results. ``options.jobs`` is set to 1:
    the cluster runs one trial per worker thread.
    """
    from gaitfit.pipeline.analyze import run_analyze
    from gaitfit.report import write_report

    logs = _task_logs()
    me = threading.get_ident()
    logs.by_thread[me] = []
    t0 = time.perf_counter()
    status, error, code = "done", None, 0
    try:
        _remove_stale_staging(entry.out)
        if analyze:
            run_analyze(entry.trial, entry.out, replace(options, jobs=1))
        if report:
            write_report([entry.out], force=True)
    except GaitfitError as exc:
        status, error, code = "failed", str(exc), exc.exit_code
    except Exception as exc:  # noqa: BLE001 - one trial's surprise must not end the batch
        text = " ".join(str(exc).split())
        status, error, code = "failed", f"internal error: {type(exc).__name__}: {text[:300]}", 1
    finally:
        warnings = tuple(logs.by_thread.pop(me, ()))
    seconds = time.perf_counter() - t0
    cadence, gps = results_figures(entry.out) if status == "done" else (None, None)
    return TrialOutcome(
        entry.name, str(entry.trial), str(entry.out), status, seconds, cadence, gps, error, code, warnings
    )


def results_figures(out: Path) -> tuple[float | None, float | None]:
    """(cadence in steps/min, overall GPS in degrees) of a results folder; None where not there."""
    st = _json_or_none(out / "spatiotemporal.json")
    scores = _json_or_none(out / "scores.json")
    return _number(st, "cadence_steps_per_min"), _number(scores, "gps_deg", "overall")


def _comparable(inputs: dict[str, Any]) -> dict[str, Any]:
    """The checksums and the start mode of ``fit.json`` ``inputs`` (not the paths, which may move)."""
    return {k: v for k, v in inputs.items() if k.endswith("_sha256") or k == "start"}


def results_state(entry: BatchEntry, options: AnalyzeOptions) -> str:
    """The state of the trial's results: "missing", "current" (up to date) or "other".

    "missing": nothing of a results folder there; "current": complete, same inputs, options and
    gaitfit version; "other": anything else.

    "current" compares ``fit.json``'s ``inputs`` checksums and ``software_version`` with what an
    analysis of the trial with ``options`` would record now (the trial's files are read and
    hashed: a trial that cannot be read raises its :class:`InputError`).
    """
    from gaitfit.body import load_model
    from gaitfit.io.atomic import RESULTS_FOLDER_ENTRIES
    from gaitfit.pipeline.analyze_inputs import read_inputs
    from gaitfit.pipeline.fit_record import input_checksums

    out = entry.out
    if not out.is_dir() or not any((out / n).exists() for n in RESULTS_FOLDER_ENTRIES):
        return "missing"
    if not all((out / n).is_file() for n in COMPLETE_FILES):
        return "other"
    fit = _json_or_none(out / "fit.json")
    if fit is None or not isinstance(fit.get("inputs"), dict):
        return "other"
    if fit.get("software_version") != gaitfit.__version__:
        return "other"
    now = input_checksums(read_inputs(entry.trial, options), options, load_model("legs_cones").source)
    return "current" if _comparable(now) == _comparable(fit["inputs"]) else "other"
