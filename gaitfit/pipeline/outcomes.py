"""Gait outcomes of a fitted trial: events, spatio-temporal parameters, cycles, scores, exports.

Everything here is computed from what a results folder holds (``angles.csv``, ``joints.csv``,
``fit.json``), so :func:`outcomes_from_results` re-derives it for any folder, and
:func:`write_outcomes` is what ``gaitfit analyze`` calls on its staged results. See
docs/gait-outcomes.md.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, load_model
from gaitfit.errors import InputError
from gaitfit.gait.cycles import Cycles, normalise
from gaitfit.gait.events import Event, detect_events, phase_consistency, spatiotemporal
from gaitfit.gait.normative import gait_profile_score, load_normative, speed_class
from gaitfit.io.results import (
    JOINT_NAMES,
    read_angles_csv,
    read_joints_csv,
    read_results_json,
    write_cycles_csv,
    write_events_csv,
    write_json,
)

log = logging.getLogger(__name__)

__all__ = ["OUTCOME_FILES", "Outcomes", "compute_outcomes", "outcomes_from_results", "write_outcomes"]

OUTCOME_FILES = ("events.csv", "spatiotemporal.json", "cycles.csv", "scores.json")


@dataclass
class Outcomes:
    """What :func:`compute_outcomes` derives; ``scores`` is None without normative data or strides."""

    events: list[Event]
    event_info: dict
    spatiotemporal: dict
    cycles: dict[str, Cycles]
    scores: dict | None
    dof_names: list[str] = field(default_factory=list)
    dof_units: list[float] = field(default_factory=list)


def compute_outcomes(
    model: BodyModel,
    lengths: NDArray,
    frames: NDArray,
    fps: float,
    x: NDArray,
    sd: NDArray,
    phase: NDArray | None,
    joints: NDArray,
    joint_names: Sequence[str] = JOINT_NAMES,
    normative_path: str | os.PathLike[str] | None = None,
) -> Outcomes:
    """Events, spatio-temporal parameters, cycle-normalised curves and Gait Profile Scores.

    Parameters
    ----------
    model : BodyModel
        The fitted model (DOF names and kinds).
    lengths : ndarray, shape (n_lengths,)
        Segment lengths (m); the leg length thigh + shank + ankle height picks the speed class.
    frames : ndarray of int, shape (F,)
    fps : float
    x, sd : ndarray, shape (F, n_dof)
        States and σ̂ (SI units; nan rows for frames without a fit).
    phase : ndarray, shape (F,), or None
        Gait phase θ_t of the motion model (None or nan without it).
    joints : ndarray, shape (F, J, 3)
    joint_names : sequence of str
    normative_path : path-like, optional
        Normative file (default: :func:`gaitfit.gait.normative.find_normative`).
    """
    events, info = detect_events(joints, joint_names, fps)
    f0 = int(frames[0]) if len(frames) else 0
    events = [(s, e, f + f0, (f + f0) / fps) for s, e, f, _ in events]
    st = spatiotemporal([(s, e, f - f0, t) for s, e, f, t in events], joints, joint_names, fps)
    info["phase_consistency"] = phase_consistency(events, frames, phase) if phase is not None else None
    st["events_method"] = info["method"]
    scale = model.to_file
    cycles = {
        s: normalise(x * scale, sd * scale, [e[2] for e in events if e[0] == s and e[1] == "heel_strike"], s,
                     frames)
        for s in "lr"
    }
    scores = None
    normative = load_normative(normative_path)
    leg = sum(float(lengths[model.length_index(n)]) for n in ("thigh", "shank", "ankle_height")
              if n in model.length_names)
    if normative is not None and np.isfinite(st["speed_m_s"]) and leg > 0:
        cls, v_hat = speed_class(st["speed_m_s"], leg)
        curves = {
            d: (c.percent, c.mean[:, model.dof_index(d)])
            for s, c in cycles.items() if c.n_strides for d in model.dof_names if d.endswith(f"_{s}")
        }
        if curves:
            scores = {"normative": normative.name, "normative_file": str(normative.path), "speed_class": cls,
                      "dimensionless_speed": v_hat, "leg_length_m": leg,
                      **gait_profile_score(curves, normative, cls)}
    elif normative is None:
        log.info("no normative data found: no Gait Profile Score (set GAITFIT_NORMATIVE)")
    return Outcomes(events, info, st, cycles, scores, list(model.dof_names), list(scale))


def write_outcomes(folder: str | os.PathLike[str], outcomes: Outcomes) -> list[Path]:
    """Write events.csv, spatiotemporal.json, cycles.csv (and scores.json when there are scores).

    Each file is written atomically; a scores.json of an earlier run is removed when this one has
    none, so the folder never mixes two analyses. Returns the paths written.
    """
    folder = Path(folder)
    write_events_csv(folder / "events.csv", outcomes.events)
    out = [folder / "events.csv"]
    st = dict(outcomes.spatiotemporal)
    st["events"] = outcomes.event_info
    write_json(folder / "spatiotemporal.json", st)
    out.append(folder / "spatiotemporal.json")
    write_cycles_csv(folder / "cycles.csv", outcomes.cycles, outcomes.dof_names)
    out.append(folder / "cycles.csv")
    if outcomes.scores is not None:
        write_json(folder / "scores.json", outcomes.scores)
        out.append(folder / "scores.json")
    elif (folder / "scores.json").exists():
        (folder / "scores.json").unlink()
    return out


def outcomes_from_results(folder: str | os.PathLike[str], normative_path: str | None = None) -> Outcomes:
    """Re-derive the outcomes of a results folder from its angles.csv, joints.csv and fit.json."""
    folder = Path(folder)
    for name in ("angles.csv", "joints.csv", "fit.json"):
        if not (folder / name).is_file():
            raise InputError(f"{folder / name}: missing (not a gaitfit results folder)")
    fit = read_results_json(folder / "fit.json")
    model = load_model("legs")
    try:
        fps = float(fit["fps"])
        lengths = np.array([float(fit["segment_lengths_m"][n]["value"]) for n in model.length_names])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{folder / 'fit.json'}: lacks fps or segment_lengths_m ({exc})") from exc
    a = read_angles_csv(folder / "angles.csv", model)
    j = read_joints_csv(folder / "joints.csv")
    return compute_outcomes(model, lengths, a["frame"], fps, a["x"], a["sd"], a["phase"], j["joints"],
                            normative_path=normative_path)
