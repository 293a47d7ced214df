"""Gait events from foot–floor contact, spatio-temporal parameters, comparison with recorded events.

Used for the ground truth of synthetic trials (DESIGN §5 ``events.csv``, ``spatiotemporal.json``)
and to check fitted recordings against the events stored in their c3d files (R1.1, R1.2, R11.4).

Contact of a foot begins when its heel landmark comes below ``height_m`` above the foot's
stance level (median of its lowest sole point over the lowest 30 % of frames, ≈ 0 on the
floor z = 0) — or below
twice that while moving vertically slower than ``speed_m_s`` — and ends when both the heel and
the toe landmark are above ``height_m``: a toe passing close to the floor in mid-swing does not
start a contact. Runs of contact or swing shorter than ``min_phase_s`` are merged into their
neighbours. A heel strike is the sub-frame instant (linear interpolation) where the heel crosses
the threshold downwards, a toe off where the lowest sole point crosses it upwards; contacts
touching the first or last frame yield no event at that end.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, landmark_positions

__all__ = ["Event", "compare_events", "contact_events", "spatiotemporal"]

Event = tuple[str, str, float, float]
"""``(side 'l'|'r', event 'heel_strike'|'toe_off', frame (sub-frame float), time_s)``."""


def _runs(mask: NDArray) -> list[tuple[int, int, bool]]:
    """(start, end exclusive, value) of the runs of a boolean array."""
    out = []
    i = 0
    while i < mask.size:
        j = i
        while j < mask.size and mask[j] == mask[i]:
            j += 1
        out.append((i, j, bool(mask[i])))
        i = j
    return out


def _clean(mask: NDArray, min_len: int) -> NDArray:
    """Flip interior runs shorter than ``min_len`` frames (shortest first) until none is left."""
    m = mask.copy()
    while True:
        runs = _runs(m)
        short = [r for k, r in enumerate(runs) if 0 < k < len(runs) - 1 and r[1] - r[0] < min_len]
        if not short:
            return m
        a, b, v = min(short, key=lambda r: r[1] - r[0])
        m[a:b] = not v


def _crossing(s: NDArray, thr: float, i: int) -> float:
    """Sub-frame position where s crosses thr between frames i−1 and i."""
    a, b = s[i - 1] - thr, s[i] - thr
    if a == b:
        return float(i)
    return float(i - 1 + np.clip(a / (a - b), 0.0, 1.0))


def contact_events(
    model: BodyModel,
    x: ArrayLike,
    lengths: ArrayLike,
    fps: float,
    *,
    height_m: float = 0.01,
    speed_m_s: float = 0.1,
    min_phase_s: float = 0.08,
) -> list[Event]:
    """Heel strikes and toe offs from the contact of the model's heel/toe landmarks with the floor.

    Parameters
    ----------
    model : BodyModel
        A model with landmarks ``heel_l toe_l heel_r toe_r`` (the ``legs`` model).
    x : array_like, shape (F, n_dof)
        States per frame.
    lengths : array_like, shape (n_lengths,)
        Segment lengths (m).
    fps : float
        Frame rate (Hz).
    height_m : float, default 0.01
        Contact threshold above the foot's stance level (m).
    speed_m_s : float, default 0.1
        Below twice ``height_m``, a sole point slower than this vertically also counts as contact.
    min_phase_s : float, default 0.08
        Shorter contacts or swings are merged away.

    Returns
    -------
    list of (side, event, frame, time_s)
        Sorted by frame.
    """
    x = np.asarray(x, dtype=float)
    P = landmark_positions(model, x, lengths, ("heel_l", "toe_l", "heel_r", "toe_r"))[..., 2]
    min_len = max(2, int(round(min_phase_s * fps)))
    events: list[Event] = []
    for k, side in enumerate("lr"):
        heel, toe = P[:, 2 * k], P[:, 2 * k + 1]
        s = np.minimum(heel, toe)
        level = float(np.median(s[s <= np.quantile(s, 0.3)]))  # the foot's stance level
        thr = level + height_m
        vz = np.gradient(heel) * fps if heel.size > 1 else np.zeros_like(heel)
        # swing → stance only when the heel comes down; stance → swing when the whole sole is up
        on = (heel < thr) | ((heel < level + 2 * height_m) & (np.abs(vz) < speed_m_s))
        contact = np.zeros(s.size, bool)
        state = bool(s[0] < thr)
        for i in range(s.size):
            state = (s[i] < thr) if state else bool(on[i])
            contact[i] = state
        contact = _clean(contact, min_len)
        for a, b, v in _runs(contact):
            if not v:
                continue
            if a > 0:
                f = _crossing(heel, thr, a) if heel[a - 1] >= thr > heel[a] else float(a) - 0.5
                events.append((side, "heel_strike", f, f / fps))
            if b < s.size:
                f = _crossing(s, thr, b) if s[b - 1] < thr <= s[b] else float(b) - 0.5
                events.append((side, "toe_off", f, f / fps))
    events.sort(key=lambda e: e[2])
    return events


def _interp(points: NDArray, frame: float) -> NDArray:
    i0 = int(np.clip(np.floor(frame), 0, points.shape[0] - 1))
    i1 = min(i0 + 1, points.shape[0] - 1)
    a = float(np.clip(frame - i0, 0.0, 1.0))
    return (1 - a) * points[i0] + a * points[i1]


def _nanmean(values: Sequence[float]) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.mean(v)) if v.size else float("nan")


def spatiotemporal(events: Sequence[Event], joints: ArrayLike, names: Sequence[str], fps: float) -> dict:
    """Spatio-temporal parameters (DESIGN §5 ``spatiotemporal.json``, R1.2, R11.4).

    Definitions: stride = consecutive heel strikes of one side; cadence = 2 steps per mean stride
    time; stride length = horizontal distance between the heel positions at those heel strikes;
    speed = mean stride length / mean stride time (≈ 0 on a treadmill: what the cameras see); step
    length of side s = distance along the walking direction from the other heel to heel s at the
    heel strike of s; step width = the distance across the walking direction between the heels at
    each heel strike; stance % = (toe off − heel strike)/stride time; double support % of side s =
    the two double-support periods inside a stride of s (heel strike s → toe off of the other,
    heel strike of the other → toe off s) as % of its stride time.

    Parameters
    ----------
    events : sequence of (side, event, frame, time_s)
    joints : array_like, shape (F, J, 3)
        Joint trajectories (m); must include ``heel_l`` and ``heel_r``.
    names : sequence of str, length J
        Joint names.
    fps : float
        Frame rate (Hz).

    Returns
    -------
    dict
        ``cadence_steps_per_min, speed_m_s, stride_length_m, step_length_m {l, r}, step_width_m,
        stance_pct, swing_pct, double_support_pct {l, r}``, plus ``per_side`` ({l, r}: stance_pct,
        swing_pct, stride_length_m, stride_time_s, n_strides); nan where the events do not allow
        a value.
    """
    J = np.asarray(joints, dtype=float)
    names = list(names)
    heel = {s: J[:, names.index(f"heel_{s}")] for s in "lr"}
    hs = {s: sorted(e[2] for e in events if e[0] == s and e[1] == "heel_strike") for s in "lr"}
    to = {s: sorted(e[2] for e in events if e[0] == s and e[1] == "toe_off") for s in "lr"}
    # walking direction from the heel displacement, else the hip midpoint, else +x
    disp = np.zeros(2)
    for s in "lr":
        if len(hs[s]) >= 2:
            disp += _interp(heel[s], hs[s][-1])[:2] - _interp(heel[s], hs[s][0])[:2]
    if np.linalg.norm(disp) < 1e-6 and "hip_l" in names and "hip_r" in names:
        lr = np.nanmean(J[:, names.index("hip_l")] - J[:, names.index("hip_r")], axis=0)
        disp = np.array([lr[1], -lr[0]])
    d = disp / np.linalg.norm(disp) if np.linalg.norm(disp) > 1e-9 else np.array([1.0, 0.0])
    perp = np.array([-d[1], d[0]])
    per_side = {}
    stride_t, stride_l, steps, widths = [], [], {"l": [], "r": []}, []
    for s, o in (("l", "r"), ("r", "l")):
        st, sl, stance, ds = [], [], [], []
        for a, b in zip(hs[s][:-1], hs[s][1:], strict=False):
            st.append((b - a) / fps)
            sl.append(float(np.linalg.norm(_interp(heel[s], b)[:2] - _interp(heel[s], a)[:2])))
            t_off = [t for t in to[s] if a < t < b]
            if t_off:
                stance.append(100.0 * (t_off[0] - a) / (b - a))
            o_off = [t for t in to[o] if a < t < b]
            o_on = [t for t in hs[o] if a < t < b]
            if t_off and o_off and o_on:
                ds.append(100.0 * ((o_off[0] - a) + max(t_off[0] - o_on[0], 0.0)) / (b - a))
        for f in hs[s]:
            v = _interp(heel[s], f)[:2] - _interp(heel[o], f)[:2]
            steps[s].append(float(v @ d))
            widths.append(abs(float(v @ perp)))
        stride_t += st
        stride_l += sl
        per_side[s] = {
            "stance_pct": _nanmean(stance),
            "swing_pct": 100.0 - _nanmean(stance),
            "stride_length_m": _nanmean(sl),
            "stride_time_s": _nanmean(st),
            "n_strides": len(st),
            "double_support_pct": _nanmean(ds),
        }
    T = _nanmean(stride_t)
    cadence = 120.0 / T if T > 0 else float("nan")
    speed = _nanmean(stride_l) / T if T > 0 else float("nan")
    # shorter than a stride: cadence from the step times (alternating heel strikes), speed from
    # the step lengths over them
    all_hs = sorted((f, s) for s in "lr" for f in hs[s])
    step_pairs = [(a, b) for a, b in zip(all_hs[:-1], all_hs[1:], strict=False) if a[1] != b[1]]
    if not np.isfinite(cadence) and step_pairs:
        step_t = [(b[0] - a[0]) / fps for a, b in step_pairs]
        cadence = 60.0 / float(np.mean(step_t))
        step_l = [
            float((_interp(heel[b[1]], b[0])[:2] - _interp(heel[a[1]], b[0])[:2]) @ d) for a, b in step_pairs
        ]
        speed = float(np.mean(step_l)) / float(np.mean(step_t))
    stance_all = _nanmean([per_side[s]["stance_pct"] for s in "lr" if np.isfinite(per_side[s]["stance_pct"])])
    return {
        "cadence_steps_per_min": cadence,
        "speed_m_s": speed,
        "stride_length_m": _nanmean(stride_l),
        "step_length_m": {s: _nanmean(steps[s]) for s in "lr"},
        "step_width_m": _nanmean(widths),
        "stance_pct": stance_all,
        "swing_pct": 100.0 - stance_all,
        "double_support_pct": {s: per_side[s]["double_support_pct"] for s in "lr"},
        "per_side": per_side,
    }


def compare_events(truth: Sequence[Sequence], recorded: Sequence[Sequence], tolerance_frames: float) -> dict:
    """Match events of the same side and kind and report their frame differences.

    Parameters
    ----------
    truth, recorded : sequence of (side, event, frame, ...)
        Events; extra fields (e.g. ``time_s``) are ignored.
    tolerance_frames : float
        Largest |Δframe| for a match.

    Returns
    -------
    dict
        ``pairs`` list of (side, event, truth_frame, recorded_frame, diff = truth − recorded),
        ``unmatched_truth``, ``unmatched_recorded`` (lists of events), ``max_abs_diff``,
        ``mean_diff`` (nan without pairs), ``all_matched`` (every recorded event found).
    """
    pairs = []
    used: set[int] = set()
    unmatched_rec = []
    for r in recorded:
        best, best_d = None, None
        for i, t in enumerate(truth):
            if i in used or t[0] != r[0] or t[1] != r[1]:
                continue
            dd = float(t[2]) - float(r[2])
            if abs(dd) <= tolerance_frames and (best_d is None or abs(dd) < abs(best_d)):
                best, best_d = i, dd
        if best is None:
            unmatched_rec.append(tuple(r))
        else:
            used.add(best)
            pairs.append((r[0], r[1], float(truth[best][2]), float(r[2]), best_d))
    diffs = np.array([p[4] for p in pairs])
    return {
        "pairs": pairs,
        "unmatched_truth": [tuple(t) for i, t in enumerate(truth) if i not in used],
        "unmatched_recorded": unmatched_rec,
        "max_abs_diff": float(np.max(np.abs(diffs))) if diffs.size else float("nan"),
        "mean_diff": float(np.mean(diffs)) if diffs.size else float("nan"),
        "all_matched": not unmatched_rec,
    }
