"""Read a finished results folder (DESIGN §5) for the archive.

The archive holds finished analyses, so ``angles.csv``, ``joints.csv``, ``fit.json`` and
``spatiotemporal.json`` must be there; ``scores.json`` is optional. Each is read by its reader in
:mod:`gaitfit.io.results`. The content hash is SHA-256
over the bytes of ``angles.csv`` and ``joints.csv`` (each preceded by its name and length), so the
same measurement is recognised again even from a copied or renamed folder, or with another
``fit.json`` (other timings), while a new analysis with other angles is a new entry.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gaitfit.errors import InputError
from gaitfit.io.results import read_results_json, read_scores_json
from gaitfit.store.params import extract_parameters

__all__ = ["HASHED_FILES", "REQUIRED_FILES", "ResultsFolder", "content_hash", "read_results_folder"]

#: Files whose bytes make up the content hash.
HASHED_FILES: tuple[str, ...] = ("angles.csv", "joints.csv")

#: Files a results folder must hold to be archived.
REQUIRED_FILES: tuple[str, ...] = (*HASHED_FILES, "fit.json", "spatiotemporal.json")


@dataclass(frozen=True)
class ResultsFolder:
    """What the archive keeps of one results folder.

    Attributes
    ----------
    path : pathlib.Path
        Absolute, resolved folder path.
    trial_name : str
        ``fit.json``'s ``trial_name`` (or ``trial.name``) if given, else the folder's name.
    software_version : str or None
        ``fit.json``'s ``software_version``.
    content_hash : str
        Hex SHA-256 of :data:`HASHED_FILES` (see :func:`content_hash`).
    spatiotemporal, scores, fit : dict
        The parsed documents (``scores`` None when ``scores.json`` is absent).
    parameters : dict
        Parameter name → value, see :func:`gaitfit.store.params.extract_parameters`.
    """

    path: Path
    trial_name: str
    software_version: str | None
    content_hash: str
    spatiotemporal: dict[str, Any]
    scores: dict[str, Any] | None
    fit: dict[str, Any]
    parameters: dict[str, float | int | None]


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None


def content_hash(folder: str | Path) -> str:
    """SHA-256 (hex) over :data:`HASHED_FILES` (``angles.csv``, ``joints.csv``) of a results folder.

    Each file contributes its name, its length and its bytes, so no two different sets of files
    give the same input to the hash.

    Raises
    ------
    InputError
        If one of the files is missing or unreadable.
    """
    folder = Path(folder)
    digest = hashlib.sha256()
    for name in HASHED_FILES:
        path = folder / name
        if not path.is_file():
            raise InputError(f"{folder}: no {name}")
        data = _read_bytes(path)
        digest.update(f"{name}\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()


def read_results_folder(folder: str | os.PathLike[str]) -> ResultsFolder:
    """Read a results folder for archiving.

    Parameters
    ----------
    folder : path-like
        A results folder written by ``gaitfit analyze`` (DESIGN §5).

    Returns
    -------
    ResultsFolder

    Raises
    ------
    InputError
        If the folder does not exist, a required file is missing (the message names it; a missing
        ``spatiotemporal.json`` means the analysis did not finish), a JSON file is malformed or a
        parameter has the wrong type.
    """
    path = Path(folder).expanduser().resolve()
    if not path.is_dir():
        raise InputError(f"{folder}: not a results folder (no such folder)")
    for name in REQUIRED_FILES:
        if not (path / name).is_file():
            hint = (
                " — the archive holds finished analyses; run `gaitfit analyze` first"
                if name == "spatiotemporal.json"
                else " — not a gaitfit results folder"
            )
            raise InputError(f"{path}: no {name}{hint}")
    # NaN / Infinity (not JSON, but Python writes them) become null: no database JSON type takes them
    fit = read_results_json(path / "fit.json", nonfinite_as_none=True)
    spatiotemporal = read_results_json(path / "spatiotemporal.json", nonfinite_as_none=True)
    scores = None
    if (path / "scores.json").is_file():
        scores = read_scores_json(path / "scores.json", nonfinite_as_none=True)
    parameters = extract_parameters(
        {"fit.json": fit, "spatiotemporal.json": spatiotemporal, "scores.json": scores}
    )
    trial = fit.get("trial")
    name = fit.get("trial_name") or (trial.get("name") if isinstance(trial, Mapping) else None) or path.name
    version = fit.get("software_version")
    return ResultsFolder(
        path=path,
        trial_name=str(name),
        software_version=None if version is None else str(version),
        content_hash=content_hash(path),
        spatiotemporal=spatiotemporal,
        scores=scores,
        fit=fit,
        parameters=parameters,
    )
