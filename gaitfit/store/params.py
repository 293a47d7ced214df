"""The parameters the archive keeps as real columns, and where each comes from in a results folder.

Each parameter is one numeric column of the ``trials`` table, so it can be filtered and sorted in
SQL. Its value is read from one JSON document of the results folder (DESIGN §5) by a key path;
a missing key or ``null`` gives ``None`` (NULL), a value of the wrong type an error naming the
file and the key.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gaitfit.errors import InputError

__all__ = [
    "OPERATORS",
    "PARAMETERS",
    "PARAMETER_NAMES",
    "Parameter",
    "check_parameter",
    "extract_parameters",
    "parse_where",
]


@dataclass(frozen=True)
class Parameter:
    """One archived parameter.

    Attributes
    ----------
    name : str
        Column name; also the name used by ``--sort`` and ``--where``.
    unit : str
        Unit for people (``""`` for counts).
    source : str
        File of the results folder it comes from: ``spatiotemporal.json``, ``scores.json`` or
        ``fit.json``.
    path : tuple of str
        Key path inside that document.
    decimals : int
        Decimals when printed.
    integer : bool
        The value is a count.
    """

    name: str
    unit: str
    source: str
    path: tuple[str, ...]
    decimals: int = 2
    integer: bool = False


_ST = "spatiotemporal.json"
_SC = "scores.json"
_FIT = "fit.json"

#: Every archived parameter, in the order ``show`` and ``compare`` print them.
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("cadence_steps_per_min", "steps/min", _ST, ("cadence_steps_per_min",), 1),
    Parameter("speed_m_s", "m/s", _ST, ("speed_m_s",), 3),
    Parameter("stride_length_m", "m", _ST, ("stride_length_m",), 3),
    Parameter("step_length_l_m", "m", _ST, ("step_length_m", "l"), 3),
    Parameter("step_length_r_m", "m", _ST, ("step_length_m", "r"), 3),
    Parameter("step_width_m", "m", _ST, ("step_width_m",), 3),
    Parameter("stance_pct", "%", _ST, ("stance_pct",), 1),
    Parameter("swing_pct", "%", _ST, ("swing_pct",), 1),
    Parameter("double_support_l_pct", "%", _ST, ("double_support_pct", "l"), 1),
    Parameter("double_support_r_pct", "%", _ST, ("double_support_pct", "r"), 1),
    Parameter("stance_l_pct", "%", _ST, ("per_side", "l", "stance_pct"), 1),
    Parameter("stance_r_pct", "%", _ST, ("per_side", "r", "stance_pct"), 1),
    Parameter("swing_l_pct", "%", _ST, ("per_side", "l", "swing_pct"), 1),
    Parameter("swing_r_pct", "%", _ST, ("per_side", "r", "swing_pct"), 1),
    Parameter("stride_length_l_m", "m", _ST, ("per_side", "l", "stride_length_m"), 3),
    Parameter("stride_length_r_m", "m", _ST, ("per_side", "r", "stride_length_m"), 3),
    Parameter("stride_time_l_s", "s", _ST, ("per_side", "l", "stride_time_s"), 3),
    Parameter("stride_time_r_s", "s", _ST, ("per_side", "r", "stride_time_s"), 3),
    Parameter("n_strides_l", "", _ST, ("per_side", "l", "n_strides"), 0, True),
    Parameter("n_strides_r", "", _ST, ("per_side", "r", "n_strides"), 0, True),
    Parameter("gps_deg", "deg", _SC, ("gps_deg", "overall"), 2),
    Parameter("gps_l_deg", "deg", _SC, ("gps_deg", "l"), 2),
    Parameter("gps_r_deg", "deg", _SC, ("gps_deg", "r"), 2),
    Parameter("fps", "Hz", _FIT, ("fps",), 2),
    Parameter("n_frames", "", _FIT, ("frames", "total"), 0, True),
    Parameter("n_frames_fitted", "", _FIT, ("frames", "fitted"), 0, True),
    Parameter("sigma0", "", _FIT, ("sigma0",), 3),
    Parameter("residual_rms_px", "px", _FIT, ("residual_rms_px",), 2),
    Parameter("stride_period_s", "s", _FIT, ("motion", "stride_period_s"), 3),
)

#: Names of the archived parameters.
PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)


def _number(value: Any, where: str, integer: bool) -> float | int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(value):
        return None
    if integer:
        if float(value) != int(value):
            raise InputError(f"{where}: expected a whole number, got {value!r}")
        return int(value)
    return float(value)


def _rms_over_cameras(value: Any, where: str) -> float | None:
    """``residual_rms_px`` is ``{cam: px}``: the archive keeps the RMS over the cameras."""
    if value is None:
        return None
    if not isinstance(value, Mapping):
        return _number(value, where, False)
    per_cam = [_number(v, f"{where}.{cam}", False) for cam, v in value.items()]
    finite = [v for v in per_cam if v is not None]
    return math.sqrt(sum(v * v for v in finite) / len(finite)) if finite else None


def extract_parameters(documents: Mapping[str, Mapping[str, Any] | None]) -> dict[str, float | int | None]:
    """Read every archived parameter from the documents of a results folder.

    Parameters
    ----------
    documents : mapping
        File name (``spatiotemporal.json``, ``scores.json``, ``fit.json``) → parsed JSON object,
        or None when the file is absent (its parameters are then None).

    Returns
    -------
    dict
        Parameter name → value (float, int for counts, or None when missing / null / non-finite).

    Raises
    ------
    InputError
        If a value has the wrong type; the message names the file and the key path.
    """
    values: dict[str, float | int | None] = {}
    for p in PARAMETERS:
        node: Any = documents.get(p.source)
        where = p.source
        for i, key in enumerate(p.path):
            if node is None:
                break
            if not isinstance(node, Mapping):
                raise InputError(f"{where}: expected an object with key {key!r}, got {node!r}")
            node = node.get(key)
            where = f"{p.source}: {'.'.join(p.path[: i + 1])}"
        if p.name == "residual_rms_px":
            values[p.name] = _rms_over_cameras(node, where)
        else:
            values[p.name] = _number(node, where, p.integer)
    if values["stride_period_s"] is None:  # fit.json of older versions: motion.period_s only
        motion = (documents.get(_FIT) or {}).get("motion")
        if isinstance(motion, Mapping):
            values["stride_period_s"] = _number(motion.get("period_s"), f"{_FIT}: motion.period_s", False)
    return values


_WHERE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|!=|=|<|>)\s*(\S+)\s*$")

#: Comparison operators of ``--where``.
OPERATORS: tuple[str, ...] = ("<", "<=", ">", ">=", "=", "==", "!=")


def check_parameter(name: str, what: str = "parameter") -> str:
    """Return ``name`` if it is an archived parameter, else raise an InputError listing them."""
    if name not in PARAMETER_NAMES:
        raise InputError(f"unknown {what} {name!r}; known: {', '.join(PARAMETER_NAMES)}")
    return name


def parse_where(text: str) -> tuple[str, str, float]:
    """Parse a filter ``"<parameter> <op> <number>"``, e.g. ``"cadence_steps_per_min>100"``.

    Parameters
    ----------
    text : str
        The condition; ``op`` is one of ``< <= > >= = == !=``.

    Returns
    -------
    tuple
        ``(parameter, op, value)`` with ``=`` normalised to ``==``.

    Raises
    ------
    InputError
        If the text is not of that form, the parameter is unknown or the value not a number.
    """
    m = _WHERE.match(text)
    if not m:
        raise InputError(f"--where {text!r}: expected PARAMETER OP NUMBER, e.g. 'cadence_steps_per_min>100'")
    name, op, raw = m.groups()
    check_parameter(name, "--where parameter")
    try:
        value = float(raw)
    except ValueError:
        raise InputError(f"--where {text!r}: {raw!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"--where {text!r}: {raw!r} is not a finite number")
    return name, "==" if op == "=" else op, value
