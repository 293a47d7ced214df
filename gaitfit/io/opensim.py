"""OpenSim exports: motion files (``.mot``, Storage format) and joint-centre ``.trc`` files.

A ``.mot`` file, as OpenSim's ``Storage`` and ``STOFileAdapter`` read and write it::

    gaitfit
    version=1
    nRows=<F>
    nColumns=<1 + C>
    inDegrees=yes
    endheader
    time<TAB>pelvis_tx<TAB>...
    0.000000000<TAB>...

Our ``trial.mot`` holds the DOFs of the model under our names (DESIGN §3): rotations in degrees,
the pelvis translations in metres (OpenSim's ``inDegrees`` applies to rotational coordinates
only, so a file may mix them). ``nan`` is written as ``NaN``: OpenSim 4's ``TimeSeriesTable`` /
``STOFileAdapter`` read it as NaN, but the legacy ``Storage`` class (the GUI's *Load Motion*,
``opensim.Storage``) stops reading at the first row holding NaN — so
:func:`gaitfit.io.exports.write_exports` leaves rows with nan out of ``trial.mot`` (the ``time``
column tells which frames are there).

``trial.trc`` holds the joint centres in OpenSim's Y-up axes, ``(X, Y, Z)_trc = (y, z, x)_world``
(:func:`gaitfit.io.trc.z_up_to_trc`), in metres, written by :func:`gaitfit.io.trc.write_trc`.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text
from gaitfit.io.trc import write_trc, z_up_to_trc

__all__ = ["MotData", "read_mot", "write_joints_trc", "write_mot"]


@dataclass(frozen=True)
class MotData:
    """A motion file read by :func:`read_mot`.

    Attributes
    ----------
    name : str
        The first header line (the Storage's name), "" when the file has none.
    time_s : ndarray, shape (F,)
        The ``time`` column, seconds.
    columns : dict of str to ndarray, shape (F,)
        The other columns in file order, values as written (degrees or radians per
        ``in_degrees``, translations in metres); nan where the file holds NaN.
    in_degrees : bool
        The header's ``inDegrees`` (True when absent, OpenSim's default for .mot).
    header : dict of str to str
        Every ``key=value`` line of the header.
    """

    name: str
    time_s: NDArray[np.float64]
    columns: dict[str, NDArray[np.float64]]
    in_degrees: bool
    header: dict[str, str]


def _fmt(v: float) -> str:
    return f"{v:.12g}" if math.isfinite(v) else "NaN"


def write_mot(
    path: str | os.PathLike[str],
    time_s: ArrayLike,
    columns: Mapping[str, ArrayLike],
    *,
    in_degrees: bool = True,
    name: str = "gaitfit",
) -> Path:
    """Write an OpenSim motion file (``.mot``, Storage format version 1), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file; its folder must exist.
    time_s : array_like, shape (F,)
        Time of each row, seconds, non-decreasing.
    columns : mapping of str to array_like, shape (F,)
        Column name → values, written as given (degrees for rotations when ``in_degrees``,
        metres for translations); nan is written as ``NaN`` (see the module docstring on
        OpenSim's ``Storage``). Names must be unique, non-empty, without whitespace, and not
        ``time``.
    in_degrees : bool, optional
        Value of the header's ``inDegrees`` (yes/no); the values are not converted.
    name : str, optional
        First header line.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    InputError
        If shapes, names or times are inconsistent, or the folder does not exist.
    """
    t = np.asarray(time_s, dtype=np.float64)
    if t.ndim != 1:
        raise InputError(f"time_s: expected shape (F,), got {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise InputError("time_s: must be finite and non-decreasing")
    if not name.strip() or "\n" in name or "\r" in name or "=" in name:
        raise InputError(f"name: must be one non-empty line without '=', got {name!r}")
    names = [str(k) for k in columns]
    bad = [k for k in names if not k or re.search(r"\s", k) or k.lower() == "time"]
    if bad or len(set(names)) != len(names):
        raise InputError(f"columns: names must be unique, non-empty, without whitespace, not 'time': {names}")
    data = np.zeros((t.size, len(names)))
    for i, (k, v) in enumerate(columns.items()):
        a = np.asarray(v, dtype=np.float64)
        if a.shape != t.shape:
            raise InputError(f"columns[{k!r}]: expected shape {t.shape}, got {a.shape}")
        data[:, i] = a
    lines = [
        name.strip(),
        "version=1",
        f"nRows={t.size}",
        f"nColumns={len(names) + 1}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        "endheader",
        "\t".join(["time", *names]),
    ]
    lines += [f"{ti:.9f}\t" + "\t".join(_fmt(v) for v in row) for ti, row in zip(t, data, strict=True)]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def read_mot(path: str | os.PathLike[str]) -> MotData:
    """Read an OpenSim motion or storage file (``.mot``/``.sto``, version 1 header).

    Accepts what OpenSim writes: an optional name line, ``key=value`` header lines (any, e.g.
    ``DataType``, ``OpenSimVersion``), ``endheader``, a line of column labels starting with
    ``time``, then rows separated by tabs or spaces. ``NaN``/``nan`` read as nan.

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    MotData

    Raises
    ------
    InputError
        If the file cannot be read, has no ``endheader``, no ``time`` column, or a row that is
        not numeric or has the wrong number of values; the message names the file (and line).
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None:
        raise InputError(f"{p}: not an OpenSim motion file (no 'endheader' line)")
    name = ""
    header: dict[str, str] = {}
    for ln in lines[:end]:
        if "=" in ln:
            k, v = ln.split("=", 1)
            header[k.strip()] = v.strip()
        elif ln.strip() and not name and not header:
            name = ln.strip()
    body = [(k, ln) for k, ln in enumerate(lines[end + 1 :], start=end + 2) if ln.strip()]
    if not body:
        raise InputError(f"{p}: no column labels after 'endheader'")
    labels = body[0][1].split("\t") if "\t" in body[0][1] else body[0][1].split()
    labels = [s.strip() for s in labels]
    if not labels or labels[0].lower() != "time":
        raise InputError(f"{p}: line {body[0][0]}: the first column must be 'time', got {labels[:1]}")
    rows = []
    for lineno, ln in body[1:]:
        cells = ln.split("\t") if "\t" in ln else ln.split()
        cells = [c.strip() for c in cells]
        while len(cells) > len(labels) and cells[-1] == "":
            cells.pop()
        if len(cells) != len(labels):
            raise InputError(f"{p}: line {lineno} has {len(cells)} values, expected {len(labels)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError as exc:
            raise InputError(f"{p}: line {lineno}: not a number ({exc})") from None
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(labels))
    declared = header.get("nRows") or header.get("datarows")
    if declared is not None and declared.strip().isdigit() and int(declared) != len(rows):
        raise InputError(f"{p}: header says {declared} rows, the file has {len(rows)}")
    in_degrees = header.get("inDegrees", "yes").strip().lower() not in ("no", "false", "0")
    columns = {lab: data[:, i].copy() for i, lab in enumerate(labels[1:], start=1)}
    return MotData(name, data[:, 0].copy(), columns, in_degrees, header)


def write_joints_trc(
    path: str | os.PathLike[str],
    joints: ArrayLike,
    names: Sequence[str],
    fps: float,
    first_frame: int = 0,
) -> Path:
    """Write joint centres as an OpenSim ``.trc`` marker file (Y up, metres), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.
    joints : array_like, shape (F, J, 3)
        Joint centres in the Z-up world frame (DESIGN §3), metres; nan = missing (empty cells).
    names : sequence of str, length J
        Marker names (``hip_l`` …).
    fps : float
        Frame rate (Hz), the file's ``DataRate``.
    first_frame : int, optional
        Our 0-based number of the first row. ``Frame#`` is written 1-based (``frame + 1``, as
        OpenSim counts) and ``Time = frame / fps`` (DESIGN §3).

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    InputError
        If shapes, names or the rate are inconsistent.
    """
    pts = np.asarray(joints, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise InputError(f"joints: expected shape (F, J, 3), got {pts.shape}")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps: must be positive, got {fps}")
    time_s = (first_frame + np.arange(pts.shape[0])) / fps
    return write_trc(path, names, z_up_to_trc(pts), fps, first_frame=first_frame + 1, time_s=time_s)
