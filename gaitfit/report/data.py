"""Reading a results folder (DESIGN §5) for the report.

``angles.csv``, ``joints.csv`` and ``fit.json`` are required; ``events.csv``,
``spatiotemporal.json``, ``cycles.csv``, ``scores.json``, ``cameras.toml`` and ``overlays/`` are
optional (a trial shorter than a stride has no cycles): a missing optional file is ``None`` here and
the report says so in its section. A file that exists but cannot be read is an
:class:`~gaitfit.errors.InputError` naming the file.

Values are kept in the units of the files (degrees, metres), since the report shows them as written.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import load_model
from gaitfit.errors import InputError
from gaitfit.io.jsonfile import read_json
from gaitfit.io.results import read_events_csv

__all__ = [
    "ANGLE_DOFS",
    "DOFS",
    "LEG_MODEL",
    "Cycles",
    "Events",
    "TrialResults",
    "load_results",
]

#: The standard leg model (DESIGN §3): its DOFs' names, clinical names and units are what the
#: report shows (:class:`gaitfit.body.Dof`).
LEG_MODEL = load_model("legs")
#: The degrees of freedom of the standard leg model, in contract order.
DOFS = LEG_MODEL.dof_names
#: Joint angles shown per side (base names without ``_l``/``_r``).
ANGLE_DOFS = tuple(dict.fromkeys(d.base for d in LEG_MODEL.dofs if d.side))

_OVERLAY = re.compile(r"^(?P<cam>.+)_(?P<frame>\d{6})\.png$")


@dataclass(frozen=True)
class Events:
    """Gait events of ``events.csv``: arrays of equal length (E,), sorted by time."""

    side: NDArray  # 'l' | 'r'
    event: NDArray  # 'heel_strike' | 'toe_off'
    frame: NDArray  # float, sub-frame
    time_s: NDArray

    def times(self, side: str, event: str) -> NDArray:
        """Times (s) of one side's events of one kind, ascending."""
        return np.sort(self.time_s[(self.side == side) & (self.event == event)])


@dataclass(frozen=True)
class Cycles:
    """Cycle-normalised curves of ``cycles.csv`` for one side.

    ``percent`` (N,) 0–100; ``mean``, ``sd`` (stride-to-stride), ``meas_sd`` (measurement σ̂) map a
    DOF name to (N,) arrays in degrees / metres; ``n_strides`` the strides averaged.
    """

    percent: NDArray
    n_strides: int
    mean: Mapping[str, NDArray]
    sd: Mapping[str, NDArray]
    meas_sd: Mapping[str, NDArray]


@dataclass(frozen=True)
class TrialResults:
    """The contents of one results folder, in file units.

    Attributes
    ----------
    name : str
        Trial name (``fit.json`` ``trial_name``/``trial.name`` if present, else the folder name).
    folder : pathlib.Path
    frame, time_s, phase : ndarray, shape (F,)
        From ``angles.csv``.
    angles, angles_sd : dict of str to ndarray (F,)
        Every DOF of :data:`DOFS` and its σ̂, degrees or metres (nan for frames that failed).
    joints : ndarray, shape (F, J, 3)
        Joint centres from ``joints.csv`` (m), joints in the order of ``joint_names``.
    fit : dict
        ``fit.json``.
    events, spatiotemporal, cycles, scores, cameras :
        The optional files, None when absent; ``cycles`` maps side ``l``/``r`` → :class:`Cycles`,
        ``cameras`` camera id → :class:`~gaitfit.camera.Camera`.
    overlays : dict of str to list of (int, pathlib.Path)
        Overlay images per camera, sorted by frame (empty when there are none).
    """

    name: str
    folder: Path
    frame: NDArray
    time_s: NDArray
    phase: NDArray
    angles: Mapping[str, NDArray]
    angles_sd: Mapping[str, NDArray]
    joint_names: tuple[str, ...]
    joints: NDArray
    joint_time_s: NDArray
    fit: Mapping[str, Any]
    events: Events | None = None
    spatiotemporal: Mapping[str, Any] | None = None
    cycles: Mapping[str, Cycles] | None = None
    scores: Mapping[str, Any] | None = None
    cameras: Mapping[str, Any] | None = None
    overlays: Mapping[str, list[tuple[int, Path]]] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        """Frame rate (Hz) from ``fit.json``, else from the time column."""
        fps = self.fit.get("fps")
        if isinstance(fps, int | float) and fps > 0:
            return float(fps)
        dt = np.diff(self.time_s)
        return float(1.0 / np.median(dt)) if dt.size and np.median(dt) > 0 else float("nan")


# ----------------------------------------------------------------------------- readers
def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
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
    cols: dict[str, NDArray] = {}
    for j, name in enumerate(header):
        if name in skip:
            continue
        try:
            cols[name] = np.array([float(r[j]) if r[j].strip() != "" else np.nan for r in body], dtype=float)
        except ValueError:
            raise InputError(f"{path}: column {name!r} is not numeric") from None
    return cols


def _require(path: Path, cols: Mapping[str, Any], names: tuple[str, ...] | list[str]) -> None:
    missing = [n for n in names if n not in cols]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]!r}")


def _read_json(path: Path) -> Any:
    return read_json(path)


def _read_json_object(path: Path) -> dict[str, Any]:
    doc = _read_json(path)
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object")
    return doc


def _read_scores(path: Path) -> dict[str, Any]:
    """``scores.json``, its tables checked: the report formats what it finds without asking again."""
    doc = _read_json_object(path)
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


def _read_angles(path: Path) -> dict[str, NDArray]:
    header, body = _read_csv(path)
    cols = _numeric(path, header, body)
    _require(path, cols, ["frame", "time_s", *DOFS])
    if not body:
        raise InputError(f"{path}: no frames (only the header)")
    frame = cols["frame"]
    bad = ~(np.isfinite(frame) & (frame >= 0) & (frame < 1e9) & (frame == np.round(frame)))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: row {i + 2}: frame {frame[i]:g} is not a frame number")
    if not np.all(np.isfinite(cols["time_s"])):
        i = int(np.argmax(~np.isfinite(cols["time_s"])))
        raise InputError(f"{path}: row {i + 2}: time_s {cols['time_s'][i]:g} is not a time")
    return cols


def _read_joints(path: Path) -> tuple[tuple[str, ...], NDArray, NDArray]:
    header, body = _read_csv(path)
    cols = _numeric(path, header, body)
    _require(path, cols, ["frame", "time_s"])
    names = tuple(dict.fromkeys(h[:-2] for h in header if h[-2:] in ("_x", "_y", "_z")))
    for n in names:
        _require(path, cols, [f"{n}_{a}" for a in "xyz"])
    joints = (
        np.stack([np.stack([cols[f"{n}_{a}"] for a in "xyz"], axis=-1) for n in names], axis=1)
        if names
        else np.zeros((len(body), 0, 3))
    )
    return names, joints, cols["time_s"]


def _read_events(path: Path) -> Events:
    rows = sorted(read_events_csv(path), key=lambda e: e[3])  # the contract's reader, with its checks
    side, event, frame, time_s = list(zip(*rows, strict=True)) or [(), (), (), ()]
    return Events(np.array(side, dtype=object), np.array(event, dtype=object), np.array(frame, dtype=float),
                  np.array(time_s, dtype=float))  # fmt: skip


def _read_cycles(path: Path) -> dict[str, Cycles]:
    header, body = _read_csv(path)
    _require(path, dict.fromkeys(header), ["side", "percent"])
    j = {h: i for i, h in enumerate(header)}
    num = _numeric(path, header, body, skip=("side",))
    side = np.array([r[j["side"]].strip() for r in body], dtype=object)
    dofs = [h[: -len("_mean")] for h in header if h.endswith("_mean")]
    out: dict[str, Cycles] = {}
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
        out[s] = Cycles(
            percent=pick("percent"),
            n_strides=int(np.nanmax(n)) if np.isfinite(n).any() else 0,
            mean={d: pick(f"{d}_mean") for d in dofs},
            sd={d: pick(f"{d}_sd") if f"{d}_sd" in num else nan for d in dofs},
            meas_sd={d: pick(f"{d}_meas_sd") if f"{d}_meas_sd" in num else nan for d in dofs},
        )
    return out


def _overlays(folder: Path) -> dict[str, list[tuple[int, Path]]]:
    found: dict[str, list[tuple[int, Path]]] = {}
    if not folder.is_dir():
        return found
    for p in sorted(folder.iterdir()):
        m = _OVERLAY.match(p.name)
        if m:
            found.setdefault(m["cam"], []).append((int(m["frame"]), p))
    return {c: sorted(v) for c, v in found.items()}


def _trial_name(folder: Path, fit: Mapping[str, Any]) -> str:
    for key in ("trial_name", "name"):
        if isinstance(fit.get(key), str) and fit[key]:
            return fit[key]
    trial = fit.get("trial")
    if isinstance(trial, Mapping) and isinstance(trial.get("name"), str) and trial["name"]:
        return trial["name"]
    if isinstance(trial, str) and trial:
        return Path(trial).name or trial
    return folder.resolve().name


def load_results(folder: str | Path) -> TrialResults:
    """Read a results folder for the report.

    Parameters
    ----------
    folder : path-like
        A results folder written by ``gaitfit analyze`` or ``gaitfit fit-keypoints`` (DESIGN §5).

    Returns
    -------
    TrialResults

    Raises
    ------
    InputError
        The folder does not exist, or a required file (``angles.csv``, ``joints.csv``,
        ``fit.json``) is missing, or any file present is malformed; the message names the file.

    Examples
    --------
    >>> trial = load_results("results-walk01")  # doctest: +SKIP
    >>> trial.angles["knee_flex_l"].max()  # doctest: +SKIP
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: results folder not found")
    for name in ("angles.csv", "joints.csv", "fit.json"):
        if not (folder / name).is_file():
            raise InputError(f"{folder / name}: missing (not a results folder?)")
    cols = _read_angles(folder / "angles.csv")
    fit = _read_json_object(folder / "fit.json")
    joint_names, joints, joint_time = _read_joints(folder / "joints.csv")
    nan = np.full(len(cols["frame"]), np.nan)

    def optional(name: str, reader: Any) -> Any:
        p = folder / name
        return reader(p) if p.is_file() else None

    cameras = None
    if (folder / "cameras.toml").is_file():
        from gaitfit.camera import read_cameras

        cameras = read_cameras(folder / "cameras.toml")
    return TrialResults(
        name=_trial_name(folder, fit),
        folder=folder,
        frame=cols["frame"].astype(int),
        time_s=cols["time_s"],
        phase=cols.get("phase", nan),
        angles={d: cols[d] for d in DOFS},
        angles_sd={d: cols.get(f"{d}_sd", nan) for d in DOFS},
        joint_names=joint_names,
        joints=joints,
        joint_time_s=joint_time,
        fit=fit,
        events=optional("events.csv", _read_events),
        spatiotemporal=optional("spatiotemporal.json", _read_json_object),
        cycles=optional("cycles.csv", _read_cycles),
        scores=optional("scores.json", _read_scores),
        cameras=cameras,
        overlays=_overlays(folder / "overlays"),
    )


def finite(value: Any) -> bool:
    """Whether ``value`` is a finite real number (not bool, not None)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
