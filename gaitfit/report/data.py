"""Reading a results folder (DESIGN §5) for the report.

``angles.csv``, ``joints.csv`` and ``fit.json`` are required; ``events.csv``,
``spatiotemporal.json``, ``cycles.csv``, ``scores.json``, ``cameras.toml`` and ``overlays/`` are
optional (a trial shorter than a stride has no cycles): a missing optional file is ``None`` here and
the report says so in its section. A file that exists but cannot be read is an
:class:`~gaitfit.errors.InputError` naming the file.

Values are kept in the units of the files (degrees, metres), since the report shows them as written.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import load_model
from gaitfit.errors import InputError
from gaitfit.io.results import (
    CycleCurves,
    read_angles_columns,
    read_cycles_csv,
    read_events_csv,
    read_joints_csv,
    read_results_json,
    read_scores_json,
)

__all__ = [
    "ANGLE_DOFS",
    "DOFS",
    "LEG_MODEL",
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
        The optional files, None when absent; ``cycles`` maps side ``l``/``r`` →
        :class:`~gaitfit.io.results.CycleCurves`,
        ``cameras`` camera id → :class:`~gaitfit.camera.Camera`. Every file is read by its reader
        in :mod:`gaitfit.io.results`.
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
    cycles: Mapping[str, CycleCurves] | None = None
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
def _read_events(path: Path) -> Events:
    rows = sorted(read_events_csv(path), key=lambda e: e[3])  # the contract's reader, with its checks
    side, event, frame, time_s = list(zip(*rows, strict=True)) or [(), (), (), ()]
    return Events(np.array(side, dtype=object), np.array(event, dtype=object), np.array(frame, dtype=float),
                  np.array(time_s, dtype=float))  # fmt: skip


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


def load_results(folder: str | os.PathLike[str]) -> TrialResults:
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
    cols = read_angles_columns(folder / "angles.csv", DOFS)
    if not len(cols["frame"]):
        raise InputError(f"{folder / 'angles.csv'}: no frames (only the header)")
    fit = read_results_json(folder / "fit.json")
    joints = read_joints_csv(folder / "joints.csv", names=None)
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
        joint_names=joints["names"],
        joints=joints["joints"],
        joint_time_s=joints["time_s"],
        fit=fit,
        events=optional("events.csv", _read_events),
        spatiotemporal=optional("spatiotemporal.json", read_results_json),
        cycles=optional("cycles.csv", read_cycles_csv),
        scores=optional("scores.json", read_scores_json),
        cameras=cameras,
        overlays=_overlays(folder / "overlays"),
    )


def finite(value: Any) -> TypeGuard[float]:
    """Whether ``value`` is a finite real number (not bool, not None)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
