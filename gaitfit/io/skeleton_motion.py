"""Skeleton-and-motion files (BVH, CMU / Acclaim ASF + AMC): parsed and driven by forward kinematics.

Both formats describe a hierarchy of bones or joints with offsets and rotation channels, and the
channels' values per frame. The functions here read them, check every number (a value beyond
10⁶ would overflow the kinematics or turn it to nan) and return where every bone or joint is in
each frame, in the file's axes and units; :mod:`gaitfit.io.mocap` picks the leg joints of them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError

__all__ = ["acclaim_bone_positions", "bvh_joint_positions"]


def _fail(path: Path, problem: str) -> InputError:
    return InputError(f"{path}: {problem}")


def _rot(axis: str, a: float | NDArray) -> NDArray:
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(a), np.ones_like(a)
    if axis == "x":
        m = [[i, o, o], [o, c, -s], [o, s, c]]
    elif axis == "y":
        m = [[c, o, s], [o, i, o], [-s, o, c]]
    else:
        m = [[c, -s, o], [s, c, o], [o, o, i]]
    return np.moveaxis(np.array(m), (0, 1), (-2, -1))


def _euler(angles_deg: NDArray, order: str) -> NDArray:
    """Rotation of Euler angles applied in ``order`` (Acclaim: 'XYZ' means R = Rz·Ry·Rx)."""
    ang = np.deg2rad(np.asarray(angles_deg, dtype=float))
    R = np.broadcast_to(np.eye(3), ang.shape[:-1] + (3, 3))
    for k, ax in enumerate(order.lower()):
        R = _rot(ax, ang[..., k]) @ R
    return R


def _axis_order(token: str) -> str:
    """An Euler axis order (``XYZ``, ``ZYX`` …): the three axes, each once.

    Raises
    ------
    ValueError
        Not such an order (the ASF reader turns it into an InputError naming the line).
    """
    if sorted(token.upper()) != ["X", "Y", "Z"]:
        raise ValueError(f"{token} is not an axis order")
    return token.upper()


def _plain_number(token: str) -> float:
    """A number a motion file's skeleton holds (an offset, a direction, an angle): |v| < 1e6.

    Raises
    ------
    ValueError
        Not a number, nan, inf or beyond (forward kinematics would overflow or turn to nan).
    """
    v = float(token)
    if not abs(v) < 1e6:
        raise ValueError(f"{token} is not a number a skeleton holds")
    return v


# ---------------------------------------------------------------------------------------------
# CMU / Acclaim asf + amc


@dataclass
class _AsfBone:
    name: str
    direction: NDArray
    length: float
    C: NDArray
    dofs: list[str]
    parent: str | None = None


_ROOT_CHANNELS = ["TX", "TY", "TZ", "RX", "RY", "RZ"]


@dataclass
class _AsfFile:
    """What the lines of an ASF file read so far have said (:func:`_read_asf`'s state)."""

    bones: dict[str, _AsfBone] = field(default_factory=dict)
    root_order: list[str] = field(default_factory=lambda: list(_ROOT_CHANNELS))
    root_axis: str = "XYZ"
    length_unit: float = 1.0
    bone: dict[str, Any] | None = None  # the keywords of the open ``begin … end`` block
    seen_hierarchy: bool = False


def _asf_units(path: Path, asf: _AsfFile, tok: list[str]) -> None:
    """A line of ``:units``: ``length`` is the file's length unit (in inches)."""
    if tok[0] == "length":
        asf.length_unit = float(tok[1])
        if not 1e-6 < asf.length_unit < 1e6:  # nan, inf, 0 and 1e-320 (0.0254 / it overflows)
            raise _fail(path, f":units length {tok[1]} is not a length unit (1e-6 … 1e6)")


def _asf_root(path: Path, asf: _AsfFile, tok: list[str]) -> None:
    """A line of ``:root``: the ``order`` of its channels, the ``axis`` order of its rotation.

    Raises
    ------
    ValueError
        An order with other channels than TX TY TZ RX RY RZ; :func:`_read_asf` re-raises it as an
        InputError naming the file and the line.
    """
    if tok[0] == "order":
        asf.root_order = [t.upper() for t in tok[1:]]
        if not set(asf.root_order) <= set(_ROOT_CHANNELS):
            raise ValueError("root order: channels are TX TY TZ RX RY RZ")
    elif tok[0] == "axis":
        asf.root_axis = _axis_order(tok[1])


def _asf_bonedata(path: Path, asf: _AsfFile, tok: list[str]) -> None:
    """A line of ``:bonedata``: ``begin`` opens a bone, ``end`` closes it, others fill it."""
    if tok[0] == "begin":
        asf.bone = {"dofs": []}
    elif tok[0] == "end" and asf.bone is not None:
        cur = asf.bone
        try:
            C = _euler(np.array(cur["axis"][:3], float), cur["axis"][3])
            asf.bones[cur["name"]] = _AsfBone(cur["name"], np.array(cur["direction"], float),
                                              float(cur["length"]), C, cur["dofs"])  # fmt: skip
        except (KeyError, ValueError, IndexError):
            raise _fail(path, f"incomplete bone {cur.get('name', '?')!r}") from None
        asf.bone = None
    elif asf.bone is not None:
        _asf_bone_keyword(path, asf.bone, tok)


def _asf_bone_keyword(path: Path, cur: dict[str, Any], tok: list[str]) -> None:
    """A line inside a bone's ``begin … end``: its name, direction, length, axis or dof.

    Raises
    ------
    ValueError
        A direction that is not three numbers; :func:`_read_asf` re-raises it as an InputError
        naming the file and the line.
    """
    if tok[0] == "name":
        cur["name"] = tok[1]
    elif tok[0] == "direction":
        cur["direction"] = [_plain_number(t) for t in tok[1:]]
        if len(cur["direction"]) != 3:
            raise ValueError("a direction is three numbers")
    elif tok[0] == "length":
        cur["length"] = float(tok[1])
        if not (math.isfinite(cur["length"]) and 0 <= cur["length"] < 1e4):
            name = cur.get("name", "?")
            raise _fail(path, f"bone {name!r}: length {tok[1]} is not a bone length")
    elif tok[0] == "axis":
        order = _axis_order(tok[4] if len(tok) > 4 else "XYZ")
        cur["axis"] = [_plain_number(t) for t in tok[1:4]] + [order]
    elif tok[0] == "dof":
        cur["dofs"] = [t.lower() for t in tok[1:]]


def _asf_hierarchy(path: Path, asf: _AsfFile, tok: list[str]) -> None:
    """A line of ``:hierarchy``: a parent bone and its children."""
    asf.seen_hierarchy = True
    if tok[0] in ("begin", "end"):
        return
    for child in tok[1:]:
        if child in asf.bones:
            asf.bones[child].parent = tok[0]


#: The reader of each ASF section's lines (other sections are skipped).
_ASF_SECTIONS: dict[str, Callable[[Path, _AsfFile, list[str]], None]] = {
    ":units": _asf_units,
    ":root": _asf_root,
    ":bonedata": _asf_bonedata,
    ":hierarchy": _asf_hierarchy,
}


def _read_asf(path: Path) -> tuple[dict[str, _AsfBone], list[str], str, float]:
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise _fail(path, f"cannot read ({e.strerror})") from None
    asf = _AsfFile()
    section = ""
    try:
        for raw in text.splitlines():
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            if line.startswith(":"):
                section = line.split()[0]
                continue
            read_line = _ASF_SECTIONS.get(section)
            if read_line is not None:
                read_line(path, asf, line.split())
    except InputError:  # ours, already naming the problem
        raise
    except (ValueError, IndexError):  # a number that is not one, a keyword without its value
        raise _fail(path, f"cannot read the line {raw.strip()[:60]!r}") from None
    bones = asf.bones
    if not bones:
        raise _fail(path, "no :bonedata found (not an ASF skeleton file)")
    if not asf.seen_hierarchy:  # the hierarchy comes last: a file cut short loses it
        raise _fail(path, "no :hierarchy section (the file is cut short?)")
    orphans = [b.name for b in bones.values() if b.parent is None]
    if orphans:
        raise _fail(path, f"bone {orphans[0]!r} is not in the :hierarchy (the file is cut short?)")
    return bones, asf.root_order, asf.root_axis, asf.length_unit


def _read_amc(path: Path) -> dict[str, NDArray]:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as e:
        raise _fail(path, f"cannot read ({e.strerror})") from None
    frames: list[dict[str, list[float]]] = []
    try:
        for raw in lines:
            line = raw.strip()
            if not line or line.startswith(("#", ":")):
                continue
            tok = line.split()
            if len(tok) == 1 and tok[0].isdigit():
                frames.append({})
            elif frames:
                frames[-1][tok[0]] = [float(t) for t in tok[1:]]
    except ValueError:
        raise _fail(path, "malformed AMC values") from None
    if not frames:
        raise _fail(path, "no frames found (not an AMC motion file)")
    names = frames[0].keys()
    try:
        out = {n: np.array([f[n] for f in frames], float) for n in names}
    except KeyError as e:
        raise _fail(path, f"bone {e.args[0]!r} missing in some frames") from None
    except ValueError:  # rows of different lengths
        counts = {n: sorted({len(f[n]) for f in frames if n in f}) for n in names}
        bone = next(n for n, c in counts.items() if len(c) > 1)
        sizes = " or ".join(map(str, counts[bone]))
        raise _fail(path, f"bone {bone!r} has {sizes} values in different frames") from None
    for n, values in out.items():
        if not np.all(np.abs(values) < 1e6):  # nan, inf, or no joint angle or position (deg, length units)
            k = int(np.argmax(~np.all(np.abs(values.reshape(len(values), -1)) < 1e6, axis=1)))
            value = values[k].tolist()
            raise _fail(path, f"bone {n!r}: value {value} in frame {k + 1} is not a number a recording holds")
    return out


def acclaim_bone_positions(
    asf: Path, amc: Path
) -> tuple[dict[str, NDArray], dict[str, NDArray], dict[str, NDArray]]:
    """Where every bone of the ASF skeleton ``asf`` starts and ends in each frame of the AMC ``amc``.

    The ASF ``:units length`` gives the file unit (CMU ``length 0.45``: 1/0.45 inch).

    Returns
    -------
    start, end : dict
        Bone name → (F, 3) positions in metres, the file's axes (``end`` also has ``"root"``).
    motion : dict
        Bone name → (F, n) the AMC values of that bone (root translation and rotation, angles
        in degrees).

    Raises
    ------
    InputError
        Unreadable or malformed files, no root motion, or bones without a connected parent.
    """
    bones, root_order, root_axis, length_unit = _read_asf(asf)
    motion = _read_amc(amc)
    if "root" not in motion:
        raise _fail(amc, "no root motion")
    to_m = 0.0254 / length_unit
    root = motion["root"]
    F = root.shape[0]
    tr = np.zeros((F, 3))
    rot = np.zeros((F, 3))
    rot_order = ""
    for k, ch in enumerate(root_order[: root.shape[1]]):
        if ch.startswith("T"):
            tr[:, "XYZ".index(ch[1])] = root[:, k]
        else:
            rot[:, len(rot_order)] = root[:, k]
            rot_order += ch[1]
    C_root = _euler(np.zeros(3), root_axis)
    R_root = C_root @ _euler(rot, rot_order or "XYZ") @ C_root.T
    pos: dict[str, NDArray] = {"root": tr * to_m}
    start: dict[str, NDArray] = {}
    Rw: dict[str, NDArray] = {"root": R_root}
    pending = list(bones)
    while pending:
        progressed = False
        for name in list(pending):
            b = bones[name]
            par = b.parent or "root"
            if par not in Rw:
                continue
            ang = np.zeros((F, 3))
            order = ""
            vals = motion.get(name)
            for k, d in enumerate(b.dofs):
                if d.startswith("r") and vals is not None and k < vals.shape[1]:
                    ang[:, len(order)] = vals[:, k]
                    order += d[1]
            M = _euler(ang, order) if order else np.broadcast_to(np.eye(3), (F, 3, 3))
            Rw[name] = Rw[par] @ b.C @ M @ b.C.T
            start[name] = pos[par]
            pos[name] = pos[par] + b.length * to_m * np.einsum("fij,j->fi", Rw[name], b.direction)
            pending.remove(name)
            progressed = True
        if not progressed:
            raise _fail(asf, f"bones without a connected parent: {pending}")
    return start, pos, motion


# ---------------------------------------------------------------------------------------------
# BVH


@dataclass
class _BvhHierarchy:
    """The joints of a BVH HIERARCHY (end sites included), in file order."""

    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)  # −1 for the root
    offsets: list[NDArray] = field(default_factory=list)  # (3,) each, file units
    channels: list[list[str]] = field(default_factory=list)  # lower case, e.g. "xrotation"


def _bvh_hierarchy(path: Path, tokens: list[str]) -> tuple[_BvhHierarchy, int]:
    """The HIERARCHY from ``tokens[1]`` and the index of the ``MOTION`` token.

    Raises
    ------
    InputError
        An unexpected token.
    IndexError, ValueError
        A keyword without its values, a count or offset that is not a number.
    """
    h = _BvhHierarchy()
    stack: list[int] = []
    i = 1
    while tokens[i].upper() != "MOTION":
        t = tokens[i].upper()
        if t in ("ROOT", "JOINT", "END"):
            name = tokens[i + 1] if t != "END" else f"{h.names[stack[-1]]}_end"
            h.names.append(name)
            h.parents.append(stack[-1] if stack else -1)
            h.offsets.append(np.zeros(3))
            h.channels.append([])
            i += 2
        elif t == "{":
            stack.append(len(h.names) - 1)
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif t == "OFFSET":
            h.offsets[-1] = np.array([_plain_number(v) for v in tokens[i + 1 : i + 4]])
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            h.channels[-1] = [c.lower() for c in tokens[i + 2 : i + 2 + n]]
            i += 2 + n
        else:
            raise _fail(path, f"unexpected token {tokens[i]!r} in HIERARCHY")
    return h, i


def _bvh_forward_kinematics(h: _BvhHierarchy, vals: NDArray) -> NDArray:
    """Positions (F, J, 3) of the joints of ``h`` driven by the MOTION values ``vals`` (F, channels)."""
    n_frames = vals.shape[0]
    pos = np.zeros((n_frames, len(h.names), 3))
    Rw = np.zeros((n_frames, len(h.names), 3, 3))
    col = 0
    for j in range(len(h.names)):
        t = np.broadcast_to(h.offsets[j], (n_frames, 3)).copy()
        R = np.broadcast_to(np.eye(3), (n_frames, 3, 3)).copy()
        for ch in h.channels[j]:
            v = vals[:, col]
            col += 1
            if ch.endswith("position"):
                t[:, "xyz".index(ch[0])] = v
            elif ch.endswith("rotation"):
                R = R @ _rot(ch[0], np.deg2rad(v))
        p = h.parents[j]
        if p < 0:
            pos[:, j], Rw[:, j] = t, R
        else:
            pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", Rw[:, p], t)
            Rw[:, j] = Rw[:, p] @ R
    return pos


def bvh_joint_positions(path: Path) -> tuple[list[str], list[int], NDArray, float]:
    """Every joint (end sites included, named ``<parent>_end``) of a BVH file in each frame.

    Returns
    -------
    names : list of str
    parents : list of int
        The index of each joint's parent, −1 for the root.
    positions : ndarray, shape (F, J, 3)
        In the file's axes and units.
    frame_time_s : float

    Raises
    ------
    InputError
        Unreadable file, malformed hierarchy or motion, a frame time or value that is not one.
    """
    try:
        tokens = path.read_text(errors="replace").split()
    except OSError as e:
        raise _fail(path, f"cannot read ({e.strerror})") from None
    i = 0
    try:
        if tokens[0].upper() != "HIERARCHY":
            raise _fail(path, "not a BVH file (no HIERARCHY)")
        h, i = _bvh_hierarchy(path, tokens)
        n_frames = int(tokens[i + 2])
        dt = float(tokens[i + 5])
        vals = np.array([float(v) for v in tokens[i + 6 :]])
    except InputError:  # an InputError is a ValueError: its own message, not "malformed"
        raise
    except (IndexError, ValueError):
        raise _fail(path, "malformed BVH") from None
    n_ch = sum(len(c) for c in h.channels)
    if not (math.isfinite(dt) and 1e-4 <= dt <= 10.0):  # 10 kHz … 0.1 Hz
        raise _fail(path, f"Frame Time: {tokens[i + 5]} s is not a frame interval (1e-4 … 10 s)")
    if n_frames < 1 or vals.size != n_frames * n_ch:
        raise _fail(path, f"MOTION holds {vals.size} values, expected {n_frames} x {n_ch}")
    vals = vals.reshape(n_frames, n_ch)
    huge = np.abs(vals) >= 1e6  # nan (a missing value) passes; inf and 1e300 are no angle or offset
    if huge.any():
        f, k = np.argwhere(huge)[0]
        what = f"MOTION frame {f + 1}, channel {k + 1}: {vals[f, k]:g}"
        raise _fail(path, f"{what} is not an angle or a position")
    return h.names, h.parents, _bvh_forward_kinematics(h, vals), dt
