"""The command line's progress bars (rich, on stderr), shared by the typer commands."""

from __future__ import annotations

from types import TracebackType

__all__ = ["batch_progress", "progress_bar"]


def progress_bar(total_label: str):  # noqa: ANN201 - rich types imported lazily
    """A transient rich progress bar on stderr: label, bar, done/total and time left.

    ``total_label`` may use ``{task.description}`` (one bar per task, e.g. per camera).
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn(total_label),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    )


class _BatchBar:
    """``progress(done, failed, running, total)`` of :func:`gaitfit.pipeline.batch.run_batch` as a bar."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("trials {task.fields[state]}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self.task = self.bar.add_task("batch", total=None, state="")

    def __call__(self, done: int, failed: int, running: int, total: int) -> None:
        state = f"done {done} · failed {failed} · running {running}"
        self.bar.update(self.task, completed=done + failed, total=total, state=state)

    def __enter__(self) -> _BatchBar:
        self.bar.__enter__()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.bar.__exit__(kind, exc, tb)


def batch_progress() -> _BatchBar:
    """The batch's bar on stderr: trials done, failed, running, and the time left."""
    return _BatchBar()
