"""The command line's progress bars (rich, on stderr), shared by the typer commands."""

from __future__ import annotations

__all__ = ["progress_bar"]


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
