"""Gait events from foot–floor contact, spatio-temporal parameters, comparison with recorded events.

Used for the ground truth of synthetic trials (DESIGN §5 ``events.csv``, ``spatiotemporal.json``)
and to check fitted recordings against the events stored in their c3d files (R1.1, R1.2, R11.4).

A sole point (heel or toe) touches the floor while it is less than ``height_m`` (3 cm) above the
foot's stance level (median of its lowest sole point over the lowest 30 % of frames, ≈ 0 on the
floor z = 0) *and* moves horizontally slower than ``speed_m_s`` (0.5 m/s; the toe point
``toe_speed_m_s``, 0.75 m/s) relative to the floor — on a treadmill relative to the belt, whose
velocity is the median velocity of the lowest sole point while it is down. A foot is in contact
while either point touches. The speed condition is what separates stance from a toe passing low
over the floor in swing, which it does at 2–4 m/s. Both conditions are one margin,
max((z − level − h)/h, (v − v_max)/v_max) < 0, so an event is the sub-frame instant (linear
interpolation) where the smaller margin of the two points crosses zero. Runs of contact or swing
shorter than ``min_phase_s`` are merged into their neighbours; contacts touching the first or last
frame yield no event at that end.

Against the force-plate / Vicon events of ``test_small.c3d`` and ``treadmill_events.c3d`` (100 Hz)
the rule's heel strikes are 1.9 and 1.4 frames from the recorded ones (mean absolute) and its toe
offs 2.7 and 3.1 frames late; 2, 3 or 4 cm make no difference there (the speed condition does the
work), but 3 cm tolerates the 1–3 cm errors of a fitted heel height in early stance that made 2 cm
miss heel strikes on a synthetic treadmill. The toe's own, higher speed limit makes the toe off
well-conditioned: a trailing toe that creeps while the foot unloads (0.4–0.6 m/s over 5 frames in
the synthetic mean gait, whose rigid foot rolls about its toe) crossed the 0.5 m/s limit at a
shallow angle, so that 1 cm/s of fit error moved a toe off by 4 frames; at 0.75 m/s the limit
falls in the steep rise of the lift-off (0.4 → 1.9 m/s in one frame at 50 Hz). It costs 0.4 and
1.0 frames (4–10 ms) of toe-off lateness against the force plates above (2.3 and 2.1 frames at
0.5 m/s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, landmark_positions

__all__ = [
    "Event",
    "compare_events",
    "contact_events",
    "contact_events_from_points",
    "detect_events",
    "not_a_walk",
    "phase_consistency",
    "spatiotemporal",
]

#: What a walk has, pathological ones included (outside: running, sitting, standing, a bad fit):
#: every foot on the ground for more than half its stride (double support; running < 40 %), the
#: feet side by side less than this far apart (normal 0.05–0.15 m, a wide-based gait ≈ 0.3 m).
WALK_STANCE_PCT = (45.0, 90.0)
WALK_MAX_STEP_WIDTH_M = 0.45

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
    """Flip runs shorter than ``min_len`` frames (shortest first) until none is left.

    A run at either end counts when it is shorter than half of that (at least 2 frames): a single
    frame of swing before a contact is fit noise, not a swing, and must not give a heel strike on
    the second frame of a trial; a longer one may be the end of a real phase.
    """
    m = mask.copy()
    edge = max(2, min_len // 2)
    while True:
        runs = _runs(m)
        last = len(runs) - 1
        short = [r for k, r in enumerate(runs)
                 if last > 0 and r[1] - r[0] < (min_len if 0 < k < last else edge)]  # fmt: skip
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
    **rule: float,
) -> list[Event]:
    """Heel strikes and toe offs of a motion of the ``legs`` model (:func:`contact_events_from_points`).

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
    **rule
        ``height_m``, ``speed_m_s``, ``toe_speed_m_s``, ``min_phase_s`` of :func:`contact_events_from_points`.

    Returns
    -------
    list of (side, event, frame, time_s)
        Sorted by frame.
    """
    P = landmark_positions(model, np.asarray(x, dtype=float), lengths, ("heel_l", "toe_l", "heel_r", "toe_r"))
    return contact_events_from_points(P[:, [0, 2]], P[:, [1, 3]], fps, **rule)


def contact_events_from_points(
    heel: ArrayLike,
    toe: ArrayLike,
    fps: float,
    *,
    height_m: float = 0.03,
    speed_m_s: float = 0.5,
    toe_speed_m_s: float = 0.75,
    min_phase_s: float = 0.08,
) -> list[Event]:
    """Heel strikes and toe offs from the heel and toe sole points (the rule of the module docstring).

    Parameters
    ----------
    heel, toe : array_like, shape (F, 2, 3)
        World positions (m) of the heel and toe sole points, left then right; no NaN.
    fps : float
        Frame rate (Hz).
    height_m : float, default 0.03
        A sole point touches the floor when it is less than this above the foot's stance level …
    speed_m_s : float, default 0.5
        … and moves horizontally slower than this relative to the floor (the belt on a treadmill);
    toe_speed_m_s : float, default 0.75
        the same limit for the toe point.
    min_phase_s : float, default 0.08
        Shorter contacts or swings are merged away.

    Returns
    -------
    list of (side, event, frame, time_s)
        Sorted by frame.
    """
    H = np.asarray(heel, dtype=float)
    T = np.asarray(toe, dtype=float)
    n = H.shape[0]
    min_len = max(2, int(round(min_phase_s * fps)))
    events: list[Event] = []
    if n < 3:
        return events
    for k, side in enumerate("lr"):
        pts = np.stack([H[:, k], T[:, k]])  # (2, F, 3)
        z = pts[..., 2]
        s = z.min(axis=0)
        level = float(np.median(s[s <= np.quantile(s, 0.3)]))  # the foot's stance level
        v = np.gradient(pts[..., :2], axis=1) * fps  # (2, F, 2) horizontal velocities
        lowest = v[np.argmin(z, axis=0), np.arange(n)]
        near = s < level + 0.5 * height_m
        belt = np.median(lowest[near], axis=0) if near.sum() >= 3 else np.zeros(2)
        speed = np.linalg.norm(v - belt, axis=-1)
        # < 0 while a point touches: low enough and still enough; the foot touches with either point
        v_max = np.array([[speed_m_s], [toe_speed_m_s]])
        margin = np.maximum((z - level - height_m) / height_m, (speed - v_max) / v_max).min(axis=0)
        contact = _clean(margin < 0.0, min_len)
        for a, b, on in _runs(contact):
            if not on:
                continue
            if a > 0:
                f = _crossing(margin, 0.0, a)
                events.append((side, "heel_strike", f, f / fps))
            if b < n:
                f = _crossing(margin, 0.0, b)
                events.append((side, "toe_off", f, f / fps))
    events.sort(key=lambda e: e[2])
    return events


def _fill_gaps(P: NDArray, max_gap: int) -> tuple[NDArray, NDArray]:
    """Interpolate NaN runs of at most ``max_gap`` frames (per column); mask of frames still missing."""
    P = P.copy()
    flat = P.reshape(P.shape[0], -1)
    bad = ~np.isfinite(flat).all(axis=1)
    idx = np.arange(P.shape[0])
    for a, b, missing in _runs(bad):
        if missing and a > 0 and b < P.shape[0] and b - a <= max_gap:
            for c in range(flat.shape[1]):
                flat[a:b, c] = np.interp(idx[a:b], [a - 1, b], [flat[a - 1, c], flat[b, c]])
            bad[a:b] = False
    return P, bad


def _zeni_events(
    heel: NDArray, toe: NDArray, hip_mid: NDArray, fps: float, min_phase_s: float
) -> list[Event]:
    """Events by Zeni et al. (2008), sub-frame by a parabola through the extremum.

    Heel strike at the heel's most forward, toe off at the toe's most backward position relative
    to the hip midpoint along the walking direction.
    """
    d = np.median(np.gradient(hip_mid[:, :2], axis=0), axis=0) * fps
    if np.linalg.norm(d) < 0.25:  # on a treadmill (< 0.25 m/s over ground) the stance feet move backwards
        d = -np.median(np.gradient(heel[:, :, :2], axis=0).reshape(-1, 2), axis=0)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    gap = max(2, int(round(min_phase_s * fps)))
    events: list[Event] = []
    for k, side in enumerate("lr"):
        for kind, sig in (("heel_strike", (heel[:, k, :2] - hip_mid[:, :2]) @ d),
                          ("toe_off", -((toe[:, k, :2] - hip_mid[:, :2]) @ d))):
            for i in range(1, sig.size - 1):
                lo, hi = max(0, i - gap), min(sig.size, i + gap + 1)
                if sig[i] == sig[lo:hi].max() and sig[i] > sig[i - 1] and sig[i] >= sig[i + 1]:
                    den = sig[i - 1] - 2 * sig[i] + sig[i + 1]
                    f = i + (0.5 * (sig[i - 1] - sig[i + 1]) / den if den < 0 else 0.0)
                    events.append((side, kind, float(f), float(f) / fps))
    events.sort(key=lambda e: e[2])
    return events


def _alternate(events: Sequence[Event]) -> bool:
    """Every side's events alternate heel strike / toe off."""
    for s in "lr":
        kinds = [e[1] for e in events if e[0] == s]
        if any(a == b for a, b in zip(kinds[:-1], kinds[1:], strict=False)):
            return False
    return True


def detect_events(
    joints: ArrayLike,
    names: Sequence[str],
    fps: float,
    *,
    max_gap_s: float = 0.2,
    min_phase_s: float = 0.08,
) -> tuple[list[Event], dict]:
    """Gait events of a fitted motion: the contact rule on the fitted heel and toe points, else Zeni.

    Frames without a fit (NaN) are bridged by linear interpolation up to ``max_gap_s``; longer gaps
    split the trial and each part is searched alone (no event at a part's ends). The contact rule
    (:func:`contact_events_from_points`) is used when it finds a heel strike on each side with
    heel strikes and toe offs alternating; otherwise the kinematic rule of Zeni et al. (2008).

    Parameters
    ----------
    joints : array_like, shape (F, J, 3)
        Joint trajectories (m) with ``hip_l hip_r heel_l toe_l heel_r toe_r`` among ``names``.
    names : sequence of str
    fps : float

    Returns
    -------
    events : list of (side, event, frame, time_s)
    info : dict
        ``method`` ("contact" or "zeni"), ``parts`` (list of [first, last] frame of the parts
        searched), ``bridged_frames`` (frames filled by interpolation).
    """
    J = np.asarray(joints, dtype=float)
    names = list(names)
    ix = {n: names.index(n) for n in ("hip_l", "hip_r", "heel_l", "toe_l", "heel_r", "toe_r")}
    P = J[:, [ix["heel_l"], ix["heel_r"], ix["toe_l"], ix["toe_r"], ix["hip_l"], ix["hip_r"]]]
    filled, missing = _fill_gaps(P, max(1, int(round(max_gap_s * fps))))
    bridged = np.flatnonzero(~np.isfinite(P.reshape(len(P), -1)).all(axis=1) & ~missing)
    parts = [(a, b) for a, b, bad in _runs(missing) if not bad and b - a >= 3] if missing.size else []

    def run(rule: str) -> list[list[Event]]:
        out = []
        for a, b in parts:
            Q = filled[a:b]
            if rule == "contact":
                ev = contact_events_from_points(Q[:, 0:2], Q[:, 2:4], fps, min_phase_s=min_phase_s)
            else:
                ev = _zeni_events(Q[:, 0:2], Q[:, 2:4], 0.5 * (Q[:, 4] + Q[:, 5]), fps, min_phase_s)
            out.append([(s, e, f + a, (f + a) / fps) for s, e, f, _ in ev])
        return out

    def flat(per_part: list[list[Event]]) -> list[Event]:
        return sorted((e for part in per_part for e in part), key=lambda e: e[2])

    contact = run("contact")
    events, method = flat(contact), "contact"
    both = all(any(e[0] == s and e[1] == "heel_strike" for e in events) for s in "lr")
    if not (all(_alternate(part) for part in contact) and both):  # each part alone: gaps may hide events
        zeni = flat(run("zeni"))
        if zeni:
            events, method = zeni, "zeni"
    info = {"method": method, "parts": [[int(a), int(b - 1)] for a, b in parts],
            "bridged_frames": [int(f) for f in bridged]}
    return events, info


def phase_consistency(events: Sequence[Event], frames: ArrayLike, phase: ArrayLike) -> dict | None:
    """How well the motion model's gait phase θ_t agrees with the detected heel strikes.

    θ counts strides since a right heel strike, so frac(θ) should be the same at every right heel
    strike and half a cycle later at every left one. Returns the circular mean offset (cycles, in
    (−0.5, 0.5]) of frac(θ) at the right and at the left (minus 0.5) heel strikes, and the RMS
    deviation of the single strikes from that mean; None without θ or heel strikes.
    """
    frames = np.asarray(frames, dtype=float)
    phase = np.asarray(phase, dtype=float)
    ok = np.isfinite(phase)
    if ok.sum() < 2:
        return None
    out = {}
    for s, shift in (("r", 0.0), ("l", 0.5)):
        th = [float(np.interp(e[2], frames[ok], phase[ok])) for e in events
              if e[0] == s and e[1] == "heel_strike" and frames[ok][0] <= e[2] <= frames[ok][-1]]
        if not th:
            continue
        z = np.exp(2j * np.pi * (np.asarray(th) - shift))
        mean = float(np.angle(z.mean()) / (2 * np.pi))
        dev = (np.asarray(th) - shift - mean + 0.5) % 1.0 - 0.5
        out[s] = {"offset_cycles": mean, "rms_cycles": float(np.sqrt(np.mean(dev**2))), "n": len(th)}
    return out or None


def _interp(points: NDArray, frame: float) -> NDArray:
    i0 = int(np.clip(np.floor(frame), 0, points.shape[0] - 1))
    i1 = min(i0 + 1, points.shape[0] - 1)
    a = float(np.clip(frame - i0, 0.0, 1.0))
    return (1 - a) * points[i0] + a * points[i1]


def _nanmean(values: Sequence[float]) -> float:
    """Mean of the finite values (a stride at a frame without a fit has none), nan without any."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.mean(v)) if v.size else float("nan")


def _belt_velocity(heel: dict, hs: dict, to: dict, fps: float, min_speed_m_s: float = 0.2) -> NDArray:
    """Horizontal velocity (m/s) of the floor under the feet (a treadmill belt; else zero).

    The median velocity of the heel over the first half of every stance; zero below
    ``min_speed_m_s`` (over ground: a resting heel).
    """
    v = []
    for s in "lr":
        vel = np.gradient(heel[s][:, :2], axis=0) * fps if heel[s].shape[0] > 1 else np.zeros((1, 2))
        for a in hs[s]:
            off = [b for b in to[s] if b > a]
            if off:
                i0, i1 = int(np.ceil(a)), int(np.floor(a + 0.5 * (off[0] - a)))
                v += list(vel[i0 : i1 + 1])
    med = np.nanmedian(np.asarray(v), axis=0) if v else np.zeros(2)
    return med if np.all(np.isfinite(med)) and np.linalg.norm(med) >= min_speed_m_s else np.zeros(2)


def not_a_walk(st: dict) -> str | None:
    """Why the spatio-temporal parameters ``st`` (:func:`spatiotemporal`) are not a walk's, or None.

    A seated or standing subject, or one the fit lost, still gets contact events from feet that
    happen to move; their stance share and step width give it away (:data:`WALK_STANCE_PCT`,
    :data:`WALK_MAX_STEP_WIDTH_M`).
    """
    lo, hi = WALK_STANCE_PCT
    stance, width = st.get("stance_pct", math.nan), st.get("step_width_m", math.nan)
    odd = []
    if math.isfinite(stance) and not lo <= stance <= hi:
        odd.append(f"stance {stance:.0f} % of the stride (a walk: {lo:.0f}–{hi:.0f} %)")
    if math.isfinite(width) and width > WALK_MAX_STEP_WIDTH_M:
        odd.append(f"step width {width:.2f} m (a walk: under {WALK_MAX_STEP_WIDTH_M:.2f} m)")
    if not odd:
        return None
    return (
        "this does not look like walking: " + ", ".join(odd)
        + "; the gait outcomes (events, spatio-temporal parameters, scores) are not a gait's"
    )


def spatiotemporal(events: Sequence[Event], joints: ArrayLike, names: Sequence[str], fps: float) -> dict:
    """Spatio-temporal parameters (DESIGN §5 ``spatiotemporal.json``, R1.2, R11.4).

    Definitions: positions are taken on the floor, i.e. on a treadmill relative to the belt (its
    velocity is the median heel velocity in the first half of stance, reported as
    ``treadmill_belt_speed_m_s``, 0 over ground); stride = consecutive heel strikes of one side;
    cadence = 2 steps per mean stride time; stride length = horizontal distance between the heel
    positions at those heel strikes;
    speed = mean stride length / mean stride time (on a treadmill ≈ the belt speed); step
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
        swing_pct, stride_length_m, stride_time_s, n_strides) and ``symmetry_index_pct`` (step
        length and the per-side values: 100·(L − R)/mean); nan where the events do not allow a value.
    """
    J = np.asarray(joints, dtype=float)
    names = list(names)
    heel = {s: J[:, names.index(f"heel_{s}")] for s in "lr"}
    hs = {s: sorted(e[2] for e in events if e[0] == s and e[1] == "heel_strike") for s in "lr"}
    to = {s: sorted(e[2] for e in events if e[0] == s and e[1] == "toe_off") for s in "lr"}
    belt = _belt_velocity(heel, hs, to, fps)
    t = np.arange(J.shape[0], dtype=float)[:, None] / fps
    heel = {s: heel[s] - np.append(belt, 0.0) * t for s in "lr"}  # positions on the belt
    # walking direction from the heel displacement, else the hip midpoint, else +x; heel strikes at
    # a frame without a fit (nan) are skipped, or one nan would turn the direction into +x
    disp = np.zeros(2)
    for s in "lr":
        at = [p for p in (_interp(heel[s], f)[:2] for f in hs[s]) if np.all(np.isfinite(p))]
        if len(at) >= 2:
            disp += at[-1] - at[0]
    if np.linalg.norm(disp) < 1e-6 and "hip_l" in names and "hip_r" in names:
        lr = np.nanmean(J[:, names.index("hip_l")] - J[:, names.index("hip_r")], axis=0)
        disp = np.array([lr[1], -lr[0]])
    d = disp / np.linalg.norm(disp) if np.linalg.norm(disp) > 1e-9 else np.array([1.0, 0.0])
    perp = np.array([-d[1], d[0]])
    per_side = {}
    stride_t: list[float] = []
    stride_l: list[float] = []
    steps: dict[str, list[float]] = {"l": [], "r": []}
    widths: list[float] = []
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
        "stride_time_s": T,
        "treadmill_belt_speed_m_s": float(np.linalg.norm(belt)),
        "speed_m_s": speed,
        "stride_length_m": _nanmean(stride_l),
        "step_length_m": {s: _nanmean(steps[s]) for s in "lr"},
        "step_width_m": _nanmean(widths),
        "stance_pct": stance_all,
        "swing_pct": 100.0 - stance_all,
        "double_support_pct": {s: per_side[s]["double_support_pct"] for s in "lr"},
        "per_side": per_side,
        "symmetry_index_pct": {
            "step_length": _symmetry(_nanmean(steps["l"]), _nanmean(steps["r"])),
            **{
                k: _symmetry(per_side["l"][k], per_side["r"][k])
                for k in ("stride_time_s", "stride_length_m", "stance_pct", "swing_pct", "double_support_pct")
            },
        },
    }


def _symmetry(left: float, right: float) -> float:
    """Symmetry index (Robinson et al. 1987): 100·(L − R)/(½(L + R)); 0 = symmetric, nan if undefined."""
    mean = 0.5 * (left + right)
    return float(100.0 * (left - right) / mean) if np.isfinite(mean) and mean != 0 else float("nan")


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
