"""OpenSim / Pose2Sim marker trajectories (``.trc``): reading, writing, and Pose2Sim's axes.

A TRC file is tab-separated text: a ``PathFileType`` line, a line of header keys
(``DataRate CameraRate NumFrames NumMarkers Units ...``) and one of their values, a line
``Frame# Time`` followed by the marker names (each followed by two empty cells), a line
``X1 Y1 Z1 X2 ...``, an optional blank line, then one row per frame. Empty cells are missing
markers.

OpenSim, and therefore Pose2Sim, uses a Y-up frame. Pose2Sim triangulates in the calibration's
Z-up world and writes ``(X, Y, Z)_trc = (y, z, x)_world``; :func:`trc_to_z_up` undoes this.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text

__all__ = ["TrcData", "read_trc", "trc_to_z_up", "write_trc", "z_up_to_trc"]

log = logging.getLogger(__name__)

_UNIT_TO_M = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
              "cm": 1e-2, "mm": 1e-3}  # fmt: skip


@dataclass(frozen=True)
class TrcData:
    """Marker trajectories read from a TRC file.

    Attributes
    ----------
    markers : tuple of str
        Marker names, in file order.
    frame_numbers : ndarray of int, shape (F,)
        The ``Frame#`` column as written (Pose2Sim and OpenSim count from 1).
    time_s : ndarray, shape (F,)
        The ``Time`` column, seconds.
    points : ndarray, shape (F, M, 3)
        Marker positions in metres in the file's own axes (Y up for OpenSim/Pose2Sim; see
        :func:`trc_to_z_up`); nan where a value is missing.
    rate_hz : float
        ``DataRate`` of the header.
    units : str
        ``Units`` of the header as written (``points`` are converted to metres regardless).
    """

    markers: tuple[str, ...]
    frame_numbers: NDArray[np.int64]
    time_s: NDArray[np.float64]
    points: NDArray[np.float64]
    rate_hz: float
    units: str

    def marker(self, name: str) -> NDArray[np.float64]:
        """Return the trajectory of one marker, shape (F, 3), metres.

        Raises
        ------
        InputError
            If the marker is not in the file.
        """
        try:
            i = self.markers.index(name)
        except ValueError:
            raise InputError(f"name: no marker {name!r}; markers are {list(self.markers)}") from None
        return self.points[:, i]


def _cells(line: str) -> list[str]:
    """Split a line into cells: by tabs when it has any, else by runs of whitespace."""
    line = line.rstrip("\r\n")
    return [c.strip() for c in line.split("\t")] if "\t" in line else line.split()


def _value(cell: str) -> float:
    return math.nan if cell == "" or cell.lower() in ("nan", "-nan", "na", "null") else float(cell)


def read_trc(path: str | os.PathLike[str]) -> TrcData:
    """Read a TRC marker file.

    Tolerates the variants Pose2Sim writes: tabs or spaces after ``PathFileType``, integer or
    decimal header values, an optional blank line before the data, any number of markers, rows
    with empty, ``nan`` or missing trailing cells (read as nan).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.trc`` file.

    Returns
    -------
    TrcData
        Points converted from the header's ``Units`` (m, cm or mm) to metres.

    Raises
    ------
    InputError
        If the file cannot be read or is not a well-formed TRC file; the message names the file
        and, for data rows, the line.
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if len(lines) < 5 or not lines[0].lstrip().lower().startswith("pathfiletype"):
        raise InputError(f"{p}: not a TRC file (expected a PathFileType line and 4 header lines)")
    header, rate_hz, units = _header(p, lines)
    markers = _marker_names(p, lines[3], header)
    frames, times, rows = _data_rows(p, lines, len(markers))
    declared_f = header.get("NumFrames")
    if declared_f is not None and declared_f.isdigit() and int(declared_f) != len(rows):
        log.warning("%s: NumFrames %s but %d data rows; using the rows", p, declared_f, len(rows))
    n_m = len(markers)
    points = np.array(rows, dtype=np.float64).reshape(len(rows), n_m, 3) * _UNIT_TO_M[units.lower()]
    frame_numbers = np.array(frames, dtype=np.int64)
    time_s = np.array(times, dtype=np.float64)
    for a in (points, frame_numbers, time_s):
        a.flags.writeable = False
    return TrcData(markers, frame_numbers, time_s, points, rate_hz, units)


def _header(p: Path, lines: list[str]) -> tuple[dict[str, str], float, str]:
    """The header values by name (lines 2–3), the data rate (Hz) and the units, checked."""
    # by name, empty cells skipped: some files (OpenSim's examples among them) separate the
    # header values by runs of tabs
    keys, values = [c for c in _cells(lines[1]) if c], [c for c in _cells(lines[2]) if c]
    header = dict(zip(keys, values, strict=False))
    try:
        rate_hz = float(header.get("DataRate") or header["CameraRate"])
    except (KeyError, ValueError):
        raise InputError(f"{p}: header has no numeric DataRate") from None
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"{p}: DataRate {rate_hz} is not positive")
    units = header.get("Units", "")
    if units.lower() not in _UNIT_TO_M:
        raise InputError(f"{p}: Units {units!r} not one of {sorted(_UNIT_TO_M)}")
    return header, rate_hz, units


def _marker_names(p: Path, line: str, header: dict[str, str]) -> tuple[str, ...]:
    """The marker names of line 4 (after ``Frame#`` and ``Time``), checked."""
    name_cells = _cells(line)
    if len(name_cells) < 2 or not name_cells[0].lower().startswith("frame"):
        raise InputError(f"{p}: line 4 should start with 'Frame#' and 'Time'")
    markers = tuple(c for c in name_cells[2:] if c)
    n_m = len(markers)
    if n_m == 0:
        raise InputError(f"{p}: no marker names on line 4")
    if len(set(markers)) != n_m:
        raise InputError(f"{p}: repeated marker names on line 4")
    declared = header.get("NumMarkers")
    if declared is not None and declared.isdigit() and int(declared) != n_m:
        log.warning("%s: NumMarkers %s but %d marker names; using the names", p, declared, n_m)
    return markers


def _data_rows(p: Path, lines: list[str], n_m: int) -> tuple[list[int], list[float], list[list[float]]]:
    """Frame numbers, times and marker values of the data rows (from line 6; blank lines skipped)."""
    frames, times, rows = [], [], []
    width = 2 + 3 * n_m
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = _cells(line)
        if len(cells) > width:
            if any(cells[width:]):
                raise InputError(
                    f"{p}: line {lineno} has {len(cells)} values; expected {width} "
                    f"(Frame#, Time, 3 x {n_m} markers)"
                )
            cells = cells[:width]
        cells += [""] * (width - len(cells))
        try:
            frame = float(cells[0])
            if not abs(frame) < 1e9:
                raise ValueError(f"frame number {cells[0]} out of range")
            frames.append(int(frame))
            times.append(float(cells[1]))
            rows.append([_value(c) for c in cells[2:]])
        except ValueError as exc:
            raise InputError(f"{p}: line {lineno}: not a number ({exc})") from None
    if not rows:
        raise InputError(f"{p}: no data rows")
    return frames, times, rows


def _fmt(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.6f}"


def write_trc(
    path: str | os.PathLike[str],
    markers: Sequence[str],
    points: ArrayLike,
    rate_hz: float,
    first_frame: int = 1,
    time_s: ArrayLike | None = None,
) -> Path:
    """Write marker trajectories as a TRC file (atomically), in metres.

    Coordinates are written with 6 decimals (1 µm); nan becomes an empty cell (a missing marker).

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.trc`` file.
    markers : sequence of str
        Marker names, unique, without tabs or line breaks.
    points : array_like, shape (F, M, 3)
        Positions in metres, in the axes the reader expects (Y up for OpenSim; see
        :func:`z_up_to_trc`).
    rate_hz : float
        Frame rate; written as DataRate, CameraRate and OrigDataRate.
    first_frame : int, optional
        ``Frame#`` of the first row (OpenSim counts from 1).
    time_s : array_like, shape (F,), optional
        Time of each row in seconds; by default ``(frame index) / rate_hz``, i.e. 0 for the first
        row (DESIGN §3: time_s = frame / fps with frames counted from 0).

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    InputError
        If the arguments are inconsistent (shape, names, rate).
    """
    pts = np.asarray(points, dtype=np.float64)
    names = [str(m) for m in markers]
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] != len(names):
        raise InputError(f"points: expected shape (F, {len(names)}, 3), got {pts.shape}")
    if not names or len(set(names)) != len(names):
        raise InputError(f"markers: need unique names, got {names}")
    bad = [m for m in names if not m.strip() or re.search(r"[\t\r\n]", m)]
    if bad:
        raise InputError(f"markers: names must be non-empty without tabs or line breaks: {bad}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"rate_hz: must be positive, got {rate_hz}")
    n_f, n_m = pts.shape[:2]
    if time_s is None:
        t = np.arange(n_f) / rate_hz
    else:
        t = np.asarray(time_s, dtype=np.float64)
        if t.shape != (n_f,):
            raise InputError(f"time_s: expected shape ({n_f},), got {t.shape}")
    dest = Path(path)
    rate = f"{rate_hz:g}"
    out = [
        f"PathFileType\t4\t(X/Y/Z)\t{dest.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate}\t{rate}\t{n_f}\t{n_m}\tm\t{rate}\t{first_frame}\t{n_f}",
        "Frame#\tTime\t" + "\t".join(f"{m}\t\t" for m in names),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, n_m + 1)),
        "",
    ]
    flat = pts.reshape(n_f, 3 * n_m)
    for i in range(n_f):
        out.append(f"{first_frame + i}\t{t[i]:.10g}\t" + "\t".join(_fmt(v) for v in flat[i]))
    return atomic_write_text(dest, "\n".join(out) + "\n")


def trc_to_z_up(points: ArrayLike) -> NDArray[np.float64]:
    """Convert Pose2Sim / OpenSim Y-up TRC coordinates to the Z-up world frame.

    Pose2Sim writes ``(X, Y, Z)_trc = (y, z, x)_world``, so ``x = Z``, ``y = X``, ``z = Y``: a
    cyclic permutation (a proper rotation, handedness kept). Checked on Pose2Sim's demo: the TRC
    points mapped this way reproject with the demo's Qualisys calibration onto the BODY_25B
    keypoints with a median error of 8-18 px per camera (others: > 270 px), and in the static
    trial the toes lie 3 cm and the heels 5 cm above z = 0.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        TRC coordinates (Y up).

    Returns
    -------
    ndarray, shape (..., 3)
        World coordinates (Z up), same unit.

    Examples
    --------
    >>> trc_to_z_up([1.0, 2.0, 3.0]).tolist()
    [3.0, 1.0, 2.0]
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise InputError(f"points: expected shape (..., 3), got {p.shape}")
    return p[..., [2, 0, 1]].copy()


def z_up_to_trc(points: ArrayLike) -> NDArray[np.float64]:
    """Convert Z-up world coordinates to Pose2Sim / OpenSim Y-up TRC coordinates.

    The inverse of :func:`trc_to_z_up`: ``(X, Y, Z)_trc = (y, z, x)_world``.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        World coordinates (Z up).

    Returns
    -------
    ndarray, shape (..., 3)
        TRC coordinates (Y up), same unit.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise InputError(f"points: expected shape (..., 3), got {p.shape}")
    return p[..., [1, 2, 0]].copy()
