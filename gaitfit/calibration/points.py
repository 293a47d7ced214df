"""The LED calibration's point list (``points.csv``) and measured image points (``observations.csv``).

Formats in ``docs/calibration.md``. Every problem is an :class:`~gaitfit.errors.InputError`
naming the file, the row and the field.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gaitfit.calibration.led import LedPosition
from gaitfit.errors import InputError

__all__ = ["KINDS", "LedPoints", "read_observations_csv", "read_points_csv"]

#: Point kinds and which coordinates each one knows (app. G).
KINDS = {"control": (True, True, True), "planimetric": (True, True, False),
         "height": (False, False, True), "tie": (False, False, False)}  # fmt: skip
_REQUIRED = ("point", "kind", "x_m", "y_m", "z_m")
_OPTIONAL = ("first_frame", "last_frame", "sigma_xy_m", "sigma_z_m")
_DEFAULT_SIGMA_M = 0.001


@dataclass(frozen=True, eq=False)
class LedPoints:
    """The LED positions of a calibration.

    Attributes
    ----------
    names, kinds : tuple of str
        Point names and kinds (``control planimetric height tie``).
    frames : ndarray of int, shape (N, 2)
        First and last frame of each position (inclusive); −1 when the file has no frames.
    known_xyz : ndarray, shape (N, 3)
        Known coordinates, metres; nan where unknown.
    sigma_m : ndarray, shape (N, 3)
        σ of the known coordinates, metres.
    """

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    frames: NDArray
    known_xyz: NDArray
    sigma_m: NDArray

    def __len__(self) -> int:
        return len(self.names)

    def positions(self) -> list[LedPosition]:
        """The frame ranges as :class:`LedPosition` objects."""
        return [LedPosition(n, int(a), int(b)) for n, (a, b) in zip(self.names, self.frames, strict=True)]


def _number(path: Path, row: int, key: str, text: str | None, integer: bool = False) -> float:
    value = _parsed(text, integer)
    if value is None:
        what = "an integer" if integer else "a number"
        raise InputError(f"{path}: row {row}: {key} must be {what}, got {text!r}")
    if not math.isfinite(value):
        raise InputError(f"{path}: row {row}: {key} must be finite, got {text!r}")
    if integer and abs(value) > 2**31 - 1:  # a frame number, not an accident of the keyboard
        raise InputError(f"{path}: row {row}: {key} {text!r} is out of range for a frame number")
    return value


def _parsed(text: str | None, integer: bool) -> float | None:
    """The number ``text`` holds (an int when ``integer``); None when it holds none."""
    if text is None:
        return None
    try:
        return float(text) if not integer else int(text)
    except ValueError:
        return None


def _rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            header = list(reader.fieldnames or [])
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: cannot read CSV ({exc})") from None
    return header, rows


def read_points_csv(path: str | Path, need_frames: bool = True) -> LedPoints:
    """Read ``points.csv`` (docs/calibration.md).

    Parameters
    ----------
    path : path-like
        The file.
    need_frames : bool
        Require ``first_frame``/``last_frame`` (for detection in LED videos).

    Raises
    ------
    InputError
        Missing columns, an unknown kind, a known coordinate missing or a coordinate given for
        an unknown one, bad numbers, overlapping or empty frame ranges, duplicate names.
    """
    p = Path(path)
    header, rows = _rows(p)
    _check_header(p, header, need_frames)
    if not rows:
        raise InputError(f"{p}: no points")
    names, kinds, frames, known, sigma = [], [], [], [], []
    for i, r in enumerate(rows, start=2):
        name = (r.get("point") or "").strip()
        if not name:
            raise InputError(f"{p}: row {i}: empty point name")
        if name in names:
            raise InputError(f"{p}: row {i}: point {name!r} appears twice")
        kind = (r.get("kind") or "").strip()
        if kind not in KINDS:
            raise InputError(f"{p}: row {i}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
        xyz = _known_xyz(p, i, r, kind)
        s_xy, s_z = _sigmas(p, i, r)
        names.append(name)
        kinds.append(kind)
        frames.append(_frame_range(p, i, r) if "first_frame" in header else (-1, -1))
        known.append(xyz)
        sigma.append([s_xy, s_xy, s_z])
    fr = np.array(frames, np.int64)
    _check_overlaps(p, names, fr)
    return LedPoints(tuple(names), tuple(kinds), fr, np.array(known), np.array(sigma))


def _check_header(p: Path, header: list[str], need_frames: bool) -> None:
    """Every required column (the frames too when ``need_frames``) and no unknown one."""
    required = _REQUIRED + (("first_frame", "last_frame") if need_frames else ())
    missing = [k for k in required if k not in header]
    if missing:
        raise InputError(f"{p}: missing column {missing[0]!r} (columns: {', '.join(header) or 'none'})")
    unknown = [k for k in header if k not in _REQUIRED + _OPTIONAL]
    if unknown:
        raise InputError(f"{p}: unknown column {unknown[0]!r}")


def _known_xyz(p: Path, i: int, r: Mapping[str, str], kind: str) -> list[float]:
    """Row ``i``'s x_m, y_m, z_m: given exactly where its ``kind`` knows them, nan elsewhere."""
    xyz = []
    for key, needed in zip(("x_m", "y_m", "z_m"), KINDS[kind], strict=True):
        text = (r.get(key) or "").strip()
        if needed and not text:
            raise InputError(f"{p}: row {i}: a {kind} point needs {key}")
        if not needed and text:
            raise InputError(f"{p}: row {i}: a {kind} point has no known {key}; leave it empty")
        xyz.append(_number(p, i, key, text) if needed else math.nan)
    return xyz


def _sigmas(p: Path, i: int, r: Mapping[str, str]) -> tuple[float, float]:
    """Row ``i``'s σ of the known coordinates (m): horizontal, vertical; > 0, 1 mm when not given."""
    s = []
    for key in ("sigma_xy_m", "sigma_z_m"):
        text = (r.get(key) or "").strip()
        value = _number(p, i, key, text) if text else _DEFAULT_SIGMA_M
        if value <= 0:
            raise InputError(f"{p}: row {i}: {key} must be > 0, got {text!r}")
        s.append(value)
    return s[0], s[1]


def _frame_range(p: Path, i: int, r: Mapping[str, str]) -> tuple[int, int]:
    """Row ``i``'s first and last frame (inclusive), at least two frames."""
    a = int(_number(p, i, "first_frame", r.get("first_frame"), integer=True))
    b = int(_number(p, i, "last_frame", r.get("last_frame"), integer=True))
    if a < 0 or b < a + 1:
        raise InputError(f"{p}: row {i}: frames {a}–{b}: need 0 ≤ first_frame < last_frame")
    return a, b


def _check_overlaps(p: Path, names: list[str], fr: NDArray) -> None:
    """No two points' frame ranges overlap (when the file has frames)."""
    if fr[0, 0] >= 0:
        order = np.argsort(fr[:, 0])
        for a, b in zip(order[:-1], order[1:], strict=True):
            if fr[b, 0] <= fr[a, 1]:
                raise InputError(f"{p}: the frames of {names[a]!r} and {names[b]!r} overlap")


def read_observations_csv(path: str | Path, points: LedPoints, cameras: Sequence[str]) -> dict[str, NDArray]:
    """Read measured image points: columns ``point, camera, x_px, y_px``.

    Returns
    -------
    dict of str to ndarray, shape (N, 2)
        Per camera the pixel coordinates of every point of ``points``; nan where not measured.
    """
    p = Path(path)
    header, rows = _rows(p)
    columns = ("point", "camera", "x_px", "y_px")
    for key in columns:
        if key not in header:
            raise InputError(f"{p}: missing column {key!r}")
    unknown = [k for k in header if k not in columns]
    if unknown:
        raise InputError(f"{p}: unknown column {unknown[0]!r}")
    if not rows:
        raise InputError(f"{p}: no measurements")
    index = {n: j for j, n in enumerate(points.names)}
    out = {c: np.full((len(points), 2), np.nan) for c in cameras}
    for i, r in enumerate(rows, start=2):
        name, cam = (r.get("point") or "").strip(), (r.get("camera") or "").strip()
        if name not in index:
            raise InputError(f"{p}: row {i}: point {name!r} is not in the point list")
        if cam not in out:
            raise InputError(f"{p}: row {i}: camera {cam!r} is not one of {', '.join(cameras)}")
        if np.isfinite(out[cam][index[name], 0]):
            raise InputError(f"{p}: row {i}: point {name!r} in camera {cam!r} appears twice")
        out[cam][index[name]] = [_number(p, i, "x_px", r.get("x_px")), _number(p, i, "y_px", r.get("y_px"))]
    return out
