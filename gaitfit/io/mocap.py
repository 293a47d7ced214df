"""Motion-capture readers: named joint-centre trajectories from c3d, CMU asf/amc, bvh and trc.

Every reader returns a :class:`JointTrajectories` in the *file's own axes* (Y or Z up, any
walking direction), converted to metres. The joints are those of DESIGN §5 ``joints.csv``:
``hip_l knee_l ankle_l heel_l toe_l`` and the same with ``_r``. Their meaning per format:

- **c3d** (Plug-in Gait / CGM): hip = ``LFEP`` (proximal point of the femur frame, which PiG puts
  at the hip-joint centre), knee = ``LFEO``, ankle = ``LTIO`` (segment origins = distal joint
  centres), heel = ``LHEE``, toe = ``LTOE`` (markers). Without the PiG outputs the joint centres
  come from the markers: hip by Harrington et al. (2007) from LASI/RASI and SACR (or LPSI/RPSI),
  knee and ankle by offsetting LKNE/LANK medially by half a default joint width.
- **asf/amc** (CMU / Acclaim): forward kinematics of the ASF skeleton driven by the AMC angles;
  hip = start of ``lfemur``, knee = end of ``lfemur``, ankle = end of ``ltibia``, toe = end of
  ``lfoot``; there is no heel joint (heel = nan).
- **bvh**: forward kinematics of the hierarchy; joints found by common names (LeftUpLeg/LeftHip,
  LeftLeg/LeftKnee, LeftFoot/LeftAnkle, LeftToeBase/LeftToe).
- **trc** (OpenSim / Pose2Sim): joint centres found by common names (LHip/LHJC, LKnee/LKJC,
  LAnkle/LAJC, LHeel/LHEE, LBigToe/LTOE, also with ``R``/``Right``/``Left`` prefixes); or, when the
  file has the pelvis markers (L.ASIS/LASI, R.ASIS, S2/SACR or both PSIS), anatomical markers,
  turned into joint centres by the c3d marker rules above (docs/formats.md).

The syntax and forward kinematics of the two skeleton formats (bvh, asf/amc) are in
:mod:`gaitfit.io.skeleton_motion`; the marker rules in :mod:`gaitfit.io.markers`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError
from gaitfit.io.c3d import int_from_words
from gaitfit.io.markers import joints_from_markers, side_match, trc_joints
from gaitfit.io.skeleton_motion import acclaim_bone_positions, bvh_joint_positions
from gaitfit.io.trc import read_trc

__all__ = [
    "JOINT_NAMES",
    "JointTrajectories",
    "RecordedEvent",
    "read_asf_amc",
    "read_bvh",
    "read_c3d",
    "read_joints",
    "read_trc_joints",
]

JOINT_NAMES = (
    "hip_l", "knee_l", "ankle_l", "heel_l", "toe_l",
    "hip_r", "knee_r", "ankle_r", "heel_r", "toe_r",
)  # fmt: skip

_UNIT_TO_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0}


@dataclass(frozen=True)
class RecordedEvent:
    """A gait event stored in a recording (c3d EVENT parameters).

    Attributes
    ----------
    side : str
        ``"l"`` or ``"r"``.
    event : str
        ``"heel_strike"`` (c3d "Foot Strike") or ``"toe_off"`` ("Foot Off").
    frame : float
        Frame index counted from the first frame of the recording's data (0-based).
    time_s : float
        ``frame / fps``.
    """

    side: str
    event: str
    frame: float
    time_s: float


@dataclass(frozen=True)
class JointTrajectories:
    """Joint-centre trajectories of a recording, in the file's axes.

    Attributes
    ----------
    fps : float
        Frame rate (Hz).
    names : tuple of str
        Joint names (:data:`JOINT_NAMES`).
    points : ndarray, shape (F, J, 3)
        Positions in metres, file axes; nan where missing.
    source : str
        The file read.
    up_hint : int or None
        Index (0, 1, 2) of the file's vertical axis when the format fixes it (asf/amc, bvh:
        Y up), else None (detect it from the data).
    events : list of RecordedEvent or None
        Gait events stored in the file (c3d only), frames relative to the first data frame.
    angles : dict
        Reference joint angles stored in the file, name → ndarray (F, 3), degrees (c3d:
        ``LKneeAngles`` …; asf/amc: ``knee_l``/``knee_r`` with the AMC tibia rx in column 0).
    height_m : float or None
        Subject height when the file records it (c3d PROCESSING:Height).
    """

    fps: float
    names: tuple[str, ...]
    points: NDArray
    source: str
    up_hint: int | None = None
    events: list[RecordedEvent] | None = None
    angles: dict[str, NDArray] = field(default_factory=dict)
    height_m: float | None = None

    def joint(self, name: str) -> NDArray:
        """Trajectory of one joint, shape (F, 3), metres."""
        return self.points[:, self.names.index(name)]


def _fail(path: str | os.PathLike[str], problem: str) -> InputError:
    return InputError(f"{path}: {problem}")


# ---------------------------------------------------------------------------------------------
# c3d


def _c3d_param(params: dict[str, Any], group: str, name: str) -> Any:
    """Parameter ``group:name``'s value in an ezc3d file (a list or array, as ezc3d has it), or None."""
    try:
        return params[group][name]["value"]
    except (KeyError, TypeError):
        return None


def read_c3d(path: str | os.PathLike[str]) -> JointTrajectories:
    """Read Plug-in Gait / CGM joint centres, heel and toe markers, angles and events of a c3d.

    Parameters
    ----------
    path : str or path-like
        The ``.c3d`` file.

    Returns
    -------
    JointTrajectories

    Raises
    ------
    InputError
        If the file cannot be read or lacks the markers needed (the message names them).
    """
    from gaitfit.io.c3d_read import load_c3d

    c = load_c3d(path)  # in a child process: a damaged file can crash ezc3d
    p = c["parameters"]
    labels = [str(s).strip() for s in (_c3d_param(p, "POINT", "LABELS") or [])]
    rate = _c3d_param(p, "POINT", "RATE")
    fps = float(np.asarray(rate).ravel()[0]) if rate is not None else float("nan")
    if not fps > 0:
        raise _fail(path, "POINT:RATE missing or not positive")
    units = _c3d_param(p, "POINT", "UNITS")
    unit = str(units[0]).strip().lower() if units else "mm"
    scale = _UNIT_TO_M.get(unit)
    if scale is None:
        raise _fail(path, f"unknown POINT:UNITS {unit!r}")
    data = np.asarray(c["data"]["points"], dtype=float)  # (4, M, F)
    n_frames = data.shape[2]
    if n_frames == 0:
        raise _fail(path, "no frames")
    index = {name: i for i, name in enumerate(labels)}

    def get(name: str) -> NDArray:
        xyz = data[:3, index[name], :].T.copy()
        xyz[np.all(xyz == 0.0, axis=1)] = np.nan  # c3d writers mark gaps with zeros
        return xyz * scale

    out: dict[str, NDArray] = {}
    pig = all(f"{S}{n}" in index for S in "LR" for n in ("FEP", "FEO", "TIO"))
    for s, S in (("l", "L"), ("r", "R")):
        missing = [n for n in (f"{S}HEE", f"{S}TOE") if n not in index]
        if not pig:
            back = ["SACR"] if "SACR" in index else ["LPSI", "RPSI"]
            missing += [n for n in ["LASI", "RASI", f"{S}KNE", f"{S}ANK", *back] if n not in index]
        if missing:
            raise _fail(
                path,
                "missing markers "
                + ", ".join(sorted(set(missing)))
                + f" (needs {S}FEP/{S}FEO/{S}TIO or LASI/RASI/SACR/{S}KNE/{S}ANK, and {S}HEE/{S}TOE)",
            )
        out[f"heel_{s}"], out[f"toe_{s}"] = get(f"{S}HEE"), get(f"{S}TOE")
        if pig:
            out[f"hip_{s}"], out[f"knee_{s}"], out[f"ankle_{s}"] = (
                get(f"{S}FEP"), get(f"{S}FEO"), get(f"{S}TIO"))  # fmt: skip
    if not pig:
        sacr = get("SACR") if "SACR" in index else 0.5 * (get("LPSI") + get("RPSI"))
        markers = {"lasi": get("LASI"), "rasi": get("RASI"), "sacr": sacr}
        for s, S in (("l", "L"), ("r", "R")):
            markers[f"knee_{s}"], markers[f"ankle_{s}"] = get(f"{S}KNE"), get(f"{S}ANK")
        out.update(joints_from_markers(markers))
    points = np.stack([out[n] for n in JOINT_NAMES], axis=1)
    angles = {n: data[:3, index[n], :].T.copy() for n in labels if n.endswith("Angles") and n in index}
    events = _c3d_events(p, fps)
    h = _c3d_param(p, "PROCESSING", "Height")
    height = float(np.asarray(h).ravel()[0]) * 1e-3 if h is not None and np.size(h) else None
    return JointTrajectories(fps, JOINT_NAMES, points, str(path), None, events, angles,
                             height if height and height > 0.5 else None)  # fmt: skip


def _c3d_events(p: dict, fps: float) -> list[RecordedEvent] | None:
    labels = _c3d_param(p, "EVENT", "LABELS")
    times = _c3d_param(p, "EVENT", "TIMES")
    contexts = _c3d_param(p, "EVENT", "CONTEXTS")
    if not labels or times is None or contexts is None:
        return None
    t = np.asarray(times, dtype=float)
    t = t[0] * 60.0 + t[1] if t.ndim == 2 else t.ravel()  # (minutes, seconds)
    first = _c3d_param(p, "TRIAL", "ACTUAL_START_FIELD")  # two signed 16-bit words: low, high
    first_frame = float(int_from_words(first)) if first is not None else 1.0
    kinds = {"foot strike": "heel_strike", "foot off": "toe_off"}
    out = []
    for lab, ctx, ti in zip(labels, contexts, t, strict=False):
        kind = kinds.get(str(lab).strip().lower())
        side = {"left": "l", "right": "r"}.get(str(ctx).strip().lower())
        if kind is None or side is None:
            continue
        frame = ti * fps - (first_frame - 1.0)
        out.append(RecordedEvent(side, kind, float(frame), float(frame / fps)))
    out.sort(key=lambda e: e.frame)
    return out


# ---------------------------------------------------------------------------------------------
# CMU / Acclaim asf + amc, BVH (the files' kinematics in :mod:`gaitfit.io.skeleton_motion`)


def read_asf_amc(
    asf: str | os.PathLike[str], amc: str | os.PathLike[str], fps: float = 120.0
) -> JointTrajectories:
    """Joint positions of a CMU / Acclaim recording by forward kinematics of the ASF skeleton.

    Parameters
    ----------
    asf : path
        Skeleton (bone directions, lengths, axes, DOFs); CMU ``length 0.45`` means a file unit is
        1/0.45 inch.
    amc : path
        Motion (root translation and rotation, bone angles per frame, degrees).
    fps : float, default 120
        Frame rate; AMC files do not store it (CMU: 120 Hz).

    Returns
    -------
    JointTrajectories
        Y up (``up_hint=1``); heels are nan; ``angles['knee_l'][:, 0]`` is the AMC ``ltibia`` rx.
    """
    asf, amc = Path(asf), Path(amc)
    start, pos, motion = acclaim_bone_positions(asf, amc)
    F = motion["root"].shape[0]
    need = [f"{s}{b}" for s in "lr" for b in ("femur", "tibia", "foot")]
    missing = [n for n in need if n not in pos]
    if missing:
        raise _fail(asf, "missing bones " + ", ".join(missing))
    nan = np.full((F, 3), np.nan)
    cols = []
    for s in "lr":
        cols += [start[f"{s}femur"], pos[f"{s}femur"], pos[f"{s}tibia"], nan, pos[f"{s}foot"]]
    angles = {}
    for s in "lr":
        tib = motion.get(f"{s}tibia")
        a = np.zeros((F, 3))
        if tib is not None and tib.shape[1]:
            a[:, 0] = tib[:, 0]
        angles[f"knee_{s}"] = a
    return JointTrajectories(float(fps), JOINT_NAMES, np.stack(cols, axis=1), str(amc), 1, None, angles)


_BVH_NAMES = {
    "hip": ("upleg", "hip", "thigh", "femur"),
    "knee": ("leg", "knee", "shin", "calf", "tibia"),
    "ankle": ("foot", "ankle"),
    "toe": ("toebase", "toe", "toes"),
}


def _find_joint(names: Sequence[str], side: str, kind: str, path: Path) -> int:
    for word in _BVH_NAMES[kind]:  # most specific first
        for i, n in enumerate(names):
            if side_match(n, side, (word,)):
                return i
    raise _fail(path, f"no {'left' if side == 'l' else 'right'} {kind} joint among {list(names)}")


def read_bvh(path: str | os.PathLike[str]) -> JointTrajectories:
    """Joint positions of a BVH file by forward kinematics of its hierarchy.

    Units are guessed from the skeleton size (leg longer than 10 units → cm, > 100 → mm). The
    up axis is Y (BVH convention, ``up_hint=1``); heels are nan; toes are the toe joints, or the
    foot's end site.

    Raises
    ------
    InputError
        Unreadable file, malformed hierarchy or motion, or missing leg joints.
    """
    path = Path(path)
    names, parents, pos, dt = bvh_joint_positions(path)
    n_frames = len(pos)
    cols = []
    for s in "lr":
        hip, knee, ankle = (_find_joint(names, s, k, path) for k in ("hip", "knee", "ankle"))
        try:
            toe = _find_joint(names, s, "toe", path)
        except InputError:
            ends = [k for k, p in enumerate(parents) if p == ankle]
            if not ends:
                raise
            toe = ends[0]
        nan = np.full((n_frames, 3), np.nan)
        cols += [pos[:, hip], pos[:, knee], pos[:, ankle], nan, pos[:, toe]]
    pts = np.stack(cols, axis=1)
    legs = np.linalg.norm(pts[:, 0] - pts[:, 2], axis=-1)
    if not np.isfinite(legs).any():
        raise _fail(path, "no frame in which the hip and the ankle are numbers")
    leg = np.nanmedian(legs)
    scale = 1e-3 if leg > 100 else (1e-2 if leg > 10 else 1.0)
    return JointTrajectories(1.0 / dt, JOINT_NAMES, pts * scale, str(path), 1, None, {})


# ---------------------------------------------------------------------------------------------
# TRC

def read_trc_joints(path: str | os.PathLike[str]) -> JointTrajectories:
    """Joint centres from a ``.trc`` marker file (found by name: :func:`gaitfit.io.markers.trc_joints`).

    Two kinds of file: joint centres (Pose2Sim, OpenSim: ``LHip``/``LHJC``, ``LKnee``, ``LAnkle``,
    ``LHeel``, ``LBigToe``) taken as they are; or, when it has the pelvis markers (``L.ASIS``/``LASI``,
    ``R.ASIS``, and ``S2``/``SACR`` or both PSIS), a lab's anatomical markers, from which the joint
    centres follow by the rules of a Plug-in-Gait c3d without its outputs; heel and toe markers as
    they are.

    Raises
    ------
    InputError
        Unreadable file, or the needed markers are missing (named in the message).
    """
    trc = read_trc(path)
    joints, missing, anatomical = trc_joints(trc.markers, trc.points)
    if anatomical and missing:
        raise _fail(path, "has the pelvis markers of an anatomical set but not " + ", ".join(missing))
    hard = [m for m in missing if not m.endswith("Heel")]
    if hard:
        raise _fail(path, "missing markers " + ", ".join(hard)
                    + " (joint centres such as LHip/LKnee/LAnkle/LBigToe, or the anatomical markers "
                    "L.ASIS R.ASIS S2 L.Knee L.Ankle L.Heel L.Toe …)")  # fmt: skip
    points = np.stack([joints[n] for n in JOINT_NAMES], axis=1)
    return JointTrajectories(float(trc.rate_hz), JOINT_NAMES, points, str(path))


# ---------------------------------------------------------------------------------------------


def read_joints(path: str | os.PathLike[str], *, fps: float | None = None) -> JointTrajectories:
    """Read joint-centre trajectories from any supported motion file.

    Parameters
    ----------
    path : path
        ``.c3d``, ``.trc``, ``.bvh``, ``.amc`` (with exactly one ``.asf`` beside it, or the other
        way round), or a folder holding one ``.amc`` and one ``.asf``.
    fps : float, optional
        Frame rate for formats that do not store it (asf/amc: 120 Hz default).

    Returns
    -------
    JointTrajectories

    Raises
    ------
    InputError
        Unknown format, unreadable file or missing joints; the message names the file.
    """
    traj = _read_joints(Path(path), fps)
    bad = np.isinf(traj.points) | (np.abs(np.nan_to_num(traj.points)) > 1e3)
    if bad.any():  # e.g. a bone 1e30 long, or values of 1e300
        f, j, _ = np.argwhere(bad)[0]
        raise _fail(path, f"{traj.names[j]} is {traj.points[f, j].tolist()} m in frame {f}: not a position "
                          "in a lab (a damaged file?)")  # fmt: skip
    if not np.isfinite(traj.points).any():
        raise _fail(path, "no joint position in any frame")
    if not (math.isfinite(traj.fps) and 0 < traj.fps <= 1e4):
        raise _fail(path, f"frame rate {traj.fps} Hz is not one of a recording")
    return traj


def _read_joints(p: Path, fps: float | None) -> JointTrajectories:
    path = p
    suffix = p.suffix.lower()
    if p.is_dir() or suffix in (".amc", ".asf"):
        folder = p if p.is_dir() else p.parent
        amcs = [p] if suffix == ".amc" else sorted(folder.glob("*.amc"))
        asfs = [p] if suffix == ".asf" else sorted(folder.glob("*.asf"))
        if len(amcs) != 1 or len(asfs) != 1:
            raise _fail(path, f"needs exactly one .amc and one .asf in {folder} "
                              f"(found {len(amcs)} and {len(asfs)})")  # fmt: skip
        if not amcs[0].is_file():
            raise _fail(amcs[0], "no such file")
        return read_asf_amc(asfs[0], amcs[0], fps or 120.0)
    if not p.is_file():
        raise _fail(path, "no such file")
    if suffix == ".c3d":
        return read_c3d(p)
    if suffix == ".trc":
        return read_trc_joints(p)
    if suffix == ".bvh":
        return read_bvh(p)
    raise _fail(path, f"unknown motion format {suffix!r} (use .c3d, .trc, .bvh or .asf/.amc)")
