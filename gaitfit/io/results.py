"""The results folder (DESIGN §5): the one reader and writer of each of its files.

=========================  =====================================  =============================
file                       writer                                 reader
=========================  =====================================  =============================
``angles.csv``             :func:`write_angles_csv`               :func:`read_angles_csv` (SI),
                                                                  :func:`read_angles_columns`
``joints.csv``             :func:`write_joints_csv`               :func:`read_joints_csv`
``events.csv``             :func:`write_events_csv`               :func:`read_events_csv`
``cycles.csv``             :func:`write_cycles_csv`               :func:`read_cycles_csv`
``fit.json``,              :func:`write_json`                     :func:`read_results_json`
``spatiotemporal.json``
``scores.json``            :func:`write_json`                     :func:`read_scores_json`
=========================  =====================================  =============================

Angles are written in degrees and translations in metres (each DOF's unit and factors come from
the body model, :class:`gaitfit.body.Dof`); ``<dof>_sd`` columns carry σ̂ in the same unit. Every
file is written atomically (temporary file, then rename). Synthetic trials' ``ground_truth/``
uses the same writers, so a comparison is a column-by-column difference. A file that cannot be
read is an :class:`~gaitfit.errors.InputError` naming the file (and the row or key).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel
from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text
from gaitfit.io.jsonfile import read_json

if TYPE_CHECKING:
    from gaitfit.gait.cycles import Cycles

__all__ = [
    "JOINT_NAMES",
    "CycleCurves",
    "read_angles_columns",
    "read_angles_csv",
    "read_cycles_csv",
    "read_events_csv",
    "read_joints_csv",
    "read_results_json",
    "read_scores_json",
    "write_angles_csv",
    "write_cycles_csv",
    "write_events_csv",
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


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header (stripped) and rows of a CSV file; blank lines skipped, every row as wide as the header."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if r]
    if not rows:
        raise InputError(f"{path}: empty file")
    header, body = [h.strip() for h in rows[0]], rows[1:]
    for i, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise InputError(f"{path}: line {i} has {len(row)} fields, the header {len(header)}")
    return header, body


def _numeric(path: Path, header: list[str], body: list[list[str]], skip: tuple[str, ...] = ()) -> dict:
    """Every column but ``skip`` as a float array (F,); an empty field is nan."""
    cols: dict[str, NDArray] = {}
    for j, name in enumerate(header):
        if name in skip:
            continue
        try:
            cols[name] = np.array([float(r[j]) if r[j].strip() != "" else np.nan for r in body], dtype=float)
        except ValueError:
            raise InputError(f"{path}: column {name!r} is not numeric") from None
    return cols


def _require(path: Path, cols: Mapping[str, Any], names: Sequence[str]) -> None:
    missing = [n for n in names if n not in cols]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]!r}")


def read_angles_columns(path: str | Path, names: Sequence[str]) -> dict[str, NDArray]:
    """Every column of ``angles.csv`` by name, in the file's units (deg / m), each shape (F,).

    ``frame``, ``time_s`` and the DOFs ``names`` must be there; frame numbers must be frame
    numbers and times finite (the message names the row). Used by the report, which shows the
    values as written; :func:`read_angles_csv` gives them in SI units.
    """
    path = Path(path)
    header, body = _read_csv(path)
    cols = _numeric(path, header, body)
    _require(path, cols, ["frame", "time_s", *names])
    frame = cols["frame"]
    bad = ~(np.isfinite(frame) & (frame >= 0) & (frame < 1e9) & (frame == np.round(frame)))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: row {i + 2}: frame {frame[i]:g} is not a frame number")
    if not np.all(np.isfinite(cols["time_s"])):
        i = int(np.argmax(~np.isfinite(cols["time_s"])))
        raise InputError(f"{path}: row {i + 2}: time_s {cols['time_s'][i]:g} is not a time")
    return cols


def read_angles_csv(path: str | Path, model: BodyModel) -> dict[str, np.ndarray]:
    """Read ``angles.csv`` back: ``frame``, ``time_s``, ``phase``, ``x`` and ``sd`` (F, n_dof) in SI units.

    ``phase`` is nan when the file has none; a DOF without its ``_sd`` column has nan σ̂.
    """
    cols = read_angles_columns(path, model.dof_names)
    nan = np.full(len(cols["frame"]), np.nan)
    scale = model.from_file
    x = np.stack([cols[n] for n in model.dof_names], axis=1) * scale
    sd = np.stack([cols.get(f"{n}_sd", nan) for n in model.dof_names], axis=1) * scale
    return {
        "frame": cols["frame"].astype(int),
        "time_s": cols["time_s"],
        "phase": cols.get("phase", nan),
        "x": x,
        "sd": sd,
    }


def read_joints_csv(path: str | Path, names: Sequence[str] | None = JOINT_NAMES) -> dict[str, Any]:
    """Read ``joints.csv`` back: ``frame``, ``time_s``, ``joints`` (F, J, 3) in metres and ``names``.

    ``names`` picks the joints (in that order); None takes every joint of the header.
    """
    path = Path(path)
    header, body = _read_csv(path)
    cols = _numeric(path, header, body)
    _require(path, cols, ["frame", "time_s"])
    if names is None:
        names = tuple(dict.fromkeys(h[:-2] for h in header if h[-2:] in ("_x", "_y", "_z")))
    _require(path, cols, [f"{n}_{a}" for n in names for a in "xyz"])
    joints = (
        np.stack([np.stack([cols[f"{n}_{a}"] for a in "xyz"], axis=-1) for n in names], axis=1)
        if names
        else np.zeros((len(body), 0, 3))
    )
    return {
        "frame": cols["frame"].astype(int),
        "time_s": cols["time_s"],
        "joints": joints,
        "names": tuple(names),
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


@dataclass(frozen=True)
class CycleCurves:
    """Cycle-normalised curves of ``cycles.csv`` for one side, in file units (deg / m).

    ``percent`` (N,) 0–100; ``mean``, ``sd`` (stride-to-stride), ``meas_sd`` (measurement σ̂) map a
    DOF name to (N,) arrays; ``n_strides`` the strides averaged.
    """

    percent: NDArray
    n_strides: int
    mean: Mapping[str, NDArray]
    sd: Mapping[str, NDArray]
    meas_sd: Mapping[str, NDArray]


def write_cycles_csv(path: str | Path, cycles: Mapping[str, Cycles], names: Sequence[str]) -> None:
    """Write ``cycles.csv``: side, percent, n_strides, then ``<dof>_mean/_sd/_meas_sd`` per DOF.

    Parameters
    ----------
    cycles : mapping of ``"l"``/``"r"`` to :class:`gaitfit.gait.cycles.Cycles`
        Both sides; their ``mean``, ``sd``, ``meas_sd`` (P, n_dof) already in file units.
    names : sequence of str
        The DOF names of the columns of those arrays.
    """
    header = ["side", "percent", "n_strides", *(f"{n}_{k}" for n in names for k in ("mean", "sd", "meas_sd"))]
    rows: list[list[float | int | str]] = [
        [s, float(p), c.n_strides, *(a[i, j] for j in range(len(names)) for a in (c.mean, c.sd, c.meas_sd))]
        for s in "lr"
        for c in (cycles[s],)
        for i, p in enumerate(c.percent)
    ]
    _write_rows(path, header, rows)


def read_cycles_csv(path: str | Path) -> dict[str, CycleCurves]:
    """Read ``cycles.csv`` back: side ``l``/``r`` → :class:`CycleCurves` (sides without rows left out)."""
    path = Path(path)
    header, body = _read_csv(path)
    _require(path, dict.fromkeys(header), ["side", "percent"])
    j = {h: i for i, h in enumerate(header)}
    num = _numeric(path, header, body, skip=("side",))
    side = np.array([r[j["side"]].strip() for r in body], dtype=object)
    dofs = [h[: -len("_mean")] for h in header if h.endswith("_mean")]
    out: dict[str, CycleCurves] = {}
    for s in ("l", "r"):
        rows = side == s
        if not rows.any():
            continue
        idx = np.flatnonzero(rows)[np.argsort(num["percent"][rows], kind="stable")]
        sub = {name: values[idx] for name, values in num.items()}
        pick = sub.__getitem__
        nan = np.full(int(rows.sum()), np.nan)
        n = pick("n_strides") if "n_strides" in num else nan
        if np.any(np.isfinite(n) & ~((n >= 0) & (n < 1e6) & (n == np.round(n)))) or np.any(np.isinf(n)):
            raise InputError(f"{path}: side {s}: n_strides {n[~((n >= 0) & (n < 1e6))][:1].tolist()} "
                             "is not a number of strides")  # fmt: skip
        out[s] = CycleCurves(
            percent=pick("percent"),
            n_strides=int(np.nanmax(n)) if np.isfinite(n).any() else 0,
            mean={d: pick(f"{d}_mean") for d in dofs},
            sd={d: pick(f"{d}_sd") if f"{d}_sd" in num else nan for d in dofs},
            meas_sd={d: pick(f"{d}_meas_sd") if f"{d}_meas_sd" in num else nan for d in dofs},
        )
    return out


def read_results_json(path: str | Path, *, nonfinite_as_none: bool = False) -> dict[str, Any]:
    """Read ``fit.json`` or ``spatiotemporal.json``: a JSON object (an InputError naming the file if not).

    ``nonfinite_as_none`` reads ``NaN``/``Infinity`` (not JSON; our writer never writes them) as
    None, for the archive, whose database JSON type takes neither.
    """
    doc = read_json(path, nonfinite_as_none=nonfinite_as_none)
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


def read_scores_json(path: str | Path, *, nonfinite_as_none: bool = False) -> dict[str, Any]:
    """Read ``scores.json``, its tables checked, so a reader formats what it finds without asking again.

    ``gps_deg``/``gvs_deg`` must be objects of numbers or null, ``normative``/``speed_class`` strings.
    """
    doc = read_results_json(path, nonfinite_as_none=nonfinite_as_none)
    for key in ("gps_deg", "gvs_deg"):
        table = doc.get(key)
        if table is None:
            continue
        if not isinstance(table, dict):
            raise InputError(f"{path}: {key} must be an object of numbers, got {type(table).__name__}")
        for name, value in table.items():
            if value is not None and not (isinstance(value, int | float) and not isinstance(value, bool)):
                raise InputError(f"{path}: {key}.{name} must be a number or null, got {value!r:.40}")
    for key in ("normative", "speed_class"):
        if doc.get(key) is not None and not isinstance(doc[key], str):
            raise InputError(f"{path}: {key} must be a string, got {doc[key]!r:.40}")
    return doc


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
