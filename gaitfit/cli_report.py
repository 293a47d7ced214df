"""``gaitfit report``: the HTML report of one results folder, or several overlaid.

Registered in :mod:`gaitfit.cli` with ``app.command("report")(report)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = ["report"]


def report(
    results: Annotated[
        list[Path], typer.Argument(help="One or more results folders (written by gaitfit analyze).")
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", help="HTML file; default RESULTS/report.html, required for several folders."),
    ] = None,
    force: Annotated[bool, typer.Option(help="Overwrite an existing report.")] = False,
) -> None:
    """Write a self-contained HTML report (plots, camera overlays, 3D animation); several trials are overlaid.

    Example: gaitfit report results-walk01   or   gaitfit report walk01 walk02 walk03 --out compare.html
    """
    from gaitfit.report import write_report

    path = write_report(results, out, force)
    size_mb = path.stat().st_size / 1e6
    typer.echo(f"report: {path.resolve()} ({size_mb:.1f} MB)")
