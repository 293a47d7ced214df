"""Atomic file writes and the preparation of a results folder.

A result file is first written to a temporary file in the destination folder and then moved over
the destination with :func:`os.replace`, which is atomic on POSIX and Windows when both paths are
on the same file system. A reader therefore sees either the old file or the complete new one, and
a failed run never leaves a half-written result behind (DESIGN §7: "leave existing results
untouched").
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterable
from pathlib import Path

from gaitfit.errors import InputError

__all__ = [
    "RESULTS_FOLDER_ENTRIES",
    "RESULT_FILES",
    "TRIAL_FOLDER_ENTRIES",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_output_folder",
    "prepare_output_dir",
    "refuse_existing_outputs",
]

#: Names of the files gaitfit writes into a results folder (DESIGN §5).
RESULT_FILES: tuple[str, ...] = (
    "angles.csv",
    "joints.csv",
    "events.csv",
    "spatiotemporal.json",
    "cycles.csv",
    "scores.json",
    "fit.json",
    "report.html",
    "trial.c3d",
    "trial.trc",
    "trial.mot",
    "trial.bvh",
)


#: Every entry an analysis writes (or removes) in a results folder: its files, the calibration it
#: used and ``overlays/``. A run replaces all of them as one unit (:mod:`gaitfit.io.publish`).
RESULTS_FOLDER_ENTRIES: tuple[str, ...] = (*RESULT_FILES, "cameras.toml", "overlays")
#: Every entry gaitfit writes (or removes) in a trial folder (DESIGN §4), ``synth`` and ``trial``:
#: a new trial replaces all of them, so an earlier synthetic trial's truth does not stay behind.
TRIAL_FOLDER_ENTRIES: tuple[str, ...] = (
    "trial.toml", "cameras.toml", "preview.png", "video", "background", "keypoints", "ground_truth",
)  # fmt: skip


def _open_temp(folder: Path, name: str) -> tuple[int, Path]:
    """Create a new, empty temporary file next to the destination.

    ``os.open`` with mode 0o666 lets the process umask decide the permissions, so the final file
    gets the same permissions an ordinary ``open(path, "w")`` would give it (``mkstemp`` would
    give 0o600).
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = folder / f".{name}.{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:  # pragma: no cover - 48 random bits collide practically never
            continue


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write bytes to a file atomically.

    The data go to a temporary file in the same folder, are flushed to disk, and the temporary
    file then replaces ``path`` in one step (:func:`os.replace`).

    Parameters
    ----------
    path : str or os.PathLike
        Destination file. Its folder must exist.
    data : bytes
        The complete file content.

    Returns
    -------
    pathlib.Path
        The destination path.

    Raises
    ------
    InputError
        If the folder of ``path`` does not exist or ``path`` is a folder.
    OSError
        If writing fails for another reason (disk full, permissions); the destination is then
        unchanged and the temporary file removed.
    """
    dest = Path(path)
    folder = dest.parent
    if not folder.is_dir():
        raise InputError(f"{dest}: folder {folder} does not exist")
    if dest.is_dir():
        raise InputError(f"{dest}: is a folder, cannot write a file there")
    fd, tmp = _open_temp(folder, dest.name)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return dest


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    r"""Write text to a file atomically.

    The text is written exactly as given: no newline translation takes place, so a file written
    on Windows is byte-identical to one written on Linux.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file. Its folder must exist.
    text : str
        The complete file content.
    encoding : str, optional
        Text encoding, UTF-8 by default.

    Returns
    -------
    pathlib.Path
        The destination path.

    Raises
    ------
    InputError
        If the folder of ``path`` does not exist or ``path`` is a folder.
    OSError
        If writing fails for another reason; the destination is then unchanged.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> atomic_write_text(folder / "a.txt", "hello\\n").read_text()
    'hello\\n'
    """
    return atomic_write_bytes(path, text.encode(encoding))


def check_output_folder(path: str | os.PathLike[str]) -> Path:
    """Fail, before any work, when ``path`` cannot be (or become) a folder to write into.

    Nothing is created: an existing folder must be writable; otherwise its nearest existing
    ancestor must be a writable folder (not a file).

    Raises
    ------
    InputError
        ``path`` is a file, or it or the ancestor it would be created in is not writable, or an
        ancestor is a file.
    """
    folder = Path(path)
    if folder.exists():
        if not folder.is_dir():
            raise InputError(f"{folder}: exists and is not a folder")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise InputError(f"{folder}: the folder is not writable")
        return folder
    ancestor = folder.absolute().parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{folder}: cannot create the folder ({ancestor} is a file)")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"{folder}: cannot create the folder ({ancestor} is not writable)")
    return folder


def refuse_existing_outputs(folder: str | os.PathLike[str], owned: Iterable[str], force: bool) -> Path:
    """Fail, before any work, when ``folder`` holds an entry gaitfit would replace and no ``force``.

    Nothing is created or changed. The message names what is there, e.g. "results/: results exist
    (angles.csv, overlays/ and 3 more); use --force to overwrite".

    Raises
    ------
    InputError
        ``folder`` is not a folder that can be written or created (:func:`check_output_folder`),
        or holds one of ``owned`` while ``force`` is False.
    """
    folder = check_output_folder(folder)
    if not force and folder.is_dir():
        existing = [n + ("/" if (folder / n).is_dir() else "") for n in owned if os.path.lexists(folder / n)]
        if existing:
            shown = ", ".join(existing[:2]) + (f" and {len(existing) - 2} more" if len(existing) > 2 else "")
            raise InputError(f"{folder}: results exist ({shown}); use --force to overwrite")
    return folder


def prepare_output_dir(
    path: str | os.PathLike[str],
    force: bool,
    result_files: Iterable[str] = RESULTS_FOLDER_ENTRIES,
) -> Path:
    """Create a results folder, refusing to overwrite earlier results unless forced.

    Nothing is deleted: with ``force=True`` existing result files stay until the new run replaces
    them (as one unit, :mod:`gaitfit.io.publish`), so a run that fails leaves the earlier results.

    Parameters
    ----------
    path : str or os.PathLike
        The results folder; created with its parents if missing.
    force : bool
        Allow a folder that already holds result files.
    result_files : iterable of str, optional
        Entry names that count as results; by default all a results folder holds
        (:data:`RESULTS_FOLDER_ENTRIES`).

    Returns
    -------
    pathlib.Path
        The folder path.

    Raises
    ------
    InputError
        If ``path`` exists and is not a folder, cannot be created, or holds any of
        ``result_files`` while ``force`` is False.
    """
    folder = refuse_existing_outputs(path, tuple(result_files), force)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{folder}: cannot create folder ({exc.strerror or exc})") from exc
    return folder
