"""BVH export of the fitted skeleton (``trial.bvh``) and reading its channels back into DOF values.

The hierarchy is derived from the :class:`~gaitfit.body.BodyModel`: one BVH joint per bone, in
depth-first order from the root bone, each joint's ``OFFSET`` being the bone's constant
translation (segment lengths) in its parent's frame and its channels the bone's driven
operations, in the model's order. For the ``legs`` model::

    ROOT Hips            pelvis   Xposition Yposition Zposition  Yrotation (pelvis_rz) + 2 zero
      JOINT LeftUpLeg    thigh_l  Zrotation (−hip_add_l) Xrotation (−hip_flex_l) Yrotation (0)
        JOINT LeftLeg    shank_l  Xrotation (knee_flex_l) + 2 zero channels
          JOINT LeftFoot foot_l   Xrotation (−ankle_flex_l) + 2 zero channels
            End Site              the toe landmark (on the sole, 0.75·foot ahead of the ankle)
      JOINT RightUpLeg   thigh_r  Zrotation (hip_add_r) Xrotation (−hip_flex_r) Yrotation (0) …

**Axes and units.** BVH readers (Blender, MotionBuilder, most tools) expect Y up, so the file uses
the same Y-up axes as our ``.trc``: ``(X, Y, Z)_bvh = (y, z, x)_world`` (a cyclic permutation, a
proper rotation): X = the subject's left at heading 0, Y = up, Z = the walking direction at
heading 0 (+x of the world). A model rotation about world x, y, z becomes a BVH ``Zrotation``,
``Xrotation``, ``Yrotation`` by the same angle. Lengths are in **centimetres**, the common BVH
unit (Blender's importer scales by 0.01 for metres; :func:`gaitfit.io.mocap.read_bvh` detects it).

**Channel values** are the model's raw elementary rotations (``sign · dof`` in degrees, e.g.
``−hip_flex_l`` for the left hip's Xrotation), so BVH forward kinematics (``T = offset · R₁ · R₂
…`` in channel order, child offsets rotated by the parent) reproduces the model's bone frames
exactly. Each joint has exactly three rotation channels (MotionBuilder expects that): the axes the
bone does not rotate about are appended with a constant 0; constant rotations of the model
(``value``) are channels with a constant value. Root (and any bone driven by DOF translations):
``Xposition Yposition Zposition`` first, ``OFFSET 0 0 0``.

Models that BVH cannot express are refused with an :class:`~gaitfit.errors.InputError`: a
translation after a rotation within one bone, scaling operations, two rotations about one axis in
a bone, two DOF translations along one axis, DOF and length translations in the same bone, or
more than one root bone.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, Operation
from gaitfit.body.kinematics import landmark_local
from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text

__all__ = ["BVH_JOINT_NAMES", "read_bvh_angles", "write_bvh"]

#: BVH joint names of the bones of the built-in models (other bones keep their own name).
BVH_JOINT_NAMES = {
    "pelvis": "Hips",
    "thigh_l": "LeftUpLeg",
    "shank_l": "LeftLeg",
    "foot_l": "LeftFoot",
    "thigh_r": "RightUpLeg",
    "shank_r": "RightLeg",
    "foot_r": "RightFoot",
    "trunk": "Spine",
    "head": "Head",
    "upper_arm_l": "LeftArm",
    "forearm_l": "LeftForeArm",
    "hand_l": "LeftHand",
    "upper_arm_r": "RightArm",
    "forearm_r": "RightForeArm",
    "hand_r": "RightHand",
}

#: World axis → BVH axis index: (X, Y, Z)_bvh = (y, z, x)_world.
_TO_BVH = {"x": 2, "y": 0, "z": 1}
_CM_PER_M = 100.0


@dataclass(frozen=True)
class _Channel:
    """One BVH channel: value = scale · (const + sign · x[dof]) (cm or deg)."""

    name: str  # "Xposition" … "Zrotation"
    dof: int | None
    sign: float
    const: float  # m or rad


@dataclass(frozen=True)
class _Joint:
    name: str
    bone: str
    parent: int  # index into the joint list, −1 for the root
    channels: tuple[_Channel, ...]
    offset_ops: tuple[Operation, ...]  # operations giving the OFFSET (constant translations)
    leaf: bool


def _fail_model(model: BodyModel, bone: str, problem: str) -> InputError:
    return InputError(f"model {model.name!r}: bone {bone!r}: {problem}; it cannot be written as BVH")


def _split_ops(model: BodyModel, bone_name: str) -> tuple[tuple[Operation, ...], tuple[Operation, ...]]:
    """A bone's leading translations and the rotations after them; anything else is refused."""
    ops = model.bone(bone_name).ops
    k = 0
    while k < len(ops) and ops[k].op in ("tx", "ty", "tz"):
        k += 1
    trans, rots = ops[:k], ops[k:]
    for op in rots:
        if op.op not in ("rx", "ry", "rz"):
            what = "a translation after a rotation" if op.op.startswith("t") else f"operation {op.op!r}"
            raise _fail_model(model, bone_name, f"has {what}")
    return trans, rots


def _position_channels(model: BodyModel, bone_name: str, driven: list[Operation]) -> list[_Channel]:
    """``Xposition Yposition Zposition`` of a bone's DOF translations (none along an axis: 0)."""
    by_axis: dict[int, list[tuple[str, float]]] = {0: [], 1: [], 2: []}  # (DOF, sign) per BVH axis
    for op in driven:
        if op.dof is not None:
            by_axis[_TO_BVH[op.op[1]]].append((op.dof, op.sign))
    channels: list[_Channel] = []
    for axis in range(3):
        if len(by_axis[axis]) > 1:
            raise _fail_model(model, bone_name, "has two DOF translations along one axis")
        name = f"{'XYZ'[axis]}position"
        if by_axis[axis]:
            dof, sign = by_axis[axis][0]
            channels.append(_Channel(name, model.dof_index(dof), sign, 0.0))
        else:
            channels.append(_Channel(name, None, 1.0, 0.0))
    return channels


def _rotation_channels(model: BodyModel, bone_name: str, rots: tuple[Operation, ...]) -> list[_Channel]:
    """A bone's rotations in its order, then a zero channel about each axis it does not rotate about."""
    channels: list[_Channel] = []
    used: list[int] = []
    for op in rots:
        axis = _TO_BVH[op.op[1]]
        if axis in used:
            raise _fail_model(model, bone_name, "rotates twice about one axis")
        used.append(axis)
        dof = model.dof_index(op.dof) if op.dof is not None else None
        channels.append(_Channel(f"{'XYZ'[axis]}rotation", dof, op.sign, op.value if dof is None else 0.0))
    for axis in range(3):
        if axis not in used:
            channels.append(_Channel(f"{'XYZ'[axis]}rotation", None, 1.0, 0.0))
    return channels


def _joint_name(model: BodyModel, bone_name: str, taken: set[str]) -> str:
    """The BVH joint name of a bone, refused if an earlier joint has it or it has odd characters."""
    name = BVH_JOINT_NAMES.get(bone_name, bone_name)
    if not re.fullmatch(r"[A-Za-z0-9_.:\-]+", name) or name in taken:
        raise _fail_model(model, bone_name, f"BVH joint name {name!r} is not unique or has odd characters")
    return name


def _layout(model: BodyModel) -> list[_Joint]:
    """The BVH joints of a model, depth-first from its root bone."""
    roots = [b for b in model.bones if b.parent is None]
    if len(roots) != 1:
        raise InputError(f"model {model.name!r}: BVH needs one root bone, found {[b.name for b in roots]}")
    children: dict[str, list[str]] = {b.name: [] for b in model.bones}
    for b in model.bones:
        if b.parent is not None:
            children[b.parent].append(b.name)
    joints: list[_Joint] = []
    names: set[str] = set()

    def visit(bone_name: str, parent: int) -> None:
        trans, rots = _split_ops(model, bone_name)
        driven = [op for op in trans if op.dof is not None]
        fixed = tuple(op for op in trans if op.dof is None)
        channels: list[_Channel] = []
        if driven:
            if fixed:
                raise _fail_model(model, bone_name, "mixes DOF and constant translations")
            channels += _position_channels(model, bone_name, driven)
        channels += _rotation_channels(model, bone_name, rots)
        name = _joint_name(model, bone_name, names)
        names.add(name)
        index = len(joints)
        joints.append(_Joint(name, bone_name, parent, tuple(channels), fixed, not children[bone_name]))
        for child in children[bone_name]:
            visit(child, index)

    visit(roots[0].name, -1)
    return joints


def _offset_m(model: BodyModel, joint: _Joint, L: NDArray) -> NDArray:
    """OFFSET of a joint in BVH axes, metres."""
    off = np.zeros(3)
    for op in joint.offset_ops:
        v = op.sign * L[model.length_index(op.length)] if op.length is not None else op.value
        off[_TO_BVH[op.op[1]]] += v
    return off


def _end_site_m(model: BodyModel, bone: str, L: NDArray) -> NDArray:
    """End Site of a leaf bone in BVH axes (m): its toe landmark, else its farthest landmark, else 0."""
    cands = [lm.name for lm in model.landmarks if lm.bone == bone]
    if not cands:
        return np.zeros(3)
    local = {n: landmark_local(model, n, L)[1] for n in cands}
    toes = [n for n in cands if "toe" in n.lower()]
    pick = toes[0] if toes else max(cands, key=lambda n: float(np.linalg.norm(local[n])))
    v = local[pick]
    return np.array([v[1], v[2], v[0]])


def _f(v: float) -> str:
    s = f"{v:.6f}"
    return "0.000000" if s == "-0.000000" else s


def write_bvh(
    path: str | os.PathLike[str],
    model: BodyModel,
    lengths: ArrayLike,
    x: ArrayLike,
    fps: float,
) -> Path:
    """Write the fitted skeleton as a BVH file (Y up, centimetres), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.bvh`` file; its folder must exist.
    model : BodyModel
        The body model (``legs`` or any model BVH can express, see the module docstring).
    lengths : array_like, shape (n_lengths,)
        Segment lengths in metres, ordered as ``model.length_names``.
    x : array_like, shape (F, n_dof)
        States per frame in SI units (m, rad); all finite (fill failed frames before, e.g. as
        :func:`gaitfit.io.exports.write_exports` does).
    fps : float
        Frame rate (Hz); ``Frame Time = 1 / fps``.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    InputError
        If shapes are wrong, values are not finite, or the model cannot be expressed as BVH.

    Notes
    -----
    Positions are written with 6 decimals of a centimetre (0.1 µm) and angles with 6 decimals of
    a degree (2e-8 rad).
    """
    L = np.asarray(lengths, dtype=np.float64)
    X = np.asarray(x, dtype=np.float64)
    n_dof = len(model.dofs)
    if L.shape != (len(model.length_names),):
        raise InputError(f"lengths: expected shape ({len(model.length_names)},), got {L.shape}")
    if X.ndim != 2 or X.shape[1] != n_dof or X.shape[0] == 0:
        raise InputError(f"x: expected shape (F, {n_dof}) with F >= 1, got {X.shape}")
    if not np.all(np.isfinite(X)) or not np.all(np.isfinite(L)):
        raise InputError("x, lengths: BVH cannot hold missing values; all must be finite")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps: must be positive, got {fps}")
    joints = _layout(model)
    out = ["HIERARCHY"]
    depth: list[int] = []
    for j, jt in enumerate(joints):
        d = 0 if jt.parent < 0 else depth[jt.parent] + 1
        depth.append(d)
        # close the blocks of earlier joints that are not ancestors of this one
        if j > 0:
            prev = depth[j - 1]
            for k in range(prev, d - 1, -1):
                out.append("  " * k + "}")
        pad = "  " * d
        off = _offset_m(model, jt, L) * _CM_PER_M
        out.append(f"{pad}{'ROOT' if jt.parent < 0 else 'JOINT'} {jt.name}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET {' '.join(_f(v) for v in off)}")
        out.append(f"{pad}  CHANNELS {len(jt.channels)} {' '.join(c.name for c in jt.channels)}")
        if jt.leaf:
            end = _end_site_m(model, jt.bone, L) * _CM_PER_M
            end_offset = " ".join(_f(v) for v in end)
            out += [f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {end_offset}", pad + "  }"]
    for k in range(depth[-1], -1, -1):
        out.append("  " * k + "}")
    cols = []
    for jt in joints:
        for ch in jt.channels:
            v = ch.const + (ch.sign * X[:, ch.dof] if ch.dof is not None else 0.0)
            scale = _CM_PER_M if ch.name.endswith("position") else math.degrees(1.0)
            cols.append(np.broadcast_to(scale * v, (X.shape[0],)))
    values = np.stack(cols, axis=1)
    out += ["MOTION", f"Frames: {X.shape[0]}", f"Frame Time: {1.0 / fps:.10g}"]
    out += [" ".join(_f(v) for v in row) for row in values]
    return atomic_write_text(path, "\n".join(out) + "\n")


def _parse_hierarchy(path: Path, tokens: list[str]) -> tuple[list[tuple[str, int, list[str]]], int]:
    """The HIERARCHY's joints (name, parent, channels) without end sites, and where MOTION starts.

    Raises
    ------
    InputError
        A joint, brace or CHANNELS in the wrong place, an unexpected token, unbalanced braces.
    IndexError, ValueError
        A keyword without its values, a count or offset that is not a number (:func:`_parse`
        reports the file as malformed).
    """
    joints: list[tuple[str, int, list[str]]] = []
    stack: list[int] = []  # joint index per open block, −1 for an End Site
    pending: int | None = None
    i = 1
    while tokens[i].upper() != "MOTION":
        t = tokens[i].upper()
        if t in ("ROOT", "JOINT"):
            if (t == "ROOT") != (not stack):
                raise InputError(f"{path}: {tokens[i]} {tokens[i + 1]} in the wrong place")
            parent = next((s for s in reversed(stack) if s >= 0), -1)
            joints.append((tokens[i + 1], parent, []))
            pending = len(joints) - 1
            i += 2
        elif t == "END":
            pending = -1
            i += 2
        elif t == "{":
            if pending is None:
                raise InputError(f"{path}: '{{' without a joint")
            stack.append(pending)
            pending = None
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif t == "OFFSET":
            if len([float(v) for v in tokens[i + 1 : i + 4]]) != 3:
                raise IndexError
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            if not stack or stack[-1] < 0:
                raise InputError(f"{path}: CHANNELS outside a joint")
            joints[stack[-1]][2].extend(tokens[i + 2 : i + 2 + n])
            i += 2 + n
        else:
            raise InputError(f"{path}: unexpected token {tokens[i]!r} in HIERARCHY")
    if stack:
        raise InputError(f"{path}: unbalanced braces in HIERARCHY")
    return joints, i


def _parse_motion(path: Path, tokens: list[str], i: int) -> tuple[int, float, NDArray[np.float64]]:
    """The MOTION section from ``tokens[i]``: frame count, frame time (s) and all values, flat.

    Raises
    ------
    InputError
        No ``Frames:`` and ``Frame Time:`` header.
    IndexError, ValueError
        A count, time or value that is not a number (:func:`_parse` reports the file as malformed).
    """
    if [t.lower() for t in tokens[i + 1 : i + 6 : 3]] != ["frames:", "time:"]:
        raise InputError(f"{path}: MOTION must start with 'Frames:' and 'Frame Time:'")
    n_frames = int(tokens[i + 2])
    dt = float(tokens[i + 5])
    vals = np.array([float(v) for v in tokens[i + 6 :]], dtype=np.float64)
    return n_frames, dt, vals


def _parse(path: Path) -> tuple[list[tuple[str, int, list[str]]], NDArray, float]:
    """Joints (name, parent, channels) without end sites, motion values (F, n_channels), frame time."""
    try:
        tokens = path.read_text(encoding="utf-8", errors="replace").split()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        if not tokens or tokens[0].upper() != "HIERARCHY":
            raise InputError(f"{path}: not a BVH file (no HIERARCHY)")
        joints, i = _parse_hierarchy(path, tokens)
        n_frames, dt, vals = _parse_motion(path, tokens, i)
    except InputError:  # an InputError is a ValueError: its own message, not "malformed"
        raise
    except (IndexError, ValueError):
        raise InputError(f"{path}: malformed BVH") from None
    n_ch = sum(len(c) for _, _, c in joints)
    if not joints or n_frames < 1 or not (math.isfinite(dt) and dt > 0) or vals.size != n_frames * n_ch:
        raise InputError(
            f"{path}: MOTION holds {vals.size} values, expected {n_frames} frames x {n_ch} channels"
        )
    return joints, vals.reshape(n_frames, n_ch), dt


def read_bvh_angles(path: str | os.PathLike[str], model: BodyModel) -> tuple[NDArray[np.float64], float]:
    """Read the channels of a BVH written by :func:`write_bvh` back into DOF values.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.bvh`` file.
    model : BodyModel
        The model the file was written for; its joints and channels must match the file's.

    Returns
    -------
    x : ndarray, shape (F, n_dof)
        States in SI units (m, rad).
    fps : float
        ``1 / Frame Time`` (Hz).

    Raises
    ------
    InputError
        If the file is unreadable or malformed, or its hierarchy is not the one :func:`write_bvh`
        writes for ``model`` (the message names the file and the first difference).
    """
    p = Path(path)
    file_joints, vals, dt = _parse(p)
    joints = _layout(model)
    got = [(n, par, [c.lower() for c in ch]) for n, par, ch in file_joints]
    want = [(j.name, j.parent, [c.name.lower() for c in j.channels]) for j in joints]
    if got != want:
        pairs = zip(got, want, strict=False)
        k = next((i for i, (a, b) in enumerate(pairs) if a != b), min(len(got), len(want)))
        seen = got[k] if k < len(got) else "no joint"
        expect = want[k] if k < len(want) else "no joint"
        raise InputError(
            f"{p}: hierarchy is not that of model {model.name!r}: joint #{k + 1} is {seen}, expected {expect}"
        )
    x = np.full((vals.shape[0], len(model.dofs)), np.nan)
    col = 0
    for jt in joints:
        for ch in jt.channels:
            if ch.dof is not None and np.isnan(x[0, ch.dof]):
                scale = _CM_PER_M if ch.name.endswith("position") else math.degrees(1.0)
                x[:, ch.dof] = (vals[:, col] / scale - ch.const) / ch.sign
            col += 1
    return x, 1.0 / dt
