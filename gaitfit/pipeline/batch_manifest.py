"""What ``gaitfit batch`` analyses: a folder of trial folders or a CSV manifest (docs/batch.md).

Everything is checked here, before any task is submitted: a bad input raises :class:`InputError`
naming the file, the line and the problem (exit code 2).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from gaitfit.errors import InputError

__all__ = ["MANIFEST_COLUMNS", "BatchEntry", "read_batch_input"]

#: The columns a manifest may have; ``trial`` is required.
MANIFEST_COLUMNS = ("trial", "out", "subject", "session", "tags")


@dataclass(frozen=True)
class BatchEntry:
    """One trial of a batch: its folder, its results folder and the archive's labels for it."""

    name: str
    trial: Path
    out: Path
    subject: str | None = None
    session: str | None = None
    tags: tuple[str, ...] = ()


def _is_trial(folder: Path) -> bool:
    return (folder / "trial.toml").is_file()


def _from_folder(folder: Path, out_dir: Path) -> list[BatchEntry]:
    subs = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    trials = [p for p in subs if _is_trial(p) and p.resolve() != out_dir.resolve()]
    if not trials:
        raise InputError(f"{folder}: no trial folders in it (sub-folders with a trial.toml)")
    return [BatchEntry(p.name, p, out_dir / p.name) for p in trials]


def _cell(row: dict[str, str | None], column: str) -> str | None:
    value = (row.get(column) or "").strip()
    return value or None


def _name(out: Path, out_dir: Path) -> str:
    """The trial's name in the batch's tables: its results folder, relative to the batch's."""
    try:
        return out.relative_to(out_dir).as_posix()
    except ValueError:
        return str(out)


def _from_manifest(path: Path, out_dir: Path) -> list[BatchEntry]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc})") from None
    reader = csv.DictReader(text.splitlines())
    columns = [c.strip() for c in reader.fieldnames or []]
    if not columns:
        raise InputError(f"{path}: empty manifest (expected a header with a 'trial' column)")
    unknown = [c for c in columns if c not in MANIFEST_COLUMNS]
    if unknown:
        raise InputError(f"{path}: unknown column {unknown[0]!r} (expected {', '.join(MANIFEST_COLUMNS)})")
    if "trial" not in columns:
        raise InputError(f"{path}: no 'trial' column (the columns are {', '.join(columns)})")
    reader.fieldnames = columns
    entries = []
    for row in reader:
        line = reader.line_num  # the file's line (the reader skips blank ones; a cell may span lines)
        if None in row:  # more cells than columns
            raise InputError(f"{path}, line {line}: more values than the header has columns")
        given = _cell(row, "trial")
        if given is None:
            raise InputError(f"{path}, line {line}: no trial folder in the 'trial' column")
        trial = (path.parent / given) if not Path(given).is_absolute() else Path(given)
        if not trial.is_dir():
            raise InputError(f"{path}, line {line}: trial folder {trial} not found")
        if not _is_trial(trial):
            raise InputError(f"{path}, line {line}: {trial} is not a trial folder (no trial.toml)")
        given_out = _cell(row, "out")
        out = out_dir / given_out if given_out is not None else out_dir / trial.name
        tags = tuple(t.strip() for t in (_cell(row, "tags") or "").split(";") if t.strip())
        entries.append(
            BatchEntry(
                name=_name(out, out_dir),
                trial=trial,
                out=out,
                subject=_cell(row, "subject"),
                session=_cell(row, "session"),
                tags=tags,
            )
        )
    if not entries:
        raise InputError(f"{path}: no trials in the manifest")
    return entries


def read_batch_input(source: str | Path, out_dir: str | Path) -> list[BatchEntry]:
    """The trials of ``source`` (a folder of trial folders or a ``.csv`` manifest), results in ``out_dir``.

    Raises
    ------
    InputError
        The input does not exist, has no trials, an unknown or missing column, a trial folder that
        does not exist or is not one, or two trials with the same results folder.
    """
    # absolute: a worker of a cluster elsewhere resolves them the same (not in its own working folder)
    source, out_dir = Path(source).absolute(), Path(out_dir).absolute()
    if source.is_dir():
        entries = _from_folder(source, out_dir)
    elif source.is_file():
        if source.suffix.lower() != ".csv":
            raise InputError(f"{source}: expected a folder of trial folders or a .csv manifest")
        entries = _from_manifest(source, out_dir)
    else:
        raise InputError(f"{source}: not found")
    seen: dict[Path, BatchEntry] = {}
    for e in entries:
        key = e.out.resolve()
        if key in seen:
            raise InputError(
                f"{source}: trials {seen[key].trial} and {e.trial} would both write {e.out} "
                "(give them different 'out' folders in a manifest)"
            )
        seen[key] = e
    return entries
