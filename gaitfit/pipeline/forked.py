"""A computation in a forked child process, its result (and items it sends on the way) read here.

``analyze`` keeps a core busy this way where its own process would otherwise wait on itself: the
keypoint start runs in a child while this process segments (:mod:`gaitfit.pipeline.start_process`),
and the overlay images are drawn in one while this process computes the outcomes. The child is
forked, so it inherits everything it needs and nothing is pickled on the way in.

The child's log records are sent along and emitted here; an error in it is raised here as the same
error (one that does not pickle and unpickle as a RuntimeError with its text); a child that dies is reported
with its exit code. :func:`run_here_or_forked` computes the same in this process where processes
are not forked: the results never depend on it.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import pickle
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from multiprocessing.connection import Connection
from typing import Any, Protocol

__all__ = ["Computed", "ForkedCall", "Pending", "frozen_collector", "run_here_or_forked", "run_in_processes"]


@contextmanager
def frozen_collector() -> Iterator[None]:
    """The objects alive now set aside from the garbage collector while the block runs (``gc.freeze``).

    A command's modules, numba's compiled code and the models stay alive to its end: without this
    every full collection of the block traverses them again (f100's last one 92 → 20 ms, 0.2 →
    0.11 s of collecting in all), and a forked child copies their pages by collecting them.
    Afterwards they are collected as before (a process that goes on: a batch worker, a test).
    Within an outer block it does nothing.
    """
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


#: ``compute(emit)``: the child's work; ``emit(item)`` sends an item to the parent on the way.
Compute = Callable[[Callable[[Any], None]], Any]


class Pending(Protocol):
    """A result that is, or will be, there."""

    def result(self) -> Any:
        """The result, waiting for it; raises the computation's error."""
        ...

    def close(self) -> None:
        """Stop whatever still works on it."""
        ...


class Computed:
    """A result computed already (here)."""

    def __init__(self, value: Any) -> None:
        self._value = value

    def result(self) -> Any:
        """The value."""
        return self._value

    def close(self) -> None:
        """Nothing runs."""


class _ForwardLogs(logging.Handler):
    """In the child: every log record sent to the parent, its message formatted."""

    def __init__(self, conn: Connection) -> None:
        super().__init__()
        self.conn = conn

    def emit(self, record: logging.LogRecord) -> None:
        try:  # the message and traceback as text: arguments and exceptions need not pickle
            if record.exc_info and not record.exc_text:
                record.exc_text = logging.Formatter().formatException(record.exc_info)
            record.msg, record.args, record.exc_info = record.getMessage(), None, None
            record.__dict__ = {k: v for k, v in record.__dict__.items() if _pickles(v)}
            self.conn.send(("log", record))
        except Exception:  # noqa: BLE001 — as any handler: a bad record is reported, the work goes on
            self.handleError(record)


def _pickles(value: object) -> bool:
    try:
        pickle.dumps(value)
    except Exception:  # noqa: BLE001 — whatever pickling raises
        return False
    return True


def _child(conn: Connection, compute: Compute, what: str) -> None:
    # the parent's progress bar may have wrapped stdout/stderr, and its refresh thread did not
    # come along: write to the real streams
    sys.stdout, sys.stderr = sys.__stdout__, sys.__stderr__
    root = logging.getLogger()
    for h in list(root.handlers):  # the parent's handlers write to its console
        root.removeHandler(h)
    root.addHandler(_ForwardLogs(conn))
    try:
        value = compute(lambda item: conn.send(("item", item)))
    except BaseException as exc:  # noqa: BLE001 — every error goes to the parent, which raises it
        try:
            pickle.loads(pickle.dumps(exc))  # it must come back as itself, or as its text
            conn.send(("error", exc))
        except Exception:  # noqa: BLE001 — an error that does not pickle, or not back
            conn.send(("error", RuntimeError(f"{what} failed: {exc!r}")))
    else:
        conn.send(("done", value))
    finally:
        conn.close()


class ForkedCall:
    """``compute(emit)`` in a forked child; ``on_item`` gets what it emits, as it is read here.

    ``wait`` and ``result`` may be called from several threads. ``what`` names the computation
    in the error where the child dies.
    """

    def __init__(self, compute: Compute, what: str, on_item: Callable[[Any], None] | None = None) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child_end = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(child_end, compute, what), name=what, daemon=True)
        self._proc.start()
        child_end.close()
        self._what, self._on_item = what, on_item
        self._lock = threading.Lock()
        self._finished = False
        self._value: Any = None
        self._error: BaseException | None = None

    def _receive(self) -> None:
        """One message from the child (called with the lock held)."""
        try:
            msg = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(5)
            code = self._proc.exitcode
            self._error = RuntimeError(f"{self._what}: its process ended without a result (exit code {code})")
            return
        except Exception as exc:  # noqa: BLE001 — a message that does not unpickle (an odd exception)
            self._error = RuntimeError(f"{self._what}: a message of its process could not be read ({exc!r})")
            return
        if msg[0] == "item":
            if self._on_item is not None:
                self._on_item(msg[1])
        elif msg[0] == "log":
            logging.getLogger(msg[1].name).handle(msg[1])
        elif msg[0] == "error":
            self._error = msg[1]
        else:
            self._finished, self._value = True, msg[1]

    def wait(self, until: Callable[[], bool]) -> None:
        """Read the child's messages until ``until()`` holds or it has finished; raise its error."""
        with self._lock:
            while not until() and not self._finished and self._error is None:
                self._receive()
            if self._error is not None:
                raise self._error

    def result(self) -> Any:
        """The child's result, waiting for it; raises its error (RuntimeError where it died)."""
        self.wait(lambda: False)
        self._proc.join()
        return self._value

    def close(self) -> None:
        """The child stopped (where it still runs) and joined."""
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join()
        self._conn.close()


def run_here_or_forked(compute: Compute, what: str, fork: bool) -> Pending:
    """``compute`` in a forked child (:class:`ForkedCall`) with ``fork``, else here and now."""
    if fork:
        return ForkedCall(compute, what)
    return Computed(compute(lambda item: None))


#: ``task(tick)``: one of :func:`run_in_processes`'s computations; it calls ``tick()`` as it goes.
Task = Callable[[Callable[[], None] | None], Any]


def run_in_processes(
    tasks: Sequence[Task], tick: Callable[[], None] | None, jobs: int, what: str
) -> list[Any]:
    """Every ``task(tick)`` computed, ``jobs`` processes at a time; the results in the tasks' order.

    The tasks are cut into ``jobs`` runs of neighbours: the last run is computed here, each other
    one in a forked child (:class:`ForkedCall`, started first), whose ``tick()`` calls reach
    ``tick`` here when its result is read. In one job, or where processes are not forked, all
    are computed here one after the other: the results never depend on it. A child's error is
    raised here, after every child is stopped.
    """
    n = min(jobs, len(tasks))
    if n <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [task(tick) for task in tasks]
    cut = [round(i * len(tasks) / n) for i in range(n + 1)]
    runs = [list(tasks[a:b]) for a, b in zip(cut[:-1], cut[1:], strict=True)]

    def compute(run: list[Task]) -> Compute:
        return lambda emit: [task(lambda: emit(None)) for task in run]

    on_item = None if tick is None else (lambda _: tick())
    children: list[ForkedCall] = []
    try:
        for i, run in enumerate(runs[:-1]):
            children.append(ForkedCall(compute(run), f"{what} ({i + 1} of {n})", on_item))
        here = [task(tick) for task in runs[-1]]
        return [value for child in children for value in child.result()] + here
    finally:
        for child in children:
            child.close()
