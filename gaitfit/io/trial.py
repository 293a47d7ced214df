"""``trial.toml``: the one reader and the one writer of a trial folder's description (DESIGN §4).

``[trial]`` holds what the analysis uses — ``name``, ``fps`` (Hz), ``cameras`` (ids in order),
``frames``, ``subject_height_m`` — each optional in the file and checked here, once, with a
message naming the file and the key. Other tables are provenance written by the command that
made the trial (``[source]`` by ``gaitfit trial``; ``[synth]``, ``[detector]`` by ``gaitfit
synth``) and are kept as they are.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import tomli_w

from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text

__all__ = ["TRIAL_FILE", "Trial", "read_trial", "write_trial"]

#: The file's name inside a trial folder.
TRIAL_FILE = "trial.toml"
#: Body heights ``subject_height_m`` may have (m).
HEIGHT_RANGE_M = (0.5, 2.8)


@dataclass(frozen=True)
class Trial:
    """A trial folder's ``trial.toml``.

    Attributes
    ----------
    folder : pathlib.Path
        The trial folder.
    name : str
        ``[trial] name``; the folder's name when the file has none.
    fps : float or None
        Frame rate (Hz).
    cameras : tuple of str or None
        Camera ids in order.
    frames : int or None
        Frames per camera (as the command that made the trial counted them).
    subject_height_m : float or None
        The subject's body height (m).
    tables : mapping
        The file's other tables (``source``, ``synth``, ``detector`` …), as read.
    """

    folder: Path
    name: str
    fps: float | None = None
    cameras: tuple[str, ...] | None = None
    frames: int | None = None
    subject_height_m: float | None = None
    tables: Mapping[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> Path:
        """The ``trial.toml`` file."""
        return self.folder / TRIAL_FILE


def _number(path: Path, key: str, value: Any) -> float:
    real = isinstance(value, int | float) and not isinstance(value, bool)
    if not (real and math.isfinite(value) and value > 0):
        raise InputError(f"{path}: [trial] {key} must be a number > 0, got {value!r}")
    return float(value)


def _cameras(path: Path, key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(c, str) and c for c in value):
        raise InputError(f"{path}: [trial] cameras must be a list of camera ids, got {value!r}")
    twice = sorted({c for c in value if value.count(c) > 1})
    if twice:
        raise InputError(f"{path}: camera ids listed twice: {', '.join(twice)}")
    return tuple(value)


def _frames(path: Path, key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{path}: [trial] frames must be a whole number ≥ 1, got {value!r}")
    return value


def _height(path: Path, key: str, value: Any) -> float:
    lo, hi = HEIGHT_RANGE_M
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
        raise InputError(f"{path}: [trial] {key} must be a body height in m ({lo}–{hi}), got {value!r}")
    return float(value)


def read_trial(folder: str | Path, *, missing_ok: bool = False) -> Trial:
    """Read a trial folder's ``trial.toml``.

    Parameters
    ----------
    folder : str or pathlib.Path
        The trial folder.
    missing_ok : bool, optional
        Without a ``trial.toml``, return a :class:`Trial` that knows nothing but its folder
        instead of raising.

    Returns
    -------
    Trial

    Raises
    ------
    InputError
        The folder is not there, or has no ``trial.toml`` (unless ``missing_ok``), or the file is
        not TOML, ``[trial]`` is not a table, or one of its keys is malformed: ``fps`` not a
        number > 0, ``cameras`` not a list of distinct ids, ``frames`` not a whole number ≥ 1,
        ``subject_height_m`` outside 0.5–2.8 m, ``name`` not a string. The message names the file.

    Examples
    --------
    >>> read_trial("trials/walk01").fps  # doctest: +SKIP
    50.0
    """
    root = Path(folder)
    path = root / TRIAL_FILE
    if not path.is_file():
        if not root.is_dir():
            raise InputError(f"{root}: no such trial folder")
        if missing_ok:
            return Trial(root, root.name)
        raise InputError(f"{root}: not a trial folder (no {TRIAL_FILE})")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError) as exc:
        text = " ".join(str(exc).split())
        raise InputError(f"{path}: not a valid {TRIAL_FILE} ({text})") from None
    return _from_doc(root, doc)


_CHECKS = {"fps": _number, "cameras": _cameras, "frames": _frames, "subject_height_m": _height}


def _from_doc(root: Path, doc: dict[str, Any]) -> Trial:
    """The :class:`Trial` of a parsed ``trial.toml``, every ``[trial]`` key checked."""
    path = root / TRIAL_FILE
    doc = dict(doc)
    table = doc.pop("trial", {})
    if not isinstance(table, dict):
        raise InputError(f"{path}: [trial] must be a table")
    name = table.get("name", root.name)
    if not isinstance(name, str):
        raise InputError(f"{path}: [trial] name must be a string, got {name!r}")
    values: dict[str, Any] = {k: check(path, k, table[k]) for k, check in _CHECKS.items() if k in table}
    return Trial(root, name, tables=MappingProxyType(doc), **values)


def write_trial(trial: Trial) -> Path:
    """Write ``trial.toml`` into ``trial.folder`` (atomically): ``[trial]``, then the other tables.

    Keys that are None are left out. Returns the file's path.

    Raises
    ------
    InputError
        A value :func:`read_trial` would refuse; nothing is written then.
    """
    table: dict[str, Any] = {"name": trial.name}
    for key in _CHECKS:
        value = getattr(trial, key)
        if value is not None:
            table[key] = list(value) if isinstance(value, tuple) else value
    text = tomli_w.dumps({"trial": table, **{k: _plain(v) for k, v in trial.tables.items()}})
    _from_doc(trial.folder, tomllib.loads(text))
    return atomic_write_text(trial.path, text)


def _plain(value: Any) -> Any:
    """Mappings (also read-only ones) as dicts, for tomli_w."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value
