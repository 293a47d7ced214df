"""``gaitfit batch``: many trials on dask.distributed (docs/batch.md).

Thin like :mod:`gaitfit.cli`: it parses, checks the input and options (exit 2 before anything is
submitted), calls :func:`gaitfit.pipeline.batch.run_batch` with a progress bar, prints the table.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from gaitfit import cli_options as opt

if TYPE_CHECKING:
    from gaitfit.pipeline.batch import BatchResult

__all__ = ["batch"]


def batch(
    source: Annotated[
        Path, typer.Argument(metavar="INPUT", help="A folder of trial folders or a CSV manifest.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Results: DIR/<trial>/, batch.json, batch.csv.")],
    scheduler: Annotated[
        str | None,
        typer.Option(help="An existing dask scheduler (tcp://host:8786); default: a LocalCluster."),
    ] = None,
    workers: Annotated[
        int, typer.Option(help="Worker processes of the LocalCluster, one trial each (0 = one per core).")
    ] = 0,
    memory_limit: Annotated[
        str, typer.Option(help="Memory per LocalCluster worker (e.g. 4GiB; auto = the machine's / workers).")
    ] = "auto",
    db: Annotated[
        str | None, typer.Option("--db", help="Archive URL or SQLite file (default DIR/archive.sqlite).")
    ] = None,
    report: Annotated[bool, typer.Option(help="Write each trial's report.html.")] = False,
    motion_model: opt.MotionModel = "fourier",
    observations: opt.Observations = "contours",
    estimate_shape: opt.EstimateShape = True,
    floor_sd: opt.FloorSd = 0.003,
    harmonics: opt.Harmonics = None,
    timing: opt.Timing = "phase",
    phase_smoothness: opt.PhaseSmoothness = 0.05,
    symmetric: opt.Symmetric = False,
    period_multiple: opt.PeriodMultiple = 1,
    cyclic: opt.Cyclic = None,
    window_strides: opt.WindowStrides = 5,
    sequence_lengths: opt.SequenceLengths = None,
    force: Annotated[
        bool, typer.Option(help="Analyse again trials whose results are up to date or differ.")
    ] = False,
) -> None:
    """Analyse many trials, resumably, on a LocalCluster or an existing dask cluster; archive them.

    Example: gaitfit batch trials/ --out results/ --workers 2 --report
    """
    import logging

    import distributed  # noqa: F401 - imported first: its import sets its loggers' levels

    from gaitfit.errors import InputError

    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:  # the cluster's chatter only with -v
        logging.getLogger("distributed").setLevel(logging.WARNING)
    if workers < 0:
        raise InputError(f"--workers: expected 0 (one per core) or more, got {workers}")
    options = opt.analyze_options(
        harmonics=harmonics, timing=timing, phase_smoothness=phase_smoothness, symmetric=symmetric,
        period_multiple=period_multiple, cyclic=cyclic, window_strides=window_strides,
        sequence_lengths=sequence_lengths, floor_sd=floor_sd, motion_model=motion_model,
        observations=observations, estimate_shape=estimate_shape, jobs=1,
    )  # fmt: skip
    from gaitfit.cli_progress import batch_progress
    from gaitfit.pipeline.batch import plan_batch, run_batch
    from gaitfit.pipeline.batch_manifest import read_batch_input

    plans = plan_batch(read_batch_input(source, out), options, report=report, force=force)
    with batch_progress() as bar:
        result = run_batch(
            plans, out, scheduler=scheduler, workers=workers or None,
            memory_limit=None if memory_limit == "auto" else memory_limit, db=db, report=report,
            progress=bar,
        )  # fmt: skip
    _print_table(result)
    if result.exit_code:
        raise typer.Exit(result.exit_code)


def _fmt(value: float | None, decimals: int) -> str:
    return "–" if value is None else f"{value:.{decimals}f}"


def _print_table(result: BatchResult) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"gaitfit batch: {len(result.outcomes)} trials in {result.seconds:.1f} s")
    for name in ("trial", "status", "seconds", "cadence\nsteps/min", "GPS\n°", "error"):
        table.add_column(name, overflow="fold")
    for o in result.outcomes:
        table.add_row(
            o.name,
            o.status,
            _fmt(o.seconds, 1),
            _fmt(o.cadence_steps_per_min, 1),
            _fmt(o.gps_deg, 2),
            o.error or "",
        )
    Console(highlight=False, markup=False, soft_wrap=False, width=160).print(table)
    counts = result.counts
    if counts["done"] == counts["reported"] == counts["failed"] == 0:
        typer.echo(
            f"nothing to do: all {counts['skipped']} trials up to date (--force to analyse them again)"
        )
    else:
        n = counts["reported"]
        reported = f", {n} of them with their report written now" if n else ""
        typer.echo(
            f"{counts['done']} analysed, {counts['skipped'] + counts['reported']} up to date{reported}, "
            f"{counts['failed']} failed"
        )
    typer.echo(f"summary: {result.summary_json.resolve()} and {result.summary_csv.name}")
