"""Marker names and the rules that make joint centres of them (c3d and TRC, :mod:`gaitfit.io.mocap`).

- :func:`joints_from_markers`: hips by Harrington et al. (2007) from the ASIS markers and the
  sacrum, knee and ankle medial of the lateral markers by half a default joint width plus a
  marker (the Plug-in Gait defaults) — what a c3d without its modelled outputs and a TRC of a
  lab's anatomical markers both give.
- :func:`side_match`, :func:`trc_joints`: markers found by common names and aliases, the side by
  a prefix or suffix.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ANKLE_OFFSET_M",
    "KNEE_OFFSET_M",
    "SACRUM",
    "TRC_JOINT_NAMES",
    "TRC_MARKERS",
    "harrington_hips",
    "joints_from_markers",
    "side_match",
    "trc_joints",
]


def _unit(v: NDArray) -> NDArray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def harrington_hips(lasi: NDArray, rasi: NDArray, sacr: NDArray) -> tuple[NDArray, NDArray]:
    """Hip-joint centres of Harrington et al. (2007) from the ASIS markers and the sacrum (m)."""
    mid = 0.5 * (lasi + rasi)
    z = _unit(rasi - lasi)  # right
    x = mid - sacr
    x = _unit(x - np.sum(x * z, axis=-1, keepdims=True) * z)  # anterior
    y = np.cross(z, x)  # superior
    pw = np.linalg.norm(rasi - lasi, axis=-1, keepdims=True)
    pd = np.linalg.norm(mid - sacr, axis=-1, keepdims=True)
    ax, ay, az = -0.24 * pd - 0.0099, -0.30 * pw - 0.0109, 0.33 * pw + 0.0073  # (mm constants in m)
    right = mid + ax * x + ay * y + az * z
    left = mid + ax * x + ay * y - az * z
    return left, right


#: Lateral knee and ankle markers sit this far (m) from the joint centre: half a default knee
#: (100 mm) and ankle (70 mm) width plus a 7 mm marker radius, as the Plug-in Gait defaults.
KNEE_OFFSET_M, ANKLE_OFFSET_M = 0.057, 0.042


def joints_from_markers(m: dict[str, NDArray]) -> dict[str, NDArray]:
    """Hip, knee and ankle centres of both legs from pelvis and lateral leg markers (m).

    ``m`` holds ``lasi rasi sacr knee_l ankle_l knee_r ankle_r`` (the sacrum, or the PSIS
    midpoint): hips by Harrington, knee and ankle offset medially (along LASI→RASI) from the
    lateral markers by :data:`KNEE_OFFSET_M`, :data:`ANKLE_OFFSET_M`.
    """
    hl, hr = harrington_hips(m["lasi"], m["rasi"], m["sacr"])
    right = _unit(m["rasi"] - m["lasi"])
    out = {"hip_l": hl, "hip_r": hr}
    for s, medial in (("l", right), ("r", -right)):
        out[f"knee_{s}"] = m[f"knee_{s}"] + KNEE_OFFSET_M * medial
        out[f"ankle_{s}"] = m[f"ankle_{s}"] + ANKLE_OFFSET_M * medial
    return out


def side_match(name: str, side: str, words: Sequence[str]) -> bool:
    """``name`` is one of ``words`` with a prefix or suffix of ``side`` (l: L/Left, r: R/Right).

    Case, underscores, spaces, colons, dots and dashes are ignored: ``R.ASIS``, ``RASIS``,
    ``Right_ASIS``, ``asis_r`` all match ``("asis",)`` on the right.
    """
    n = name.lower()
    for ch in "_ :.-":
        n = n.replace(ch, "")
    for pre in ("left", "l") if side == "l" else ("right", "r"):
        if n.startswith(pre) and n[len(pre) :] in words:
            return True
        if n.endswith(pre) and n[: -len(pre)] in words:
            return True
    return False


#: Joint-centre names of a TRC (Pose2Sim, OpenSim), per joint, most specific first.
TRC_JOINT_NAMES = {
    "hip": ("hip", "hjc", "hipjc"),
    "knee": ("knee", "kjc", "kneejc", "fe"),
    "ankle": ("ankle", "ajc", "anklejc", "ti"),
    "heel": ("heel", "hee"),
    "toe": ("bigtoe", "toe", "bigtoes"),
}

#: Anatomical markers of a lab's TRC (OpenSim-style ``R.ASIS``, Plug-in-Gait-style ``RASI`` …),
#: the side given by an L/R/Left/Right prefix or suffix; the sacrum has no side.
TRC_MARKERS = {
    "asis": ("asis", "asi"),
    "psis": ("psis", "psi"),
    "knee": ("knee", "kne", "latknee", "kneelat", "lfe", "latepicondyle"),
    "ankle": ("ankle", "ank", "latankle", "anklelat", "lmal", "latmalleolus", "malleolus"),
    "heel": ("heel", "hee", "calc"),
    "toe": ("toe", "bigtoe", "mt2", "met2", "toetip"),
}
SACRUM = ("sacr", "sacrum", "s2", "vsacral", "sacral")


def _find(markers: Sequence[str], side: str | None, words: Sequence[str]) -> int | None:
    if side is None:
        plain = ["".join(ch for ch in n.lower() if ch.isalnum()) for n in markers]
        return next((i for i, n in enumerate(plain) if n in words), None)
    return next((i for w in words for i, n in enumerate(markers) if side_match(n, side, (w,))), None)


def trc_joints(names: Sequence[str], points: NDArray) -> tuple[dict[str, NDArray], list[str], bool]:
    """The joints of ``joints.csv`` (hip … toe per side, m) from a TRC's markers, found by name.

    With the pelvis markers (both ASIS, and the sacrum or both PSIS) the markers are a lab's
    anatomical set and the joint centres follow from :func:`joints_from_markers`; else the file
    holds joint centres (:data:`TRC_JOINT_NAMES`), taken as they are, nan where one is missing.

    Returns
    -------
    joints : dict of str to ndarray (F, 3)
    missing : list of str
        The markers not found, as a message names them (``R.Knee (or RKNE)``; ``LHeel``).
    anatomical : bool
        The file is an anatomical marker set.
    """
    P = np.asarray(points, dtype=float)
    asis = {s: _find(names, s, TRC_MARKERS["asis"]) for s in "lr"}
    psis = {s: _find(names, s, TRC_MARKERS["psis"]) for s in "lr"}
    sacrum = _find(names, None, SACRUM)
    missing: list[str] = []
    if None not in asis.values() and (sacrum is not None or None not in psis.values()):
        sacr = P[:, sacrum] if sacrum is not None else 0.5 * (P[:, psis["l"]] + P[:, psis["r"]])
        markers = {"lasi": P[:, asis["l"]], "rasi": P[:, asis["r"]], "sacr": sacr}
        feet: dict[str, NDArray] = {}
        for s, S in (("l", "L"), ("r", "R")):
            for kind in ("knee", "ankle", "heel", "toe"):
                idx = _find(names, s, TRC_MARKERS[kind])
                if idx is None:
                    missing.append(f"{S}.{kind.capitalize()} (or {S}{TRC_MARKERS[kind][1].upper()})")
                    continue
                (markers if kind in ("knee", "ankle") else feet)[f"{kind}_{s}"] = P[:, idx]
        return ({} if missing else {**joints_from_markers(markers), **feet}), missing, True
    joints = {}
    for s in "lr":
        for kind in ("hip", "knee", "ankle", "heel", "toe"):
            idx = _find(names, s, TRC_JOINT_NAMES[kind])
            if idx is None:
                missing.append(f"{'L' if s == 'l' else 'R'}{kind.capitalize()}")
            joints[f"{kind}_{s}"] = P[:, idx] if idx is not None else np.full((P.shape[0], 3), np.nan)
    return joints, missing, False
