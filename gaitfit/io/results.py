"""The results folder (DESIGN §5): ``angles.csv``, ``joints.csv``, ``fit.json``.

Angles are written in degrees and translations in metres; ``<dof>_sd`` columns carry σ̂ in the
same unit. Every file is written atomically (temporary file, then rename). Synthetic trials'
``ground_truth/`` uses the same writers, so a comparison is a column-by-column difference.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from gaitfit.body import BodyModel
from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text

__all__ = [
    "JOINT_NAMES",
    "read_angles_csv",
    "read_joints_csv",
    "write_angles_csv",
    "write_json",
    "write_joints_csv",
]

#: Joints of ``joints.csv`` in contract order.
JOINT_NAMES = (
    "hip_l",
    "knee_l",
    "ankle_l",
    "heel_l",
    "toe_l",
    "hip_r",
    "knee_r",
    "ankle_r",
    "heel_r",
    "toe_r",
)


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else repr(float(v))


def _write_rows(path: str | Path, header: Sequence[str], rows: Sequence[Sequence[float | int | str]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([_fmt(v) if isinstance(v, float) else v for v in row])
    atomic_write_text(path, buf.getvalue())


def write_angles_csv(
    path: str | Path,
    model: BodyModel,
    frames: ArrayLike,
    fps: float,
    x: ArrayLike,
    sd: ArrayLike | None = None,
    phase: ArrayLike | None = None,
) -> None:
    """Write ``angles.csv``: frame, time_s, phase, every DOF (deg / m), then ``<dof>_sd``.

    Parameters
    ----------
    frames : array_like of int, shape (F,)
    fps : float
        Frame rate (Hz); time_s = frame / fps.
    x, sd : array_like, shape (F, n_dof)
        States and σ̂ in SI units (m, rad); nan is written as an empty field.
    phase : array_like, shape (F,), optional
        Gait phase θ (empty when not estimated).
    """
    frames = np.asarray(frames, dtype=int)
    x = np.asarray(x, dtype=float)
    sd = np.full_like(x, np.nan) if sd is None else np.asarray(sd, dtype=float)
    phase = np.full(len(frames), np.nan) if phase is None else np.asarray(phase, dtype=float)
    scale = model.to_file
    names = model.dof_names
    header = ["frame", "time_s", "phase", *names, *(f"{n}_sd" for n in names)]
    rows = [
        [int(f), f / fps, float(ph), *map(float, xi * scale), *map(float, si * scale)]
        for f, ph, xi, si in zip(frames, phase, x, sd, strict=True)
    ]
    _write_rows(path, header, rows)


def write_joints_csv(
    path: str | Path,
    frames: ArrayLike,
    fps: float,
    joints: ArrayLike,
    names: Sequence[str] = JOINT_NAMES,
) -> None:
    """Write ``joints.csv``: frame, time_s, ``<joint>_x/_y/_z`` (m); joints shape (F, J, 3)."""
    frames = np.asarray(frames, dtype=int)
    joints = np.asarray(joints, dtype=float)
    header = ["frame", "time_s", *(f"{n}_{a}" for n in names for a in "xyz")]
    rows = [[int(f), f / fps, *map(float, j.ravel())] for f, j in zip(frames, joints, strict=True)]
    _write_rows(path, header, rows)


def _read_table(path: str | Path) -> tuple[list[str], np.ndarray]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    reader = list(csv.reader(io.StringIO(text)))
    if not reader:
        raise InputError(f"{p}: empty file")
    header, body = reader[0], reader[1:]
    try:
        data = np.array([[float(v) if v != "" else np.nan for v in row] for row in body], dtype=float)
    except ValueError as exc:
        raise InputError(f"{p}: not a numeric table ({exc})") from None
    if data.size and data.shape[1] != len(header):
        raise InputError(f"{p}: rows have {data.shape[1]} fields, header {len(header)}")
    return header, data.reshape(len(body), len(header))


def read_angles_csv(path: str | Path, model: BodyModel) -> dict[str, np.ndarray]:
    """Read ``angles.csv`` back: ``frame``, ``time_s``, ``phase``, ``x`` and ``sd`` (F, n_dof) in SI units."""
    header, data = _read_table(path)
    col = {h: i for i, h in enumerate(header)}
    missing = [n for n in ("frame", "time_s", "phase", *model.dof_names) if n not in col]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]!r}")
    scale = model.from_file
    x = data[:, [col[n] for n in model.dof_names]] * scale
    sd_cols = [col.get(f"{n}_sd") for n in model.dof_names]
    sd = (
        np.stack([data[:, c] if c is not None else np.full(len(data), np.nan) for c in sd_cols], axis=1)
        * scale
    )
    return {
        "frame": data[:, col["frame"]].astype(int),
        "time_s": data[:, col["time_s"]],
        "phase": data[:, col["phase"]],
        "x": x,
        "sd": sd,
    }


def read_joints_csv(path: str | Path, names: Sequence[str] = JOINT_NAMES) -> dict[str, np.ndarray]:
    """Read ``joints.csv`` back: ``frame``, ``time_s`` and ``joints`` (F, J, 3) in metres."""
    header, data = _read_table(path)
    col = {h: i for i, h in enumerate(header)}
    cols = [f"{n}_{a}" for n in names for a in "xyz"]
    missing = [c for c in ("frame", "time_s", *cols) if c not in col]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]!r}")
    joints = data[:, [col[c] for c in cols]].reshape(len(data), len(names), 3)
    return {
        "frame": data[:, col["frame"]].astype(int),
        "time_s": data[:, col["time_s"]],
        "joints": joints,
    }


def write_events_csv(path: str | Path, events: Sequence[tuple[str, str, float, float]]) -> None:
    """Write ``events.csv``: side (l|r), event (heel_strike|toe_off), frame (sub-frame), time_s."""
    rows = [(s, e, float(f), float(t)) for s, e, f, t in events]
    _write_rows(path, ["side", "event", "frame", "time_s"], rows)


def read_events_csv(path: str | Path) -> list[tuple[str, str, float, float]]:
    """Read ``events.csv`` back as (side, event, frame, time_s) tuples, in file order."""
    p = Path(path)
    try:
        with p.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        events = [(r["side"], r["event"], float(r["frame"]), float(r["time_s"])) for r in rows]
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{p}: not an events table (side, event, frame, time_s): {exc}") from None
    bad = [e for e in events if e[0] not in ("l", "r") or e[1] not in ("heel_strike", "toe_off")]
    if bad:
        raise InputError(f"{p}: unknown side or event {bad[0][:2]}")
    return events


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def write_json(path: str | Path, data: Mapping[str, Any]) -> None:
    """Write a JSON document atomically (numpy values converted, nan/inf → null)."""
    atomic_write_text(path, json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")
