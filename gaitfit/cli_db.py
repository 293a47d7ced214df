"""``gaitfit db add|list|show|compare``: the results archive on the command line.

Thin like :mod:`gaitfit.cli`: it parses, calls :class:`gaitfit.store.Archive`, prints. Tables go to
stdout (rich; ``--json`` for scripts), errors are gaitfit errors that ``gaitfit.cli.main`` prints as
one line with exit code 2.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

__all__ = ["db_app"]

db_app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="The results archive: add finished analyses, list, filter and sort them, show and compare trials.",
)

DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Archive: a SQLAlchemy URL (sqlite:///lab.sqlite, postgresql://user@host/db) or a SQLite "
        "file path. Default $GAITFIT_DB, else ~/.local/share/gaitfit/archive.sqlite (Linux).",
        show_default=False,
    ),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")]


def _console() -> Console:
    from rich.console import Console

    # No markup: trial names, subjects and tags are printed as they are ("walk[1]" stays "walk[1]").
    return Console(highlight=False, markup=False, soft_wrap=False)


def _decimals() -> dict[str, int]:
    from gaitfit.store import PARAMETERS

    return {p.name: p.decimals for p in PARAMETERS}


def _fmt(value: float | int | None, decimals: int = 2, signed: bool = False) -> str:
    if value is None:
        return "–"
    if isinstance(value, int) and not signed:
        return str(value)
    return f"{value:+.{decimals}f}" if signed else f"{value:.{decimals}f}"


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def _safe(value: Any) -> Any:  # noqa: ANN401 - any archived value
    """Strings with their control characters written out (ESC as the four characters backslash-x1b).

    An archived subject or session name cannot steer the terminal that lists it.
    """
    if isinstance(value, str):
        return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", value)
    if isinstance(value, dict):
        return {k: _safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_safe(v) for v in value)
    return value


def _print_json(data: Any) -> None:
    typer.echo(json.dumps(data, indent=2, ensure_ascii=False))


@db_app.command("add")
def add(
    results: Annotated[Path, typer.Argument(help="A finished results folder (gaitfit analyze).")],
    subject: Annotated[str | None, typer.Option(help="Subject id.")] = None,
    session: Annotated[str | None, typer.Option(help="Session id.")] = None,
    tag: Annotated[list[str] | None, typer.Option("--tag", help="A tag; repeat for several.")] = None,
    db: DbOption = None,
) -> None:
    """Add a finished results folder to the archive; the same analysis twice is refused.

    Example: gaitfit db add results-walk01 --subject S01 --session pre --tag baseline --tag barefoot
    """
    from gaitfit.store import Archive

    with Archive(db) as archive:
        trial_id = archive.add(results, subject=subject, session=session, tags=tag or ())
        trial = archive.show(trial_id)
    typer.echo(f"added trial {trial_id} ({trial['trial_name']}) to {archive.location}")


_LIST_COLUMNS = (
    ("cadence_steps_per_min", "cadence\nsteps/min"),
    ("speed_m_s", "speed\nm/s"),
    ("stride_length_m", "stride\nm"),
)


@db_app.command("list")
def list_(
    subject: Annotated[str | None, typer.Option(help="Only this subject.")] = None,
    session: Annotated[str | None, typer.Option(help="Only this session.")] = None,
    tag: Annotated[
        list[str] | None, typer.Option("--tag", help="Only trials with this tag; repeat: all of them.")
    ] = None,
    where: Annotated[
        list[str] | None,
        typer.Option(
            "--where", help="Condition PARAMETER OP NUMBER, e.g. 'speed_m_s>=1.2'; repeat: all of them."
        ),
    ] = None,
    sort: Annotated[
        str, typer.Option(help="Sort by a parameter (e.g. cadence_steps_per_min), id, added_at, subject …")
    ] = "id",
    desc: Annotated[bool, typer.Option("--desc", help="Largest first.")] = False,
    limit: Annotated[int | None, typer.Option(help="At most N trials.", min=1)] = None,
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """List archived trials, filtered and sorted.

    Example: gaitfit db list --subject S01 --tag baseline --where 'cadence_steps_per_min>100'
    --sort cadence_steps_per_min --desc --limit 10
    """
    from gaitfit.store import PARAMETER_NAMES, Archive

    with Archive(db, create=False) as archive:
        rows = archive.list(
            subject=subject,
            session=session,
            tags=tag or (),
            where=where or (),
            sort_by=sort,
            descending=desc,
            limit=limit,
        )
    if as_json:
        _print_json(rows)
        return
    if not rows:
        typer.echo(f"no trials in {archive.location} match", err=True)
        return
    rows = _safe(rows)
    columns = list(_LIST_COLUMNS)
    if sort in PARAMETER_NAMES and sort not in dict(columns):
        columns.append((sort, sort))
    console = _console()
    optional = ["session", "tags", "subject"]  # dropped in this order when the terminal is too narrow
    dropped: list[str] = []
    while True:
        table, min_width = _list_table(rows, columns, dropped)
        if min_width <= console.width or not optional:
            break
        dropped.append(optional.pop(0))
    console.print(table)
    if dropped:
        typer.echo(f"(narrow terminal: {', '.join(dropped)} not shown; --json shows everything)", err=True)


def _list_table(
    rows: list[dict[str, Any]], columns: list[tuple[str, str]], dropped: list[str]
) -> tuple[Table, int]:
    """The table of ``db list`` and the narrowest width it fits in without breaking a word or number."""
    from rich import box
    from rich.table import Table

    decimals = _decimals()
    cells: dict[str, list[str]] = {
        "id": [str(r["id"]) for r in rows],
        "trial": [r["trial_name"] for r in rows],
        **{k: [r[k] or "–" for r in rows] for k in ("subject", "session") if k not in dropped},
        **{label: [_fmt(r[name], decimals[name]) for r in rows] for name, label in columns},
    }
    if "tags" not in dropped:
        cells["tags"] = [", ".join(r["tags"]) or "–" for r in rows]
    numeric = {"id", *(label for _, label in columns)}
    table = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False)
    total = 3 * (len(cells) - 1)  # between two columns: padding, divider, padding
    for header, values in cells.items():
        words = [w for text in (header, *values) for w in text.replace("\n", " ").split()]
        width = max(len(w) for w in words)
        if header == "trial":  # the name is what people look for: keep it whole (up to 24 characters)
            width = min(24, max(len(v) for v in values))
        total += width
        table.add_column(
            header, justify="right" if header in numeric else "left", overflow="fold", min_width=width
        )
    for i in range(len(rows)):
        table.add_row(*(values[i] for values in cells.values()))
    return table, total


@db_app.command("show")
def show(
    trial_id: Annotated[int, typer.Argument(help="Trial id (see gaitfit db list).")],
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Show one archived trial: labels, origin and every parameter (--json: the full documents).

    Example: gaitfit db show 3
    """
    from rich import box
    from rich.table import Table

    from gaitfit.store import PARAMETERS, Archive

    with Archive(db, create=False) as archive:
        trial = archive.show(trial_id)
    if as_json:
        _print_json(trial)
        return
    trial = _safe(trial)
    console = _console()
    meta = Table(box=None, show_header=False, pad_edge=False)
    meta.add_column(style="bold")
    meta.add_column(overflow="fold")
    for label, value in (
        ("trial", f"{trial['id']}: {trial['trial_name']}"),
        ("subject", trial["subject"] or "–"),
        ("session", trial["session"] or "–"),
        ("tags", ", ".join(trial["tags"]) or "–"),
        ("added", trial["added_at"]),
        ("results", trial["results_path"]),
        ("software", f"gaitfit {trial['software_version'] or '?'}"),
        ("content hash", trial["content_hash"]),
    ):
        meta.add_row(label, value)
    console.print(meta)
    params = Table(box=box.SIMPLE_HEAD, pad_edge=False)
    params.add_column("parameter")
    params.add_column("value", justify="right")
    params.add_column("unit")
    for p in PARAMETERS:
        params.add_row(p.name, _fmt(trial[p.name], p.decimals), p.unit)
    console.print(params)
    scores = trial.get("scores") or {}
    gvs = scores.get("gvs_deg") if isinstance(scores, dict) else None
    if isinstance(gvs, dict) and gvs:
        table = Table(
            box=box.SIMPLE_HEAD,
            pad_edge=False,
            title=f"GVS (deg), speed class {scores.get('speed_class', '–')}",
        )
        table.add_column("dof")
        table.add_column("GVS (deg)", justify="right")
        for dof, value in gvs.items():
            table.add_row(str(dof), _fmt(value if isinstance(value, int | float) else None, 2))
        console.print(table)


@db_app.command("compare")
def compare(
    a: Annotated[int, typer.Argument(help="Id of the first trial (the reference).")],
    b: Annotated[int, typer.Argument(help="Id of the second trial.")],
    as_json: JsonOption = False,
    db: DbOption = None,
) -> None:
    """Compare two archived trials parameter by parameter: values, B − A and (B − A)/|A| in %.

    Example: gaitfit db compare 3 7
    """
    from rich import box
    from rich.table import Table

    from gaitfit.store import Archive

    with Archive(db, create=False) as archive:
        comparison = archive.compare(a, b)
    if as_json:
        _print_json(comparison.as_dict())
        return
    decimals = _decimals()
    table = Table(
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        title=_safe(
            f"A = trial {a} ({comparison.a['trial_name']}), B = trial {b} ({comparison.b['trial_name']})"
        ),
    )
    table.add_column("parameter")
    table.add_column("unit")
    for label in ("A", "B", "B − A", "%"):
        table.add_column(label, justify="right")
    for r in comparison.rows:
        d = decimals.get(r.parameter, 2)
        table.add_row(
            r.parameter,
            r.unit,
            _fmt(r.a, d),
            _fmt(r.b, d),
            _fmt(r.difference, d, signed=True),
            _fmt(r.difference_pct, 1, signed=True),
        )
    _console().print(table)
