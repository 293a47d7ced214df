"""The keypoint start in a process of its own, while this one segments the images (stage 2 ‖ 3).

The keypoint fit is a chain of small per-frame fits and one trial adjustment: interpreter work
that keeps one core busy for about a second per 100 frames, during which the segmentation waited
for its boxes. The segmentation box of a frame needs only where the subject is in that frame,
which the chain knows as soon as it has fitted the frame
(:func:`~gaitfit.pipeline.frame_observations.tracking_boxes`). So with more than one job the fit
runs in a forked child that sends every frame's boxes as it fits them and then the whole
:class:`~gaitfit.pipeline.start_values.StartValues`; the segmentation threads here take each
frame's boxes as they come. In one job (or where processes are not forked) the same start is
computed first, with the same boxes: the results never depend on it.

The child's log records are sent along and emitted here; an error in it (a bad keypoint file, no
frame fitted) is raised here as the same error; a child that dies is reported with its exit code.
"""

from __future__ import annotations

import logging
import multiprocessing
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any, Protocol

__all__ = ["PendingStart", "ReadyStart", "StartProcess"]

#: One frame's segmentation boxes, one per camera (x0, y0, x1, y1) px or None (the whole image).
Boxes = list[tuple[int, int, int, int] | None]
OnBoxes = Callable[[int, Boxes], None]


class PendingStart(Protocol):
    """The start values of an analysis, with every frame's segmentation boxes before them."""

    tracked: bool
    """Whether ``boxes`` gives the frames' boxes as the start tracked the subject."""

    def boxes(self, f: int) -> Boxes | None:
        """Frame ``f``'s boxes, one per camera; None where the start gives none for it."""
        ...

    def result(self) -> Any:
        """The :class:`~gaitfit.pipeline.start_values.StartValues`."""
        ...

    def close(self) -> None:
        """Stop whatever still works on it."""
        ...


class ReadyStart:
    """Start values computed already, with the boxes they tracked (or None: not a tracking start)."""

    def __init__(self, start: Any, boxes: dict[int, Boxes] | None) -> None:
        self._start, self._boxes = start, boxes
        self.tracked = boxes is not None

    def boxes(self, f: int) -> Boxes | None:
        """Frame ``f``'s boxes; None where the start has none for it."""
        return None if self._boxes is None else self._boxes.get(f)

    def result(self) -> Any:
        """The start values."""
        return self._start

    def close(self) -> None:
        """Nothing runs."""


class _ForwardLogs(logging.Handler):
    """In the child: every log record sent to the parent, its message formatted."""

    def __init__(self, conn: Connection) -> None:
        super().__init__()
        self.conn = conn

    def emit(self, record: logging.LogRecord) -> None:
        record.msg, record.args, record.exc_info, record.exc_text = record.getMessage(), None, None, None
        self.conn.send(("log", record))


def _child(conn: Connection, compute: Callable[[OnBoxes], Any]) -> None:
    """The child's work: the start values, every frame's boxes sent as they are known."""
    root = logging.getLogger()
    for h in list(root.handlers):  # the parent's handlers write to its console
        root.removeHandler(h)
    root.addHandler(_ForwardLogs(conn))
    try:
        start = compute(lambda f, b: conn.send(("boxes", f, b)))
    except BaseException as exc:  # noqa: BLE001 — every error goes to the parent, which raises it
        try:
            conn.send(("error", exc))
        except Exception:  # noqa: BLE001 — an error that does not pickle
            conn.send(("error", RuntimeError(f"the keypoint start failed: {exc!r}")))
    else:
        conn.send(("done", start))
    finally:
        conn.close()


class StartProcess:
    """``compute(on_boxes)`` in a forked child; its boxes and result read here as they come.

    ``boxes`` may be called from several threads (the segmentation's cameras).
    """

    tracked = True

    def __init__(self, compute: Callable[[OnBoxes], Any]) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child_end = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(child_end, compute), name="gaitfit-start", daemon=True)
        self._proc.start()
        child_end.close()
        self._lock = threading.Lock()
        self._boxes: dict[int, Boxes] = {}
        self._done: Any = None
        self._error: BaseException | None = None

    def _receive(self) -> None:
        """One message from the child (called with the lock held)."""
        try:
            msg = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(5)
            self._error = RuntimeError(
                f"the keypoint start's process ended without a result (exit code {self._proc.exitcode})"
            )
            return
        if msg[0] == "boxes":
            self._boxes[msg[1]] = msg[2]
        elif msg[0] == "log":
            record = msg[1]
            logging.getLogger(record.name).handle(record)
        elif msg[0] == "error":
            self._error = msg[1]
        else:
            self._done = msg[1]

    def _wait(self, until: Callable[[], bool]) -> None:
        with self._lock:
            while not until() and self._done is None and self._error is None:
                self._receive()
            if self._error is not None:
                raise self._error

    def boxes(self, f: int) -> Boxes | None:
        """Frame ``f``'s boxes, waiting for them; None where the child finished without them.

        Raises the child's error (or RuntimeError where it died) once it has come.
        """
        self._wait(lambda: f in self._boxes)
        return self._boxes.get(f)

    def result(self) -> Any:
        """The child's result, waiting for it; raises its error (RuntimeError where it died)."""
        self._wait(lambda: False)
        self._proc.join()
        return self._done

    def close(self) -> None:
        """The child stopped (where it still runs) and joined."""
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join()
        self._conn.close()
