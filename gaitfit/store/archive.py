"""The results archive: finished analyses in a database, to filter, sort, show and compare.

A SQLite file by default (``<user data dir>/gaitfit/archive.sqlite``, or the environment variable
``GAITFIT_DB``); any SQLAlchemy URL works (``postgresql://user@host/gaitlab`` with the driver
installed). The tables are in :mod:`gaitfit.store.schema`, the archived parameters in
:mod:`gaitfit.store.params`.

Examples
--------
>>> from gaitfit.store import Archive
>>> with Archive("sqlite:///lab.sqlite") as archive:  # doctest: +SKIP
...     trial_id = archive.add("results-walk01", subject="S01", tags=["baseline"])
...     fastest = archive.list(sort_by="cadence_steps_per_min", descending=True, limit=3)
...     table = archive.compare(1, trial_id)
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, case, create_engine, insert, inspect, select, update
from sqlalchemy import exc as sa_exc
from sqlalchemy.engine import URL, make_url
from sqlalchemy.orm import Session, sessionmaker

from gaitfit.errors import GaitfitError, InputError
from gaitfit.store.errors import ArchiveDatabaseError, ArchiveError, DuplicateTrialError, TrialNotFoundError
from gaitfit.store.folder import read_results_folder
from gaitfit.store.params import PARAMETER_NAMES, PARAMETERS, parse_where
from gaitfit.store.schema import MIGRATIONS, SCHEMA_VERSION, Base, SchemaVersion, Trial, TrialTag

__all__ = [
    "SORT_KEYS",
    "Archive",
    "Comparison",
    "ComparisonRow",
    "default_archive_path",
    "default_url",
]

log = logging.getLogger(__name__)

#: Keys ``list`` can sort by: the trial's id, time added, labels and every archived parameter.
SORT_KEYS: tuple[str, ...] = ("id", "added_at", "subject", "session", "trial_name", *PARAMETER_NAMES)

_UNITS = {p.name: p.unit for p in PARAMETERS}


def _user_data_dir() -> Path:
    """The platform's folder for per-user application data (as platformdirs' user_data_dir)."""
    home = Path.home()
    if sys.platform == "win32":
        return Path(os.environ.get("LOCALAPPDATA") or home / "AppData" / "Local")
    if sys.platform == "darwin":
        return home / "Library" / "Application Support"
    xdg = os.environ.get("XDG_DATA_HOME", "")
    return Path(xdg) if xdg and Path(xdg).is_absolute() else home / ".local" / "share"


def default_archive_path() -> Path:
    """``<user data dir>/gaitfit/archive.sqlite`` (``~/.local/share/gaitfit/…`` on Linux)."""
    return _user_data_dir() / "gaitfit" / "archive.sqlite"


def default_url() -> str:
    """The archive used without ``--db``: ``$GAITFIT_DB`` if set, else the default SQLite file."""
    return os.environ.get("GAITFIT_DB") or f"sqlite:///{default_archive_path()}"


def _parse_url(url: str | os.PathLike[str]) -> URL:
    """A SQLAlchemy URL; a plain file path (no ``://``) means a SQLite file."""
    text = os.fspath(url)
    if "://" not in text:
        return URL.create("sqlite", database=str(Path(text).expanduser()))
    try:
        return make_url(text)
    except (sa_exc.ArgumentError, ValueError) as exc:
        raise ArchiveError(f"--db {text!r}: not a database URL ({exc})") from None


def _sqlite_file(url: URL) -> Path | None:
    if url.get_backend_name() != "sqlite" or url.database in (None, "", ":memory:"):
        return None
    if url.database.startswith("file:"):  # URI filenames: leave them to SQLite
        return None
    return Path(url.database)


def _one_line(exc: BaseException) -> str:
    text = str(getattr(exc, "orig", None) or exc)
    return "; ".join(line.strip() for line in text.splitlines() if line.strip()) or type(exc).__name__


def _utc_iso(value: datetime) -> str:
    return value.replace(tzinfo=UTC).isoformat(timespec="seconds")


def _clean_label(value: str | None, what: str) -> str | None:
    if value is None:
        return None
    text = str(value).strip()
    if not text:
        raise InputError(f"--{what}: must not be empty")
    if len(text) > 128:
        raise InputError(f"--{what}: at most 128 characters, got {len(text)}")
    return text


def _clean_tags(tags: str | Iterable[str]) -> list[str]:
    if isinstance(tags, str):
        tags = (tags,)
    out: list[str] = []
    for tag in tags:
        text = _clean_label(tag, "tag")
        if text is not None and text not in out:
            out.append(text)
    return out


@dataclass(frozen=True)
class ComparisonRow:
    """One parameter of two trials: values, difference ``b − a`` and the difference in % of ``a``.

    ``difference`` is None when either value is missing; ``difference_pct`` also when ``a`` is 0.
    """

    parameter: str
    unit: str
    a: float | None
    b: float | None
    difference: float | None
    difference_pct: float | None


@dataclass(frozen=True)
class Comparison:
    """Two trials side by side: their summaries (as from ``list``) and one row per parameter."""

    a: dict[str, Any]
    b: dict[str, Any]
    rows: tuple[ComparisonRow, ...]

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (for JSON)."""
        return {"a": self.a, "b": self.b, "rows": [asdict(r) for r in self.rows]}

    def row(self, parameter: str) -> ComparisonRow:
        """The row of one parameter; KeyError if there is none."""
        for r in self.rows:
            if r.parameter == parameter:
                return r
        raise KeyError(parameter)


def _compare_values(name: str, unit: str, a: float | None, b: float | None) -> ComparisonRow:
    if a is None or b is None:
        return ComparisonRow(name, unit, a, b, None, None)
    diff = b - a
    pct = None if a == 0 else 100.0 * diff / abs(a)
    return ComparisonRow(name, unit, a, b, diff, pct)


def _gvs(trial: dict[str, Any]) -> dict[str, float]:
    scores = trial.get("scores") or {}
    gvs = scores.get("gvs_deg") if isinstance(scores, dict) else None
    if not isinstance(gvs, dict):
        return {}
    return {
        str(k): float(v)
        for k, v in gvs.items()
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    }


class Archive:
    """A results archive in a database; use as a context manager or call :meth:`close`.

    Parameters
    ----------
    url : str or os.PathLike, optional
        SQLAlchemy URL (``sqlite:///path/archive.sqlite``, ``postgresql://user@host/db``) or a
        plain file path of a SQLite file. Default :func:`default_url`.
    create : bool, optional
        Create the archive (file and tables) if it does not exist yet. With False a missing
        SQLite file or an empty database is an error — for commands that only read.

    Raises
    ------
    ArchiveError
        If the URL is malformed, the SQLite file's folder does not exist, or (``create=False``)
        there is no archive yet.
    ArchiveDatabaseError
        If the database cannot be reached or read (corrupt file, refused connection, missing
        driver), its schema is newer than this gaitfit knows, or it is not a gaitfit archive.
    """

    def __init__(self, url: str | os.PathLike[str] | None = None, *, create: bool = True) -> None:
        is_default = url is None and not os.environ.get("GAITFIT_DB")
        self.url = _parse_url(default_url() if url is None else url)
        self.file = _sqlite_file(self.url)
        #: How messages name the database: the SQLite file, else the URL without its password.
        self.location = str(self.file) if self.file else self.url.render_as_string(hide_password=True)
        self._was_empty_file = self.file is not None and self.file.is_file() and self.file.stat().st_size == 0
        if self.file is not None:
            self._check_file(self.file, create, is_default)
        try:
            self._engine: Engine = create_engine(self.url)
        except sa_exc.NoSuchModuleError:
            raise ArchiveError(
                f"--db {self.location}: unknown database type {self.url.drivername!r}"
            ) from None
        except ImportError as exc:
            hint = (
                " (for PostgreSQL: pip install 'psycopg[binary]')"
                if self.url.get_backend_name() == "postgresql"
                else ""
            )
            raise ArchiveDatabaseError(
                f"{self.location}: database driver not installed ({_one_line(exc)}){hint}"
            ) from None
        except sa_exc.ArgumentError as exc:
            raise ArchiveError(f"--db {self.location}: {_one_line(exc)}") from None
        self._sessions = sessionmaker(self._engine, expire_on_commit=False)
        try:
            with self._db_errors("opening the archive"):
                self._open_schema(create)
        except BaseException:
            self._engine.dispose()
            raise

    # -- opening ---------------------------------------------------------------------------------

    @staticmethod
    def _check_file(path: Path, create: bool, is_default: bool) -> None:
        if path.is_dir():
            raise ArchiveError(f"{path}: is a folder, not an archive file")
        if path.exists():
            return
        if not create:
            raise ArchiveError(f"{path}: no archive there yet; `gaitfit db add RESULTS` creates it")
        if not path.parent.is_dir():
            if not is_default:
                raise ArchiveError(f"{path}: folder {path.parent} does not exist")
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ArchiveError(f"{path.parent}: cannot create folder ({exc.strerror or exc})") from None

    def _open_schema(self, create: bool) -> None:
        with self._engine.begin() as conn:
            tables = set(inspect(conn).get_table_names())
            if "schema_version" not in tables:
                if "trials" in tables or "trial_tags" in tables:
                    raise ArchiveDatabaseError(
                        f"{self.location}: has a trials table but no schema_version: not a gaitfit archive"
                    )
                if tables:  # another program's database: gaitfit's tables do not go in there
                    shown = ", ".join(sorted(tables)[:3]) + (" …" if len(tables) > 3 else "")
                    raise ArchiveDatabaseError(
                        f"{self.location}: not a gaitfit archive (it holds the tables {shown}); "
                        "give --db a file or database of its own"
                    )
                if not create:
                    raise ArchiveError(
                        f"{self.location}: no gaitfit archive there yet; `gaitfit db add RESULTS` creates it"
                    )
                Base.metadata.create_all(conn)
                conn.execute(insert(SchemaVersion).values(version=SCHEMA_VERSION))
                if self._was_empty_file:
                    log.info("%s was an empty file; it is now a gaitfit results archive", self.location)
                log.info("created the results archive %s (schema version %d)", self.location, SCHEMA_VERSION)
                return
            versions = list(conn.execute(select(SchemaVersion.version)).scalars())
            if len(versions) != 1:
                raise ArchiveDatabaseError(
                    f"{self.location}: schema_version has {len(versions)} rows, not 1: damaged archive"
                )
            version = versions[0]
            if version > SCHEMA_VERSION:
                raise ArchiveDatabaseError(
                    f"{self.location}: archive schema version {version} is newer than this gaitfit "
                    f"knows ({SCHEMA_VERSION}); upgrade gaitfit"
                )
            while version < SCHEMA_VERSION:
                if version not in MIGRATIONS:
                    raise ArchiveDatabaseError(
                        f"{self.location}: archive schema version {version} is older than this gaitfit "
                        f"can migrate (it knows {SCHEMA_VERSION})"
                    )
                MIGRATIONS[version](conn)
                version += 1
                conn.execute(update(SchemaVersion).values(version=version))
                log.info("migrated the results archive %s to schema version %d", self.location, version)
            self._check_columns(conn)

    def _check_columns(self, conn: Any) -> None:
        inspector = inspect(conn)
        tables = set(inspector.get_table_names())
        for table in Base.metadata.sorted_tables:
            if table.name not in tables:
                raise ArchiveDatabaseError(f"{self.location}: table {table.name} is missing: damaged archive")
            have = {c["name"] for c in inspector.get_columns(table.name)}
            missing = [c.name for c in table.columns if c.name not in have]
            if missing:
                raise ArchiveDatabaseError(
                    f"{self.location}: table {table.name} lacks column {missing[0]}: damaged archive"
                )

    @contextlib.contextmanager
    def _db_errors(self, action: str) -> Iterator[None]:
        """Turn database errors (corrupt file, lost connection, …) into one-line ArchiveDatabaseErrors."""
        try:
            yield
        except GaitfitError:
            raise
        except sa_exc.SQLAlchemyError as exc:
            raise ArchiveDatabaseError(
                f"{self.location}: database error while {action}: {_one_line(exc)}"
            ) from None

    def close(self) -> None:
        """Release the database connections."""
        self._engine.dispose()

    def __enter__(self) -> Archive:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Archive({self.location!r})"

    # -- operations ------------------------------------------------------------------------------

    def add(
        self,
        results_dir: str | os.PathLike[str],
        subject: str | None = None,
        session: str | None = None,
        tags: str | Iterable[str] = (),
    ) -> int:
        """Archive a finished results folder.

        Parameters
        ----------
        results_dir : str or os.PathLike
            Results folder with ``angles.csv``, ``joints.csv``, ``fit.json`` and
            ``spatiotemporal.json`` (``scores.json`` optional), DESIGN §5.
        subject, session : str, optional
            Labels to filter by later.
        tags : iterable of str, optional
            Free-text tags (duplicates dropped).

        Returns
        -------
        int
            The new trial's id.

        Raises
        ------
        InputError
            If the folder lacks a required file (named in the message) or holds malformed ones.
        DuplicateTrialError
            If the same analysis (same content hash, from this or a copied folder) is already
            archived; the message and ``existing_id`` give its id.
        ArchiveDatabaseError
            If the database cannot be written.
        """
        subject = _clean_label(subject, "subject")
        session = _clean_label(session, "session")
        tag_list = _clean_tags(tags)
        folder = read_results_folder(results_dir)
        with self._db_errors("adding a trial"), self._sessions() as db:
            self._refuse_duplicate(db, folder.content_hash, folder.path)
            same_path = list(db.scalars(select(Trial.id).where(Trial.results_path == str(folder.path))))
            trial = Trial(
                subject=subject,
                session=session,
                added_at=datetime.now(UTC).replace(tzinfo=None),
                results_path=str(folder.path),
                trial_name=folder.trial_name,
                software_version=folder.software_version,
                content_hash=folder.content_hash,
                spatiotemporal=folder.spatiotemporal,
                scores=folder.scores,
                fit=folder.fit,
                tags=[TrialTag(tag=t) for t in tag_list],
                **folder.parameters,
            )
            db.add(trial)
            try:
                db.commit()
            except sa_exc.IntegrityError:  # another process added the same analysis just now
                db.rollback()
                self._refuse_duplicate(db, folder.content_hash, folder.path)
                raise
            if same_path:
                log.warning(
                    "%s was archived before with other contents (trial %s): a new analysis is a new trial",
                    folder.path,
                    ", ".join(map(str, same_path)),
                )
            return trial.id

    def _refuse_duplicate(self, db: Session, digest: str, path: Path) -> None:
        row = db.execute(
            select(Trial.id, Trial.added_at, Trial.results_path).where(Trial.content_hash == digest)
        ).first()
        if row is not None:
            raise DuplicateTrialError(
                f"{path}: this analysis is already in the archive as trial {row.id} "
                f"(added {_utc_iso(row.added_at)} from {row.results_path})",
                existing_id=row.id,
            )

    def list(
        self,
        subject: str | None = None,
        session: str | None = None,
        tags: str | Iterable[str] = (),
        where: Iterable[str | tuple[str, str, float]] = (),
        sort_by: str = "id",
        descending: bool = False,
        limit: int | None = None,
    ) -> list[dict[str, Any]]:
        """Archived trials, filtered and sorted in the database.

        Parameters
        ----------
        subject, session : str, optional
            Only trials with exactly this subject / session.
        tags : str or iterable of str, optional
            Only trials having all these tags.
        where : iterable, optional
            Conditions on parameters, all of which must hold: strings ``"<parameter> <op>
            <number>"`` (``op`` one of ``< <= > >= = == !=``, e.g. ``"cadence_steps_per_min>100"``)
            or tuples ``(parameter, op, number)``. A trial whose value is missing never matches.
        sort_by : str, optional
            One of :data:`SORT_KEYS`; trials without a value come last either way.
        descending : bool, optional
            Largest first.
        limit : int, optional
            At most this many trials.

        Returns
        -------
        list of dict
            Per trial: ``id``, ``subject``, ``session``, ``tags``, ``added_at`` (ISO 8601, UTC),
            ``trial_name``, ``results_path``, ``software_version``, ``content_hash`` and every
            parameter of :data:`gaitfit.store.params.PARAMETER_NAMES`.

        Raises
        ------
        InputError
            For an unknown sort key or parameter, a malformed condition or a limit below 1.
        """
        if sort_by not in SORT_KEYS:
            raise InputError(f"unknown sort parameter {sort_by!r}; known: {', '.join(SORT_KEYS)}")
        if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
            raise InputError(f"--limit: expected a whole number ≥ 1, got {limit!r}")
        conditions = [parse_where(w if isinstance(w, str) else " ".join(map(str, w))) for w in where]
        query = select(Trial)
        if subject is not None:
            query = query.where(Trial.subject == subject)
        if session is not None:
            query = query.where(Trial.session == session)
        for tag in _clean_tags(tags):
            query = query.where(Trial.id.in_(select(TrialTag.trial_id).where(TrialTag.tag == tag)))
        for name, op, value in conditions:
            column = getattr(Trial, name)
            query = query.where(_OPERATORS[op](column, value))
        column = getattr(Trial, sort_by)
        query = query.order_by(
            case((column.is_(None), 1), else_=0), column.desc() if descending else column.asc(), Trial.id
        )
        if limit is not None:
            query = query.limit(limit)
        with self._db_errors("listing trials"), self._sessions() as db:
            return [_summary(t) for t in db.scalars(query)]

    def show(self, trial_id: int) -> dict[str, Any]:
        """One trial with its documents.

        Returns
        -------
        dict
            The summary (as from :meth:`list`) plus the documents ``spatiotemporal``, ``scores``
            (None if the folder had none) and ``fit``.

        Raises
        ------
        TrialNotFoundError
            If there is no trial with this id.
        """
        with self._db_errors("reading a trial"), self._sessions() as db:
            trial = self._get(db, trial_id)
            return {
                **_summary(trial),
                "spatiotemporal": trial.spatiotemporal,
                "scores": trial.scores,
                "fit": trial.fit,
            }

    def compare(self, id_a: int, id_b: int) -> Comparison:
        """Two trials parameter by parameter, with ``b − a`` and ``(b − a) / |a|`` in %.

        The rows are every archived parameter (:data:`gaitfit.store.params.PARAMETERS`) and then
        the gait variable scores ``gvs_<dof>_deg`` of ``scores.json`` that either trial has.

        Raises
        ------
        TrialNotFoundError
            If either id is not in the archive.
        """
        a, b = self.show(id_a), self.show(id_b)
        rows = [_compare_values(p.name, p.unit, a[p.name], b[p.name]) for p in PARAMETERS]
        gvs_a, gvs_b = _gvs(a), _gvs(b)
        for dof in [*gvs_a, *(d for d in gvs_b if d not in gvs_a)]:
            rows.append(_compare_values(f"gvs_{dof}_deg", "deg", gvs_a.get(dof), gvs_b.get(dof)))
        strip = ("spatiotemporal", "scores", "fit")
        return Comparison(
            a={k: v for k, v in a.items() if k not in strip},
            b={k: v for k, v in b.items() if k not in strip},
            rows=tuple(rows),
        )

    def remove(self, trial_id: int) -> None:
        """Delete one trial (its tags with it).

        Raises
        ------
        TrialNotFoundError
            If there is no trial with this id.
        """
        with self._db_errors("removing a trial"), self._sessions() as db:
            db.delete(self._get(db, trial_id))
            db.commit()

    def __len__(self) -> int:
        with self._db_errors("counting trials"), self._sessions() as db:
            return len(db.scalars(select(Trial.id)).all())

    def _get(self, db: Session, trial_id: int) -> Trial:
        if isinstance(trial_id, bool) or not isinstance(trial_id, int):
            raise InputError(f"trial id: expected a whole number, got {trial_id!r}")
        trial = db.get(Trial, trial_id)
        if trial is None:
            raise TrialNotFoundError(f"{self.location}: no trial with id {trial_id}")
        return trial


_OPERATORS = {
    "<": lambda a, b: a < b,
    "<=": lambda a, b: a <= b,
    ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b,
    "==": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
}


def _summary(trial: Trial) -> dict[str, Any]:
    return {
        "id": trial.id,
        "subject": trial.subject,
        "session": trial.session,
        "tags": [t.tag for t in trial.tags],
        "added_at": _utc_iso(trial.added_at),
        "trial_name": trial.trial_name,
        "results_path": trial.results_path,
        "software_version": trial.software_version,
        "content_hash": trial.content_hash,
        **{name: getattr(trial, name) for name in PARAMETER_NAMES},
    }
