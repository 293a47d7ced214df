"""The gait phase from heel strikes marked by the user (Calow 2005, ch. 9.4.1, R9.5 c; ``--init FILE.toml``).

Where the automatic phase is not to be trusted (a limp, a walking aid, legs hidden by a long
coat), the user marks the heel strikes — frame numbers, sub-frame allowed — in a small TOML file::

    # gaitfit: heel strikes marked by hand
    [phase]
    right_heel_strikes = [12, 39.5]
    left_heel_strikes = [26]
    # stride_s = 1.07   # needed only when a single heel strike is given

The phase θ_t counts strides since a right heel strike (DESIGN §5: integer at every right heel
strike, half-integer at every left one); between the marks it is linear, beyond them it goes on
at the mean rate of the marks (or 1/``stride_s``). Everything else of the start — path, heading,
body height, which frames are seen — still comes from the images.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import InputError

__all__ = ["manual_phase", "read_heel_strikes"]


def _numbers(path: Path, key: str, value: object) -> list[float]:
    if not isinstance(value, list) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value
    ):
        raise InputError(f"{path}: [phase] {key} must be a list of frame numbers, got {value!r}")
    return [float(v) for v in value]


def read_heel_strikes(path: str | Path) -> tuple[list[tuple[float, str]], float | None]:
    """The marked heel strikes [(frame, side 'r'|'l')] in frame order and the stride time (s) if given.

    Raises
    ------
    InputError
        Not readable or not TOML, no ``[phase]`` table, no heel strike, a value that is not a frame
        number, unknown keys, or a stride time that is not positive.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML ({exc})") from None
    table = data.get("phase")
    if not isinstance(table, dict):
        raise InputError(f"{p}: no [phase] table with right_heel_strikes / left_heel_strikes")
    unknown = sorted(set(table) - {"right_heel_strikes", "left_heel_strikes", "stride_s"})
    if unknown:
        raise InputError(f"{p}: [phase] has unknown key {unknown[0]!r}")
    events = [(f, "r") for f in _numbers(p, "right_heel_strikes", table.get("right_heel_strikes", []))]
    events += [(f, "l") for f in _numbers(p, "left_heel_strikes", table.get("left_heel_strikes", []))]
    if not events:
        raise InputError(f"{p}: [phase] marks no heel strike")
    stride = table.get("stride_s")
    if stride is not None and not (isinstance(stride, (int, float)) and not isinstance(stride, bool)
                                   and math.isfinite(stride) and stride > 0):  # fmt: skip
        raise InputError(f"{p}: [phase] stride_s must be a stride time > 0 in seconds, got {stride!r}")
    return sorted(events), None if stride is None else float(stride)


def manual_phase(path: str | Path, n_frames: int, fps: float) -> NDArray:
    """θ_t (F,) from the heel strikes marked in ``path``: strides since a right heel strike.

    Raises
    ------
    InputError
        As :func:`read_heel_strikes`; a mark outside the trial's frames; two marks on one frame;
        a single mark without ``stride_s``; marks implying a stride outside 0.4–3 s.
    """
    p = Path(path)
    events, stride_s = read_heel_strikes(p)
    frames = np.array([f for f, _ in events])
    if frames.min() < 0 or frames.max() > n_frames - 1:
        bad = frames.min() if frames.min() < 0 else frames.max()
        raise InputError(f"{p}: a heel strike at frame {bad:g} is outside the frames 0–{n_frames - 1}")
    if np.any(np.diff(frames) <= 0):
        same = frames[np.flatnonzero(np.diff(frames) <= 0)[0]]
        raise InputError(f"{p}: two heel strikes on frame {same:g}")
    # right heel strikes on integers, left ones half a stride on; the same side twice: a stride
    value = [0.0 if events[0][1] == "r" else 0.5]
    for (_, a), (_, b) in zip(events[:-1], events[1:], strict=True):
        value.append(value[-1] + (0.5 if a != b else 1.0))
    v = np.array(value)
    if frames.size >= 2:
        rate = (v[-1] - v[0]) / (frames[-1] - frames[0])  # strides per frame
    elif stride_s is not None:
        rate = 1.0 / (stride_s * fps)
    else:
        raise InputError(f"{p}: one heel strike marked; mark another or give [phase] stride_s")
    if not 0.4 <= 1.0 / (rate * fps) <= 3.0:
        raise InputError(f"{p}: the marks imply a stride of {1.0 / (rate * fps):.2f} s (expected 0.4–3 s)")
    t = np.arange(n_frames, dtype=float)
    theta = np.interp(t, frames, v)
    theta[t < frames[0]] = v[0] + (t[t < frames[0]] - frames[0]) * rate
    theta[t > frames[-1]] = v[-1] + (t[t > frames[-1]] - frames[-1]) * rate
    return theta
