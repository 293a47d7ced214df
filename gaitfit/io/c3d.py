"""C3D export of a results folder (``trial.c3d``): joint centres, Plug-in-Gait-like angles, events.

The file is written with ezc3d as Vicon Nexus writes Plug-in Gait (PiG) output, so Mokka, Vicon
Nexus/Polygon, btk/pyCGM2 and the event reader of :func:`gaitfit.io.mocap.read_c3d` understand it
(that function's joint-centre part looks for PiG labels such as ``LFEP``/``LASI``, which this file
does not have; :func:`read_results_c3d` reads it back):

- ``POINT`` holds the joint centres (labels ``hip_l knee_l ... toe_r``, DESIGN §5) in the Z-up
  world frame of DESIGN §3, ``POINT:UNITS = "mm"``, then the angle channels (``LHipAngles`` …),
  stored as points (PiG does) and listed in ``POINT:ANGLES``, ``POINT:ANGLE_UNITS = "deg"``.
  A missing value (nan) is written as a c3d gap: coordinates 0 and residual −1; ezc3d and every
  c3d reader turn it back into a gap (nan).
- ``POINT:RATE`` = fps; the header's first frame and ``TRIAL:ACTUAL_START_FIELD`` hold the
  1-based c3d number of the first row, ``first_frame + 1`` for our 0-based frame numbers (the
  header's 16-bit word saturates at 65535; ``ACTUAL_START_FIELD``, two words, does not).
- ``EVENT``: ``USED``, ``CONTEXTS`` ("Left"/"Right"), ``LABELS`` ("Foot Strike"/"Foot Off"),
  ``DESCRIPTIONS``, ``SUBJECTS``, ``TIMES`` (2 × N, float: minutes and seconds), ``ICON_IDS``
  (1 = Foot Strike, 2 = Foot Off, as Nexus) and ``GENERIC_FLAGS`` (0). An event's time is
  (c3d frame number − 1) / rate = our frame / fps = ``time_s`` (DESIGN §3).

Values are 32-bit floats in a c3d file: positions keep about 0.5 µm, angles 1e-5°, event times
about 1e-6 s at 10 s (1e-4 frames).
"""

from __future__ import annotations

import contextlib
import math
import os
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit import __version__
from gaitfit.body import BodyModel
from gaitfit.errors import InputError
from gaitfit.io.c3d_read import load_c3d

__all__ = ["PIG_ANGLE_CHANNELS", "pig_angles", "read_results_c3d", "write_results_c3d"]

#: Angle channels :func:`pig_angles` can produce, in the order they are written.
PIG_ANGLE_CHANNELS = (
    "LPelvisAngles",
    "LHipAngles",
    "LKneeAngles",
    "LAnkleAngles",
    "RPelvisAngles",
    "RHipAngles",
    "RKneeAngles",
    "RAnkleAngles",
)

_SIDES = {"l": "Left", "r": "Right"}
_KINDS = {"heel_strike": "Foot Strike", "toe_off": "Foot Off"}
_ICONS = {"heel_strike": 1, "toe_off": 2}
_DESCRIPTIONS = {
    "heel_strike": "The instant the heel strikes the ground",
    "toe_off": "The instant the toe leaves the ground",
}

#: Net pelvis travel (m) above which the walking direction, not the heading, fixes the progression.
_MIN_TRAVEL_M = 0.3


def _progression_deg(values: Mapping[str, NDArray]) -> float:
    """Direction of progression (deg, a multiple of 90): the lab axis closest to the walking direction.

    As PiG's progression frame: the direction of the pelvis' net travel when it moves at least
    0.3 m, else the circular mean of the heading ``pelvis_rz``.
    """
    tx, ty = values.get("pelvis_tx"), values.get("pelvis_ty")
    if tx is not None and ty is not None:
        ok = np.flatnonzero(np.isfinite(tx) & np.isfinite(ty))
        if ok.size >= 2:
            dx, dy = tx[ok[-1]] - tx[ok[0]], ty[ok[-1]] - ty[ok[0]]
            if math.hypot(dx, dy) >= _MIN_TRAVEL_M:
                return 90.0 * round(math.degrees(math.atan2(dy, dx)) / 90.0)
    rz = np.radians(values["pelvis_rz"])
    rz = rz[np.isfinite(rz)]
    if rz.size == 0:
        return 0.0
    mean = math.degrees(math.atan2(np.sin(rz).mean(), np.cos(rz).mean()))
    return 90.0 * round(mean / 90.0)


def pig_angles(
    model: BodyModel, dof_values_deg: Mapping[str, ArrayLike], *, progression_deg: float | None = None
) -> dict[str, NDArray[np.float64]]:
    """Plug-in-Gait-like angle channels from our DOF values.

    PiG channels are (X, Y, Z) = (sagittal, frontal, transverse), each side in its own clinical
    sense. Each DOF of ``model`` names the channel components it goes to, with their signs
    (:attr:`gaitfit.body.Dof.pig`, from the model file); for the built-in models:

    ======================  ==============================================================
    channel                 X, Y, Z
    ======================  ==============================================================
    ``L/RHipAngles``        ``hip_flex``, ``hip_add``, ``hip_rot`` (internal +; 0 if absent)
    ``L/RKneeAngles``       ``knee_flex``, 0, 0
    ``L/RAnkleAngles``      ``ankle_flex`` (dorsiflexion +), 0, 0
    ``LPelvisAngles``       0, ``pelvis_obliquity``, −ψ
    ``RPelvisAngles``       0, −``pelvis_obliquity``, +ψ
    ======================  ==============================================================

    The heading ``pelvis_rz`` enters as ψ = ``pelvis_rz`` − progression, wrapped to
    [−180°, 180°): the pelvic rotation relative to the direction of progression, as PiG reports
    it (not the absolute heading). Positive ``pelvis_rz`` (counter-clockwise from above) turns the
    right side forwards, hence the signs. Components the model does not have (knee varus, pelvic
    tilt …) are 0: the model holds them at 0. A channel is produced when at least one of its DOFs
    is given; a frame where one of them is nan gives nan in all three components (a c3d gap).

    Parameters
    ----------
    model : BodyModel
        The model the DOFs belong to (their ``pig`` channels); values of other names are ignored.
    dof_values_deg : mapping of str to array_like, shape (F,)
        DOF values by name: rotations in degrees, ``pelvis_tx``/``pelvis_ty`` in metres (only
        used to find the direction of progression).
    progression_deg : float, optional
        Direction of progression in the world frame (deg, 0 = +x, counter-clockwise). By default
        the lab axis closest to the pelvis' net travel (when it moves at least 0.3 m), else to
        the mean heading.

    Returns
    -------
    dict of str to ndarray, shape (F, 3)
        Angle channels in degrees, keys in the order of :data:`PIG_ANGLE_CHANNELS` (then any
        other channel a model names, in model order).

    Raises
    ------
    InputError
        If the arrays are not one-dimensional of one common length.

    Examples
    --------
    >>> from gaitfit.body import load_model
    >>> a = pig_angles(load_model("legs"), {"knee_flex_l": [10.0, 20.0]})
    >>> a["LKneeAngles"].tolist()
    [[10.0, 0.0, 0.0], [20.0, 0.0, 0.0]]
    """
    values = {k: np.asarray(v, dtype=np.float64) for k, v in dof_values_deg.items()}
    lengths = {v.shape for v in values.values()}
    if len(lengths) > 1 or any(len(s) != 1 for s in lengths):
        raise InputError(f"dof_values_deg: need arrays of shape (F,) of one length, got shapes {lengths}")
    if not values:
        return {}
    n = next(iter(lengths))[0]
    out: dict[str, NDArray[np.float64]] = {}
    used: dict[str, list[NDArray]] = {}
    if "pelvis_rz" in values:
        prog = _progression_deg(values) if progression_deg is None else float(progression_deg)
        values["pelvis_rz"] = (values["pelvis_rz"] - prog + 180.0) % 360.0 - 180.0  # ψ
    for dof in model.dofs:
        for p in dof.pig if dof.name in values else ():
            v = p.sign * values[dof.name]
            out.setdefault(p.channel, np.zeros((n, 3)))[:, p.component] = v
            used.setdefault(p.channel, []).append(v)
    for channel, parts in used.items():
        bad = ~np.all(np.isfinite(np.stack(parts)), axis=0)
        out[channel][bad] = np.nan
    order = [*PIG_ANGLE_CHANNELS, *(c for c in out if c not in PIG_ANGLE_CHANNELS)]
    return {c: out[c] for c in order if c in out}


def _check_series(name: str, a: ArrayLike, n: int | None) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(F, 3)"
        raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    return arr


def _check_label(label: str, where: str) -> str:
    s = str(label)
    if not s or len(s) > 64 or any(c.isspace() for c in s) or not s.isascii():
        raise InputError(f"{where}: c3d labels must be non-empty ASCII without spaces, got {s!r}")
    return s


def _int_words(v: int) -> list[int]:
    """A non-negative integer as the two signed 16-bit words c3d uses for frame numbers."""
    lo, hi = v & 0xFFFF, v >> 16
    return [lo - 0x10000 if lo > 0x7FFF else lo, hi]


def int_from_words(words: Any) -> int:
    """The integer in two signed 16-bit c3d words (low, high), as for TRIAL:ACTUAL_START_FIELD."""
    w = [int(x) for x in np.asarray(words).ravel()]
    return (w[0] & 0xFFFF) + ((w[1] << 16) if len(w) > 1 else 0)


def _set(c: Any, group: str, name: str, value: Any, kind: str, description: str = "") -> None:
    """Add a parameter with an explicit c3d type (ezc3d's helper turns int lists into floats)."""
    import ezc3d

    p = ezc3d.ezc3d.Parameter(name, description)
    if kind == "int":
        vals = [int(v) for v in np.asarray(value).ravel()]
        p.set(ezc3d.ezc3d.VecInt(vals), [len(vals)])
    elif kind == "float":
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim == 0:
            arr = arr.reshape(1)
        p.set(ezc3d.ezc3d.VecDouble(arr.ravel(order="F").tolist()), list(arr.shape))
    else:
        strings = [str(s) for s in value]
        p.set(ezc3d.ezc3d.VecString(strings), [len(strings)])
    c["parameters"].add_parameter(group, p)


def write_results_c3d(
    path: str | os.PathLike[str],
    *,
    fps: float,
    first_frame: int,
    joints: Mapping[str, ArrayLike],
    angles: Mapping[str, ArrayLike],
    events: Sequence[tuple[str, str, float, float]] = (),
) -> Path:
    """Write joint centres, angle channels and gait events as a C3D file (atomically).

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.c3d`` file; its folder must exist.
    fps : float
        Frame rate (Hz), ``POINT:RATE``.
    first_frame : int
        Our 0-based frame number of the first row (DESIGN §3); the c3d stores ``first_frame + 1``
        as its 1-based first frame (header and ``TRIAL:ACTUAL_START_FIELD``).
    joints : mapping of str to array_like, shape (F, 3)
        Joint centres in metres, Z-up world frame (DESIGN §3); written in mm. nan = gap.
    angles : mapping of str to array_like, shape (F, 3)
        Angle channels in degrees (see :func:`pig_angles`), stored as points and listed in
        ``POINT:ANGLES``. nan = gap.
    events : sequence of (side, event, frame, time_s)
        ``side`` ``"l"``/``"r"``, ``event`` ``"heel_strike"``/``"toe_off"``, ``frame`` our
        (sub-)frame number and ``time_s = frame / fps``; stored in the ``EVENT`` group.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    InputError
        If the arguments are inconsistent (shapes, labels, rate, an event's side, kind or time),
        or the destination folder does not exist.
    OSError
        If writing fails; the destination is then unchanged.
    """
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps: must be positive, got {fps}")
    if isinstance(first_frame, bool) or int(first_frame) != first_frame or first_frame < 0:
        raise InputError(f"first_frame: must be a non-negative integer, got {first_frame!r}")
    first_frame = int(first_frame)
    n: int | None = None
    labels: list[str] = []
    series: list[NDArray[np.float64]] = []
    for kind, table in (("joints", joints), ("angles", angles)):
        for name, a in table.items():
            arr = _check_series(f"{kind}[{name!r}]", a, n)
            n = arr.shape[0]
            labels.append(_check_label(name, f"{kind}[{name!r}]"))
            series.append(arr * (1e3 if kind == "joints" else 1.0))
    if not labels:
        raise InputError("joints, angles: nothing to write")
    if len(set(labels)) != len(labels):
        raise InputError(f"joints, angles: labels must be unique, got {labels}")
    if n == 0:
        raise InputError("joints, angles: no frames")
    ev = _checked_events(events, fps)

    import ezc3d

    dest = Path(path)
    if not dest.parent.is_dir():
        raise InputError(f"{dest}: folder {dest.parent} does not exist")
    if dest.is_dir():
        raise InputError(f"{dest}: is a folder, cannot write a file there")
    c = ezc3d.c3d()
    data = np.stack(series, axis=1)  # (F, M, 3)
    missing = ~np.all(np.isfinite(data), axis=2)  # (F, M)
    data = np.where(missing[..., None], 0.0, data)
    n_f, n_m = missing.shape
    pts = np.ones((4, n_m, n_f))
    pts[:3] = data.transpose(2, 1, 0)
    residuals = np.where(missing.T, -1.0, 0.0)[None]
    c["parameters"]["POINT"]["RATE"]["value"] = [float(fps)]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": residuals, "camera_masks": np.zeros((7, n_m, n_f), dtype=bool)}
    # ezc3d counts the header's first frame from 0 and stores it + 1 in a 16-bit word; beyond that
    # only TRIAL:ACTUAL_START_FIELD (two words) can hold it, and readers should prefer it anyway.
    c["header"]["points"]["first_frame"] = min(first_frame, 0xFFFE)
    n_j = len(joints)
    _set(c, "POINT", "UNITS", ["mm"], "str")
    descriptions = ["joint centre (gaitfit)"] * n_j + ["angles, deg (gaitfit)"] * (n_m - n_j)
    _set(c, "POINT", "DESCRIPTIONS", descriptions, "str")
    if n_m > n_j:
        _set(c, "POINT", "ANGLES", labels[n_j:], "str", "labels of the angle channels")
    _set(c, "POINT", "ANGLE_UNITS", ["deg"], "str")
    _set(c, "POINT", "X_SCREEN", ["+X"], "str")
    _set(c, "POINT", "Y_SCREEN", ["+Z"], "str")
    _set(c, "TRIAL", "ACTUAL_START_FIELD", _int_words(first_frame + 1), "int")
    _set(c, "TRIAL", "ACTUAL_END_FIELD", _int_words(first_frame + n_f), "int")
    _set(c, "TRIAL", "CAMERA_RATE", [float(fps)], "float")
    _set(c, "MANUFACTURER", "COMPANY", ["gaitfit"], "str")
    _set(c, "MANUFACTURER", "SOFTWARE", ["gaitfit"], "str")
    _set(c, "MANUFACTURER", "VERSION_LABEL", [__version__], "str")
    if ev:
        _set_events(c, ev)
    _write_atomically(c, dest)
    return dest


def _checked_events(
    events: Sequence[tuple[str, str, float, float]], fps: float
) -> list[tuple[float, str, str]]:
    """``events`` checked (side, kind, finite, ``time_s = frame / fps``) as (time_s, side, kind), by time."""
    ev = []
    for i, e in enumerate(events):
        try:
            side, kind, frame, time_s = e
            frame, time_s = float(frame), float(time_s)
        except (TypeError, ValueError):
            raise InputError(f"events[{i}]: expected (side, event, frame, time_s), got {e!r}") from None
        if side not in _SIDES or kind not in _KINDS:
            raise InputError(f"events[{i}]: side must be 'l'/'r', event 'heel_strike'/'toe_off'; got {e!r}")
        if not (math.isfinite(frame) and math.isfinite(time_s)):
            raise InputError(f"events[{i}]: frame and time_s must be finite, got {e!r}")
        if abs(time_s - frame / fps) > 1e-6 * max(1.0, abs(time_s)):
            raise InputError(f"events[{i}]: time_s {time_s} is not frame / fps = {frame / fps}")
        ev.append((frame / fps, side, kind))
    return sorted(ev)


def _set_events(c: Any, ev: Sequence[tuple[float, str, str]]) -> None:
    """The ``EVENT`` group as Nexus writes it, from (time_s, side, kind) sorted by time."""
    t = np.array([e[0] for e in ev])
    minutes = np.floor(t / 60.0)
    _set(c, "EVENT", "USED", [len(ev)], "int")
    _set(c, "EVENT", "CONTEXTS", [_SIDES[e[1]] for e in ev], "str")
    _set(c, "EVENT", "LABELS", [_KINDS[e[2]] for e in ev], "str")
    _set(c, "EVENT", "DESCRIPTIONS", [_DESCRIPTIONS[e[2]] for e in ev], "str")
    _set(c, "EVENT", "SUBJECTS", [""] * len(ev), "str")
    _set(c, "EVENT", "TIMES", np.stack([minutes, t - 60.0 * minutes]), "float")
    _set(c, "EVENT", "ICON_IDS", [_ICONS[e[2]] for e in ev], "int")
    _set(c, "EVENT", "GENERIC_FLAGS", [0] * len(ev), "int")


def _write_atomically(c: Any, dest: Path) -> None:
    """Write the ezc3d object ``c`` to ``dest``; on failure ``dest`` is unchanged.

    ezc3d writes to a file name (appending ".c3d" to any other suffix): a temporary .c3d next to
    the destination is written, flushed to disk, then renamed over the destination.
    """
    tmp = dest.parent / f".{dest.name}.{secrets.token_hex(6)}.tmp.c3d"
    try:
        try:
            c.write(str(tmp))
        except (RuntimeError, ValueError, TypeError) as exc:
            raise OSError(f"{dest}: ezc3d could not write the file ({exc})") from None
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def read_results_c3d(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a C3D written by :func:`write_results_c3d` (or any c3d with points and events).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.c3d`` file.

    Returns
    -------
    dict
        ``fps`` (float, Hz); ``first_frame`` (int, our 0-based number of the first row:
        ``TRIAL:ACTUAL_START_FIELD − 1``, else the header's first frame); ``joints`` (dict label →
        ndarray (F, 3), metres, every point not listed in ``POINT:ANGLES``); ``angles`` (dict label
        → ndarray (F, 3), degrees); ``events`` (list of (side, event, frame, time_s) sorted by
        time, ``frame = time_s · fps`` recomputed from the stored time, in our frame numbers).
        Gaps are nan.

    Raises
    ------
    InputError
        If the file is missing or not a readable c3d, or ``POINT:RATE``/``POINT:UNITS`` are
        unusable; one line naming the file.
    """
    p = Path(path)
    c = load_c3d(p)  # in a child process: a damaged file can crash ezc3d
    params = c["parameters"]

    def get(group: str, name: str) -> Any:
        try:
            return params[group][name]["value"]
        except (KeyError, TypeError):
            return None

    rate = get("POINT", "RATE")
    fps = float(np.asarray(rate, dtype=float).ravel()[0]) if rate is not None and np.size(rate) else math.nan
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"{p}: POINT:RATE missing or not positive")
    units = get("POINT", "UNITS")
    unit = str(units[0]).strip().lower() if units else "mm"
    to_m = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(unit)
    if to_m is None:
        raise InputError(f"{p}: unknown POINT:UNITS {unit!r} (expected mm, cm or m)")
    start = get("TRIAL", "ACTUAL_START_FIELD")
    if start is not None and np.size(start):
        first_frame = int_from_words(start) - 1
    else:
        first_frame = int(c["header"]["points"]["first_frame"])
    labels = [str(s).strip() for s in (get("POINT", "LABELS") or [])]
    angle_labels = {str(s).strip() for s in (get("POINT", "ANGLES") or [])} - {""}
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, M, F), gaps already nan
    joints: dict[str, NDArray] = {}
    angles: dict[str, NDArray] = {}
    for i, label in enumerate(labels[: pts.shape[1]]):
        xyz = pts[:3, i, :].T.copy()
        if label in angle_labels:
            angles[label] = xyz
        else:
            joints[label] = xyz * to_m
    events = []
    times, contexts, ev_labels = get("EVENT", "TIMES"), get("EVENT", "CONTEXTS"), get("EVENT", "LABELS")
    if times is not None and contexts and ev_labels:
        t = np.asarray(times, dtype=np.float64)
        t = t[0] * 60.0 + t[1] if t.ndim == 2 else t.ravel()
        sides = {v.lower(): k for k, v in _SIDES.items()}
        kinds = {v.lower(): k for k, v in _KINDS.items()}
        for ctx, lab, ti in zip(contexts, ev_labels, t, strict=False):
            side, kind = sides.get(str(ctx).strip().lower()), kinds.get(str(lab).strip().lower())
            if side is not None and kind is not None:
                events.append((side, kind, float(ti * fps), float(ti)))
        events.sort(key=lambda e: e[3])
    return {"fps": fps, "first_frame": first_frame, "joints": joints, "angles": angles, "events": events}
