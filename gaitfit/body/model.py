"""Body model description files (Calow 2005, ch. 3.4–3.6) parsed into frozen dataclasses.

A model is a tree of bones. Each bone's frame is its parent's frame times an ordered list of
elementary operations (app. D); each operation takes a constant, a named degree of freedom (DOF)
or a named segment length, times a sign. Landmarks (joint centres, heel, toe …) are points fixed
in a bone's frame. Segment lengths are fractions of body height (anthropometric scaling) unless
given explicitly. A file may ``extends`` another model and only add or replace entries. The file
format is documented in ``docs/formats.md``.

Each DOF's entry is the one place that knows its facts: contract name, kind and with it the file
unit (degrees or metres), limits, the clinical name the report shows, and the Plug-in-Gait angle
channels it is exported to (with their signs). Readers, writers, exports, normal bands and the
report take these from :class:`Dof`.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import ModelFileError
from gaitfit.geometry import OPERATIONS

__all__ = [
    "BodyModel",
    "Bone",
    "Coordinate",
    "Dof",
    "Landmark",
    "Operation",
    "PigChannel",
    "builtin_model_path",
    "load_model",
    "parse_model",
]

_MODELS_DIR = Path(__file__).parent / "models"

_TOP_KEYS = {"extends", "model", "dofs", "lengths", "bones", "landmarks", "shapes"}
_MODEL_KEYS = {"name", "description", "anthropometry"}
_DOF_KEYS = {"kind", "limits", "default", "description", "clinical", "pig"}
_PIG_CHANNEL = re.compile(r"^(?P<sign>-?)(?P<channel>[LR][A-Za-z]+Angles)\.(?P<axis>[XYZ])$")
_LENGTH_KEYS = {"fraction", "value", "description"}
_BONE_KEYS = {"name", "parent", "ops"}
_OP_KEYS = {"op", "dof", "length", "value", "sign"}
_LANDMARK_KEYS = {"bone", "at", "description"}


@dataclass(frozen=True)
class PigChannel:
    """One Plug-in-Gait angle channel component a DOF is exported to: ``sign · dof`` (degrees).

    Attributes
    ----------
    channel : str
        PiG channel with its side, e.g. ``LKneeAngles``.
    component : int
        0, 1, 2 = X (sagittal), Y (frontal), Z (transverse).
    sign : float
        ±1: the channel's clinical sense relative to the DOF's.
    """

    channel: str
    component: int
    sign: float = 1.0

    @property
    def generic(self) -> str:
        """The channel without its side letter, as normative files name it (``KneeAngles``)."""
        return self.channel[1:]


@dataclass(frozen=True)
class Dof:
    """One degree of freedom and what the files and the report need to know of it.

    Attributes
    ----------
    name : str
        Contract name, e.g. ``hip_flex_l``.
    kind : {"translation", "rotation"}
        Translations are in metres, rotations in radians; in files (``angles.csv``, exports)
        rotations are in degrees, see :attr:`unit`, :attr:`to_file`, :attr:`from_file`.
    lower, upper : float
        Joint limits (m or rad; ±inf when free), checked after each update (ch. 3.6).
    default : float
        Neutral value (m or rad).
    clinical : str
        Clinical name without side, e.g. ``"knee flexion"`` (the report's titles); the DOF's
        name if the file gives none.
    pig : tuple of PigChannel
        Plug-in-Gait angle channels the DOF is written to (``trial.c3d``) and whose normal bands
        it is compared with; empty when it has none.
    """

    name: str
    kind: str
    lower: float = -math.inf
    upper: float = math.inf
    default: float = 0.0
    clinical: str = ""
    pig: tuple[PigChannel, ...] = ()

    @property
    def unit(self) -> str:
        """Unit in files: ``"deg"`` for rotations, ``"m"`` for translations."""
        return "deg" if self.kind == "rotation" else "m"

    @property
    def to_file(self) -> float:
        """Factor from the internal unit (rad, m) to the file unit (deg, m)."""
        return math.degrees(1.0) if self.kind == "rotation" else 1.0

    @property
    def from_file(self) -> float:
        """Factor from the file unit (deg, m) to the internal unit (rad, m)."""
        return math.radians(1.0) if self.kind == "rotation" else 1.0

    @property
    def label(self) -> str:
        """Clinical name with the file unit, e.g. ``"knee flexion (deg)"`` (axis titles)."""
        return f"{self.clinical or self.name} ({self.unit})"

    @property
    def side(self) -> str | None:
        """``"l"`` or ``"r"`` for a DOF of one side (name ending ``_l``/``_r``), else None."""
        return self.name[-1] if self.name[-2:] in ("_l", "_r") else None

    @property
    def base(self) -> str:
        """The name without its side (``knee_flex`` for ``knee_flex_l``)."""
        return self.name[:-2] if self.side else self.name


@dataclass(frozen=True)
class Operation:
    """One elementary operation E_op(sign · parameter) or E_op(value) of a bone's chain."""

    op: str
    dof: str | None = None
    length: str | None = None
    value: float = 0.0
    sign: float = 1.0


@dataclass(frozen=True)
class Bone:
    """A bone: local frame T_parent_bone = E_1 ⋯ E_p (3.25, 3.26); ``parent`` None = world."""

    name: str
    parent: str | None
    ops: tuple[Operation, ...]


@dataclass(frozen=True)
class Coordinate:
    """One coordinate of a landmark: ``value + sign * length`` (length may be None)."""

    value: float = 0.0
    length: str | None = None
    sign: float = 1.0


@dataclass(frozen=True)
class Landmark:
    """A point fixed in a bone's frame."""

    name: str
    bone: str
    at: tuple[Coordinate, Coordinate, Coordinate]


@dataclass(frozen=True)
class BodyModel:
    """A parsed body model.

    Bones are stored parents first. Use :mod:`gaitfit.body.kinematics` for forward kinematics
    and Jacobians and :func:`gaitfit.body.anthropometry.lengths_from_height` for lengths.
    """

    name: str
    dofs: tuple[Dof, ...]
    length_names: tuple[str, ...]
    length_fractions: NDArray  # (L,) fraction of body height, nan where only a value is given
    length_values: NDArray  # (L,) explicit metres, nan where scaled from height
    bones: tuple[Bone, ...]
    landmarks: tuple[Landmark, ...]
    anthropometry: str = ""
    shapes: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    source: str = "<string>"
    # name -> position look-ups, built once (kinematics asks for them per operation and frame)
    _dof_pos: Mapping[str, int] = field(init=False, repr=False, compare=False)
    _length_pos: Mapping[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_dof_pos", MappingProxyType({d.name: i for i, d in enumerate(self.dofs)}))
        object.__setattr__(
            self, "_length_pos", MappingProxyType({n: i for i, n in enumerate(self.length_names)})
        )

    def __getstate__(self) -> dict[str, Any]:
        """The fields for pickle (worker processes): read-only mappings as dicts, look-ups rebuilt."""
        state = {f.name: getattr(self, f.name) for f in fields(self) if f.init}
        state["shapes"] = dict(self.shapes)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, MappingProxyType(value) if name == "shapes" else value)
        self.__post_init__()

    @property
    def dof_names(self) -> tuple[str, ...]:
        """DOF names in state-vector order."""
        return tuple(self._dof_pos)

    @property
    def landmark_names(self) -> tuple[str, ...]:
        """Landmark names in file order."""
        return tuple(lm.name for lm in self.landmarks)

    def dof_index(self, name: str) -> int:
        """Column of DOF ``name`` in the state vector."""
        try:
            return self._dof_pos[name]
        except KeyError:
            raise KeyError(f"model {self.name!r} has no DOF {name!r}") from None

    def length_index(self, name: str) -> int:
        """Index of segment length ``name``."""
        try:
            return self._length_pos[name]
        except KeyError:
            raise KeyError(f"model {self.name!r} has no length {name!r}") from None

    def bone(self, name: str) -> Bone:
        """The bone called ``name``."""
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(f"model {self.name!r} has no bone {name!r}")

    def landmark(self, name: str) -> Landmark:
        """The landmark called ``name``."""
        for lm in self.landmarks:
            if lm.name == name:
                return lm
        raise KeyError(f"model {self.name!r} has no landmark {name!r}")

    def chain(self, bone: str) -> tuple[Operation, ...]:
        """All operations from the world frame to ``bone``'s frame, in order (E.1)."""
        ops: list[tuple[Operation, ...]] = []
        b: Bone | None = self.bone(bone)
        while b is not None:
            ops.append(b.ops)
            b = self.bone(b.parent) if b.parent is not None else None
        return tuple(op for group in reversed(ops) for op in group)

    def default_state(self) -> NDArray:
        """State vector of the DOFs' default values, shape (n_dof,)."""
        return np.array([d.default for d in self.dofs], dtype=float)

    def dof(self, name: str) -> Dof:
        """The DOF called ``name``."""
        return self.dofs[self.dof_index(name)]

    @property
    def to_file(self) -> NDArray:
        """Factors from internal units (rad, m) to file units (deg, m), shape (n_dof,)."""
        return np.array([d.to_file for d in self.dofs])

    @property
    def from_file(self) -> NDArray:
        """Factors from file units (deg, m) to internal units (rad, m), shape (n_dof,)."""
        return np.array([d.from_file for d in self.dofs])

    @property
    def lower(self) -> NDArray:
        """Lower joint limits, shape (n_dof,)."""
        return np.array([d.lower for d in self.dofs])

    @property
    def upper(self) -> NDArray:
        """Upper joint limits, shape (n_dof,)."""
        return np.array([d.upper for d in self.dofs])


def builtin_model_path(name: str) -> Path:
    """Path of a model shipped in ``gaitfit/body/models`` (``legs`` or ``full_body``)."""
    path = _MODELS_DIR / f"{name}.toml"
    if not path.exists():
        known = sorted(p.stem for p in _MODELS_DIR.glob("*.toml"))
        raise ModelFileError(f"{path}: no built-in model {name!r} (known: {', '.join(known)})")
    return path


def load_model(path_or_name: str | Path) -> BodyModel:
    """Read a model description file, or a built-in model by name (``"legs"``).

    Raises
    ------
    ModelFileError
        Naming the file and the problem: unreadable TOML, unknown or missing key, unknown
        parent, DOF or length, a cycle in the bone tree, bad joint limits.
    """
    p = Path(path_or_name)
    if p.suffix != ".toml" and not p.exists():
        p = builtin_model_path(str(path_or_name))
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ModelFileError(f"{p}: cannot read model file ({exc.strerror or exc})") from None
    return parse_model(text, source=str(p))


def parse_model(text: str, source: str = "<string>") -> BodyModel:
    """Parse the TOML text of a model description (see :func:`load_model`).

    An ``extends`` key names the model the file builds on: a built-in model (``"legs"``) or a
    file, relative to the folder of ``source``. The base's tables are laid under the file's
    (:func:`_extended`).
    """
    return _Parser(source).model(_extended(_toml(text, source), source, (source,)))


def _toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{source}: not valid TOML ({exc})") from None


def _extended(data: dict[str, Any], source: str, chain: tuple[str, ...]) -> dict[str, Any]:
    """A file's tables over those of the model it ``extends`` (itself extended first).

    Tables merge key by key (a DOF, length, landmark or shape given again is merged into the
    base's, new ones follow the base's in file order); values and arrays replace the base's;
    ``[[bones]]`` are matched by ``name`` the same way. ``[model] name`` is not inherited.
    """
    if "extends" not in data:
        return data
    name = data["extends"]
    if not isinstance(name, str) or not name:
        raise ModelFileError(f"{source}: top level: 'extends' must name a model, got {name!r}")
    path = Path(name)
    if path.suffix == ".toml" and not path.is_absolute() and Path(source).parent.is_dir():
        path = Path(source).parent / path
    elif path.suffix != ".toml":
        path = builtin_model_path(name)
    if str(path) in chain:
        raise ModelFileError(f"{source}: 'extends' makes a cycle: {' -> '.join((*chain, str(path)))}")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ModelFileError(f"{source}: extends {path}: cannot read ({exc.strerror or exc})") from None
    base = _extended(_toml(text, str(path)), str(path), (*chain, str(path)))
    own = {k: v for k, v in data.items() if k != "extends"}
    if not isinstance(own.get("model"), dict) or "name" not in own["model"]:
        raise ModelFileError(f"{source}: [model]: a model that extends another needs its own 'name'")
    merged = _merge_tables({k: v for k, v in base.items() if k != "bones"},
                           {k: v for k, v in own.items() if k != "bones"})  # fmt: skip
    if "bones" in base or "bones" in own:
        merged["bones"] = _merge_bones(base.get("bones", []), own.get("bones", []), source)
    return merged


def _merge_tables(base: Any, top: Any) -> Any:
    if not (isinstance(base, dict) and isinstance(top, dict)):
        return top
    out = dict(base)
    for key, value in top.items():
        out[key] = _merge_tables(base[key], value) if key in base else value
    return out


def _merge_bones(base: Any, top: Any, source: str) -> list[Any]:
    if not isinstance(base, list) or not isinstance(top, list):
        raise ModelFileError(f"{source}: [[bones]]: must be an array of tables")
    out = {str(b.get("name")) if isinstance(b, dict) else f"#{i}": b for i, b in enumerate(base)}
    for i, b in enumerate(top):
        key = str(b.get("name")) if isinstance(b, dict) else f"#top{i}"
        out[key] = _merge_tables(out[key], b) if key in out else b
    return list(out.values())


class _Parser:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, problem: str) -> ModelFileError:
        return ModelFileError(f"{self.source}: {where}: {problem}")

    def keys(self, table: Any, allowed: set[str], where: str) -> dict[str, Any]:
        if not isinstance(table, dict):
            raise self.fail(where, "must be a table")
        unknown = sorted(set(table) - allowed)
        if unknown:
            raise self.fail(where, f"unknown key {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")
        return table

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"expected a number, got {value!r}")
        return float(value)

    def model(self, data: dict[str, Any]) -> BodyModel:
        self.keys(data, _TOP_KEYS, "top level")
        for required in ("model", "dofs", "bones"):
            if required not in data:
                raise self.fail("top level", f"missing table [{required}]")
        head = self.keys(data["model"], _MODEL_KEYS, "[model]")
        if "name" not in head:
            raise self.fail("[model]", "missing key 'name'")
        dofs = tuple(self.dof(n, t) for n, t in self.keys(data["dofs"], set(data["dofs"]), "[dofs]").items())
        names, fractions, values = self.lengths(data.get("lengths", {}))
        bones = self.bones(data["bones"], {d.name for d in dofs}, set(names))
        bone_names = {b.name for b in bones}
        landmarks = tuple(
            self.landmark(n, t, bone_names, set(names))
            for n, t in self.keys(
                data.get("landmarks", {}), set(data.get("landmarks", {})), "[landmarks]"
            ).items()
        )
        used = {op.dof for b in bones for op in b.ops if op.dof}
        unused = [d.name for d in dofs if d.name not in used]
        if unused:
            raise self.fail("[dofs]", f"DOF {unused[0]!r} is used by no bone")
        return BodyModel(
            name=str(head["name"]),
            dofs=dofs,
            length_names=names,
            length_fractions=fractions,
            length_values=values,
            bones=bones,
            landmarks=landmarks,
            anthropometry=str(head.get("anthropometry", "")),
            shapes=MappingProxyType(dict(data.get("shapes", {}))),
            source=self.source,
        )

    def dof(self, name: str, table: Any) -> Dof:
        where = f"[dofs.{name}]"
        t = self.keys(table, _DOF_KEYS, where)
        kind = t.get("kind")
        if kind not in ("translation", "rotation"):
            raise self.fail(where, f"'kind' must be 'translation' or 'rotation', got {kind!r}")
        scale = math.pi / 180.0 if kind == "rotation" else 1.0  # files give degrees
        lower, upper = -math.inf, math.inf
        if "limits" in t:
            lim = t["limits"]
            if not isinstance(lim, list) or len(lim) != 2:
                raise self.fail(where, "'limits' must be [lower, upper]")
            lower, upper = (self.number(v, where + ".limits") * scale for v in lim)
            if not lower < upper:
                raise self.fail(where, f"limits {lim} are not increasing")
        default = self.number(t.get("default", 0.0), where + ".default") * scale
        if not lower <= default <= upper:
            raise self.fail(where, "default lies outside the limits")
        clinical = t.get("clinical", "")
        if not isinstance(clinical, str):
            raise self.fail(where, f"'clinical' must be a string, got {clinical!r}")
        return Dof(name, kind, lower, upper, default, clinical, self.pig(t.get("pig", []), where))

    def pig(self, value: Any, where: str) -> tuple[PigChannel, ...]:
        """``pig = ["LKneeAngles.X", "-RPelvisAngles.Y"]``: channel.axis, a leading − for the sign."""
        if not isinstance(value, list):
            raise self.fail(where, f"'pig' must be a list of channels like 'LKneeAngles.X', got {value!r}")
        out = []
        for item in value:
            m = _PIG_CHANNEL.match(item) if isinstance(item, str) else None
            if m is None:
                raise self.fail(where, f"'pig': {item!r} is not a channel like 'LKneeAngles.X'")
            out.append(PigChannel(m["channel"], "XYZ".index(m["axis"]), -1.0 if m["sign"] else 1.0))
        return tuple(out)

    def lengths(self, table: Any) -> tuple[tuple[str, ...], NDArray, NDArray]:
        t = self.keys(table, set(table) if isinstance(table, dict) else set(), "[lengths]")
        names, fractions, values = [], [], []
        for name, spec in t.items():
            where = f"[lengths.{name}]"
            s = self.keys(spec, _LENGTH_KEYS, where)
            if ("fraction" in s) == ("value" in s):
                raise self.fail(where, "give exactly one of 'fraction' (of body height) or 'value' (m)")
            names.append(name)
            fractions.append(self.number(s["fraction"], where) if "fraction" in s else math.nan)
            values.append(self.number(s["value"], where) if "value" in s else math.nan)
        return tuple(names), _frozen(fractions), _frozen(values)

    def param_ref(
        self, spec: dict[str, Any], where: str, dofs: set[str], lengths: set[str]
    ) -> tuple[str | None, str | None]:
        dof, length = spec.get("dof"), spec.get("length")
        if dof is not None and dof not in dofs:
            raise self.fail(where, f"unknown DOF {dof!r}")
        if length is not None and length not in lengths:
            raise self.fail(where, f"unknown length {length!r}")
        return dof, length

    def bones(self, table: Any, dofs: set[str], lengths: set[str]) -> tuple[Bone, ...]:
        if not isinstance(table, list) or not table:
            raise self.fail("[[bones]]", "must be a non-empty array of tables")
        parsed: dict[str, Bone] = {}
        for i, spec in enumerate(table):
            where = f"[[bones]] #{i + 1}"
            s = self.keys(spec, _BONE_KEYS, where)
            if "name" not in s:
                raise self.fail(where, "missing key 'name'")
            name = str(s["name"])
            where = f"bone {name!r}"
            if name in parsed:
                raise self.fail(where, "defined twice")
            parent = s.get("parent") or None
            ops = tuple(
                self.operation(o, f"{where} op #{k + 1}", dofs, lengths)
                for k, o in enumerate(s.get("ops", []))
            )
            parsed[name] = Bone(name, parent, ops)
        for b in parsed.values():
            if b.parent is not None and b.parent not in parsed:
                raise self.fail(f"bone {b.name!r}", f"unknown parent {b.parent!r}")
        order: list[Bone] = []
        state: dict[str, int] = {}  # 1 = visiting, 2 = done

        def visit(b: Bone, path: list[str]) -> None:
            if state.get(b.name) == 2:
                return
            if state.get(b.name) == 1:
                cycle = " -> ".join(path[path.index(b.name) :] + [b.name])
                raise self.fail("[[bones]]", f"cycle in the bone tree: {cycle}")
            state[b.name] = 1
            if b.parent is not None:
                visit(parsed[b.parent], path + [b.name])
            state[b.name] = 2
            order.append(b)

        for b in parsed.values():
            visit(b, [])
        return tuple(order)

    def operation(self, spec: Any, where: str, dofs: set[str], lengths: set[str]) -> Operation:
        s = self.keys(spec, _OP_KEYS, where)
        op = s.get("op")
        if op not in OPERATIONS:
            raise self.fail(where, f"'op' must be one of {', '.join(OPERATIONS)}, got {op!r}")
        dof, length = self.param_ref(s, where, dofs, lengths)
        given = sum(k in s for k in ("dof", "length", "value"))
        if given != 1:
            raise self.fail(where, "give exactly one of 'dof', 'length' or 'value'")
        sign = self.number(s.get("sign", 1.0), where + ".sign")
        value = self.number(s.get("value", 0.0), where + ".value")
        if op.startswith("r") and "value" in s:
            value = math.radians(value)  # constant angles are written in degrees
        if length is not None and op.startswith("r"):
            raise self.fail(where, "a length can only drive a translation or scaling")
        return Operation(op, dof, length, value, sign)

    def landmark(self, name: str, spec: Any, bones: set[str], lengths: set[str]) -> Landmark:
        where = f"[landmarks.{name}]"
        s = self.keys(spec, _LANDMARK_KEYS, where)
        if s.get("bone") not in bones:
            raise self.fail(where, f"unknown bone {s.get('bone')!r}")
        at = s.get("at", [0.0, 0.0, 0.0])
        if not isinstance(at, list) or len(at) != 3:
            raise self.fail(where, "'at' must be [x, y, z]")
        x, y, z = (self.coordinate(c, where, lengths) for c in at)
        return Landmark(name, s["bone"], (x, y, z))

    def coordinate(self, c: Any, where: str, lengths: set[str]) -> Coordinate:
        """A number (m) or a string ``"[-][k*]length"``, e.g. ``"-shank"``, ``"0.5*foot"``."""
        if isinstance(c, str):
            text = c.replace(" ", "")
            sign = 1.0
            if text.startswith("-"):
                sign, text = -1.0, text[1:]
            if "*" in text:
                k, text = text.split("*", 1)
                try:
                    sign *= float(k)
                except ValueError:
                    raise self.fail(where, f"bad coordinate {c!r}") from None
            if text not in lengths:
                raise self.fail(where, f"unknown length {text!r} in coordinate {c!r}")
            return Coordinate(0.0, text, sign)
        return Coordinate(self.number(c, where), None, 1.0)


def _frozen(values: list[float]) -> NDArray:
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a
