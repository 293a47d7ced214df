"""SHA-256 checksums of a run's inputs, recorded in ``fit.json`` (``inputs``).

Two runs with the same checksums and options read the same bytes: a batch run can tell finished
results from stale ones, and a reader of ``fit.json`` can tell which files the numbers came from.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["files_sha256", "folder_sha256", "values_sha256"]


def files_sha256(paths: Iterable[Path]) -> str:
    """One SHA-256 over the files in the order of their paths: each file's name, then its bytes."""
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(p.name.encode())
        with open(p, "rb") as f:  # in blocks: a video need not fit in memory
            for block in iter(functools.partial(f.read, 1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def folder_sha256(folder: Path, pattern: str = "*") -> str:
    """:func:`files_sha256` of the files below ``folder`` (recursively) that match ``pattern``."""
    return files_sha256([p for p in folder.rglob(pattern) if p.is_file()])


def values_sha256(values: Any) -> str:
    """SHA-256 of a JSON-able value (keys sorted; paths and other objects as their ``str``)."""
    return hashlib.sha256(json.dumps(values, sort_keys=True, default=str).encode()).hexdigest()
