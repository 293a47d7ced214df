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

The child's log records and errors reach this process as
:class:`~gaitfit.pipeline.forked.ForkedCall` forwards them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from gaitfit.pipeline.forked import ForkedCall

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


class StartProcess:
    """``compute(on_boxes)`` in a forked child, its boxes and result read here as they come.

    The child is a :class:`~gaitfit.pipeline.forked.ForkedCall`; ``boxes`` may be called from
    several threads (the segmentation's cameras).
    """

    tracked = True

    def __init__(self, compute: Callable[[OnBoxes], Any]) -> None:
        self._boxes: dict[int, Boxes] = {}
        self._call = ForkedCall(
            lambda emit: compute(lambda f, b: emit((f, b))), "the keypoint start", self._take
        )

    def _take(self, item: tuple[int, Boxes]) -> None:
        self._boxes[item[0]] = item[1]

    def boxes(self, f: int) -> Boxes | None:
        """Frame ``f``'s boxes, waiting for them; None where the child finished without them.

        Raises the child's error (or RuntimeError where it died) once it has come.
        """
        self._call.wait(lambda: f in self._boxes)
        return self._boxes.get(f)

    def result(self) -> Any:
        """The child's result, waiting for it; raises its error (RuntimeError where it died)."""
        return self._call.result()

    def close(self) -> None:
        """The child stopped (where it still runs) and joined."""
        self._call.close()
