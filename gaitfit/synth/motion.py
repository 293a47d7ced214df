"""Motion sources for synthetic trials: real recordings fitted with the leg model (issue 3, item 4b).

:func:`load_motion` reads a recording (c3d, trc, asf/amc, bvh — see :mod:`gaitfit.io.mocap`),
brings it into the contract's world frame (DESIGN §3: floor z = 0, z up, walking along ±x) and
fits the ``legs`` model to its joint centres with the foundation's IK (3D point rows (6.3) in a
weighted Gauss–Newton adjustment), so the truth is exactly the state that will be rendered.

Steps, in order:

1. **Frames**: ``start`` … ``start + n_frames`` of the recording (optionally resampled to
   ``fps``); gaps in a joint are filled by linear interpolation.
2. **Up axis**: the coordinate axis closest to the mean hip-minus-ankle direction (``Y`` for
   asf/amc and bvh by format); a proper rotation maps it to +z. A residual floor tilt (< 5°,
   plane through the ankles of the flat stance feet) is rotated away.
3. **Walking direction**: overground, the horizontal displacement of the hip midpoint; on a
   treadmill (hip midpoint moving < 0.25 m/s on average) the facing direction
   (left hip − right hip) × up. A rotation about the vertical turns it to +x (−x with
   ``direction=-1``: the path turns by 180°, left stays left).
4. **Lengths** (held fixed over the trial): thigh, shank and hip half-width from the median joint
   distances; ankle height and foot length from the body height (``height_m``, the file's
   PROCESSING:Height, or leg length / 0.491) with the model's anthropometric fractions.
5. **IK**: all frames in one sparse adjustment: hips, knees, ankles as 3D points (σ = 5 mm) and
   the ankle→toe direction (σ = 20 mm), starting from an analytic solution.
6. **Foot flat**: the ankle angle of each side is shifted by a constant so that the model's sole is
   level when that foot is flat in stance (recorded toe markers/joints are not on the sole).
7. **Floor**: z is shifted so that the soles of the flat stance feet lie at z = 0 (median over
   the frames where an ankle is low and still); x, y so that the path's midpoint is at the
   origin. A rigid foot cannot roll over its toes: where a heel or toe point would dip below
   the floor, the ankle is turned until it touches z = 0, and where the ankle is too low for
   that, the foot is put flat and the body lifted onto it (:func:`clamp_feet_to_floor`).
8. **Treadmill**: ``treadmill=True``; ``overground=True`` adds the belt speed estimated from the
   stance feet to ``pelvis_tx``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import (
    BodyModel,
    bone_transforms,
    landmark_jacobian,
    landmark_positions,
    lengths_from_height,
    load_model,
)
from gaitfit.errors import InputError
from gaitfit.estimation import RowBlock, adjust, point3d_rows
from gaitfit.io.mocap import JointTrajectories, read_joints

__all__ = ["MotionTrack", "clamp_feet_to_floor", "fit_legs_to_joints", "load_motion", "to_contract_frame"]

log = logging.getLogger(__name__)

_FIT_JOINTS = ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")
_SIGMA_JOINT = 0.005
_SIGMA_TOE_DIR = 0.02
_TREADMILL_SPEED = 0.25


@dataclass(frozen=True)
class MotionTrack:
    """A motion to render: leg-model states per frame with the constant segment lengths.

    Attributes
    ----------
    fps : float
        Frame rate (Hz); ``time_s = frame / fps``.
    x : ndarray, shape (F, 12)
        States of the ``legs`` model, DOF order of DESIGN §3 (m, rad).
    lengths : ndarray, shape (n_lengths,)
        Segment lengths of the ``legs`` model (m), order ``model.length_names``.
    height_m : float
        Body height of the subject (m).
    source : str
        Where the motion comes from (file path, or ``"mean_gait"``).
    treadmill : bool
        True when the motion stays in place (treadmill walking, rendered on a treadmill).
    recorded_events : list of tuple or None
        Events stored in the recording, ``(side, event, frame, time_s)`` in this track's frames.
    joint_rms_mm : dict or None
        RMS distance (mm) between the fitted model's and the recording's joint centres, per
        joint (``hip_l`` … ``ankle_r``) and over all of them (``"all"``).
    recorded_joints : ndarray, shape (F, 10, 3), or None
        The recording's joint centres in this track's world frame (m), order of
        :data:`gaitfit.io.mocap.JOINT_NAMES` (heel/toe are markers; nan where unavailable).
    """

    fps: float
    x: NDArray
    lengths: NDArray
    height_m: float
    source: str
    treadmill: bool = False
    recorded_events: list | None = None
    joint_rms_mm: dict | None = None
    recorded_joints: NDArray | None = None

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.x.shape[0])


# ---------------------------------------------------------------------------------------------
# frames and axes


def _fill_gaps(p: NDArray) -> NDArray:
    """Linear interpolation over nan frames of each joint coordinate; all-nan joints stay nan."""
    out = p.copy()
    t = np.arange(p.shape[0])
    for j in range(p.shape[1]):
        ok = np.all(np.isfinite(p[:, j]), axis=1)
        if ok.all() or not ok.any():
            continue
        for k in range(3):
            out[:, j, k] = np.interp(t, t[ok], p[ok, j, k])
    return out


def _up_rotation(up_axis: int, sign: float) -> NDArray:
    """Proper rotation taking the file axis ``up_axis`` (times ``sign``) to +z."""
    a, b = (up_axis + 1) % 3, (up_axis + 2) % 3
    R = np.zeros((3, 3))
    R[0, a] = 1.0
    R[1, b] = sign
    R[2, up_axis] = sign
    return R


def _rz(angle: float) -> NDArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_contract_frame(
    points: NDArray, names: tuple[str, ...], up_hint: int | None, fps: float, direction: int = 1
) -> tuple[NDArray, bool, NDArray]:
    """Rotate joint trajectories into the contract frame (z up, walking along ±x).

    Parameters
    ----------
    points : ndarray, shape (F, J, 3)
        Joint positions in the file's axes (m).
    names : tuple of str
        Joint names (must include ``hip_l hip_r ankle_l ankle_r``).
    up_hint : int or None
        The file's vertical axis if the format fixes it; else detected from the data.
    fps : float
        Frame rate (Hz), for the treadmill test.
    direction : {+1, -1}
        Walk towards +x or −x.

    Returns
    -------
    points : ndarray, shape (F, J, 3)
        Rotated positions (not yet translated).
    treadmill : bool
        Whether the hip midpoint moves less than 0.25 m/s on average.
    R : ndarray, shape (3, 3)
        The rotation applied (``p_new = R @ p``).
    """
    ix = {n: i for i, n in enumerate(names)}
    hips = 0.5 * (points[:, ix["hip_l"]] + points[:, ix["hip_r"]])
    if up_hint is None:
        v = np.nanmean(hips - 0.5 * (points[:, ix["ankle_l"]] + points[:, ix["ankle_r"]]), axis=0)
        up_axis = int(np.argmax(np.abs(v)))
        sign = float(np.sign(v[up_axis]))
    else:
        up_axis, sign = up_hint, 1.0
    R = _up_rotation(up_axis, sign)
    p = points @ R.T
    hips = hips @ R.T
    F = p.shape[0]
    disp = hips[-1, :2] - hips[0, :2]
    duration = max(F - 1, 1) / fps
    path = np.nansum(np.linalg.norm(np.diff(hips[:, :2], axis=0), axis=1))
    treadmill = bool(np.linalg.norm(disp) / duration < _TREADMILL_SPEED and path / duration < 1.0)
    p = _level_floor(p, ix, fps)
    lr = np.nanmean(p[:, ix["hip_l"]] - p[:, ix["hip_r"]], axis=0)
    facing = np.array([lr[1], -lr[0]])  # (left − right) × z
    fwd = facing if treadmill or not np.linalg.norm(disp) > 0 else disp
    heading = float(np.arctan2(fwd[1], fwd[0]))
    Rz = _rz(-heading + (np.pi if direction < 0 else 0.0))
    return p @ Rz.T, treadmill, Rz @ R


def _level_floor(p: NDArray, ix: dict[str, int], fps: float) -> NDArray:
    """Rotate so the plane through the ankles of the flat stance feet is horizontal.

    Fits z = a + b·x + c·y to the ankle centres in the frames where an ankle is low and still;
    a tilt below 5° is removed (larger ones are taken as a fit failure and ignored).
    """
    pts = []
    for s in "lr":
        a = p[:, ix[f"ankle_{s}"]]
        z = a[:, 2]
        vz = np.abs(np.gradient(z)) * fps if z.size > 1 else np.zeros_like(z)
        ok = np.isfinite(z)
        if ok.sum() < 10:
            return p
        flat = ok & (z <= np.nanquantile(z, 0.25)) & (vz <= np.nanquantile(vz, 0.5))
        pts.append(a[flat])
    q = np.concatenate(pts)
    if q.shape[0] < 10 or np.ptp(q[:, 0]) < 0.5 and np.ptp(q[:, 1]) < 0.5:
        return p
    A = np.c_[np.ones(len(q)), q[:, 0] - q[:, 0].mean(), q[:, 1] - q[:, 1].mean()]
    coef, *_ = np.linalg.lstsq(A, q[:, 2], rcond=None)
    n = np.array([-coef[1], -coef[2], 1.0])
    n /= np.linalg.norm(n)
    angle = float(np.arccos(np.clip(n[2], -1.0, 1.0)))
    if angle < 1e-6 or angle > np.deg2rad(5.0):
        return p
    axis = np.cross(n, [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    return p @ R.T


# ---------------------------------------------------------------------------------------------
# IK


def _initial_states(model: BodyModel, J: dict[str, NDArray], lengths: NDArray) -> NDArray:
    """Analytic starting states from hip, knee and ankle centres, shape (F, 12)."""
    F = J["hip_l"].shape[0]
    x = np.zeros((F, len(model.dofs)))
    mid = 0.5 * (J["hip_l"] + J["hip_r"])
    d = J["hip_l"] - J["hip_r"]
    rz = np.arctan2(-d[:, 0], d[:, 1])
    x[:, model.dof_index("pelvis_tx")] = mid[:, 0]
    x[:, model.dof_index("pelvis_ty")] = mid[:, 1]
    x[:, model.dof_index("pelvis_tz")] = mid[:, 2]
    x[:, model.dof_index("pelvis_rz")] = rz
    c, s = np.cos(rz), np.sin(rz)
    for side in "lr":
        u = J[f"knee_{side}"] - J[f"hip_{side}"]
        w = J[f"ankle_{side}"] - J[f"knee_{side}"]
        # into the pelvis frame (rotate by −rz)
        ux, uy = c * u[:, 0] + s * u[:, 1], -s * u[:, 0] + c * u[:, 1]
        flex = np.arctan2(ux, np.hypot(uy, u[:, 2]))
        b = np.arctan2(uy, -u[:, 2])
        cosk = np.sum(u * w, axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        x[:, model.dof_index(f"hip_flex_{side}")] = flex
        x[:, model.dof_index(f"hip_add_{side}")] = -b if side == "l" else b
        x[:, model.dof_index(f"knee_flex_{side}")] = np.arccos(np.clip(cosk, -1.0, 1.0))
    return x


def fit_legs_to_joints(
    model: BodyModel,
    joints: dict[str, NDArray],
    lengths: NDArray,
    *,
    max_iterations: int = 12,
) -> NDArray:
    """Fit the leg model to joint centres, every frame, in one sparse weighted adjustment.

    Parameters
    ----------
    model : BodyModel
        The ``legs`` model.
    joints : dict of str to ndarray, each shape (F, 3)
        Targets in the contract frame (m): ``hip_l knee_l ankle_l hip_r knee_r ankle_r`` (σ = 5 mm
        each coordinate) and optionally ``toe_l toe_r`` (their direction from the ankle sets the
        ankle angle, σ = 20 mm); nan targets are skipped.
    lengths : ndarray, shape (n_lengths,)
        Segment lengths, held fixed.
    max_iterations : int, default 12
        Gauss–Newton/LM iterations.

    Returns
    -------
    ndarray, shape (F, 12)
        Fitted states.
    """
    x0 = _initial_states(model, joints, lengths)
    F, n = x0.shape
    targets = np.stack([joints[j] for j in _FIT_JOINTS], axis=1)  # (F, 6, 3)
    toe = {s: joints.get(f"toe_{s}") for s in "lr"}
    names = [f"{d}[{f}]" for f in range(F) for d in model.dof_names]
    lm_names = _FIT_JOINTS + ("ankle_l", "toe_l", "ankle_r", "toe_r")

    def evaluate(z: NDArray) -> list[RowBlock]:
        xs = z.reshape(F, n)
        lj = landmark_jacobian(model, xs, lengths, lm_names)
        blocks = []
        for f in range(F):
            cols = np.arange(f * n, (f + 1) * n)
            blocks.append(point3d_rows(lj.w[f, :6], lj.dw_dx[f, :6], targets[f], _SIGMA_JOINT, cols))
            w, dw, tg = [], [], []
            for k, s in enumerate("lr"):
                toe_s = toe[s]
                if toe_s is None:
                    continue
                a, t = 6 + 2 * k, 7 + 2 * k
                v = lj.w[f, t] - lj.w[f, a]
                r = toe_s[f] - joints[f"ankle_{s}"][f]
                nr = np.linalg.norm(r)
                w.append(v)
                dw.append(lj.dw_dx[f, t] - lj.dw_dx[f, a])
                tg.append(r / nr * np.linalg.norm(v) if nr > 0 else np.full(3, np.nan))
            if w:
                blocks.append(point3d_rows(np.array(w), np.array(dw), np.array(tg), _SIGMA_TOE_DIR, cols))
        return blocks

    res = adjust(evaluate, x0.ravel(), names, max_iterations=max_iterations, tol=1e-8,
                 sparse=True, covariance_cols=[])  # fmt: skip
    return np.array(res.x, dtype=float).reshape(F, n)


# ---------------------------------------------------------------------------------------------
# post-processing


def _flat_foot_offsets(model: BodyModel, x: NDArray, lengths: NDArray, fps: float) -> NDArray:
    """Shift each ankle angle so the sole is level in mid-stance (ankle low and still); in place."""
    for s in "lr":
        P = landmark_positions(model, x, lengths, (f"ankle_{s}", f"heel_{s}", f"toe_{s}"))
        z = P[:, 0, 2]
        vz = np.abs(np.gradient(z)) * fps
        flat = (z <= np.quantile(z, 0.25)) & (vz <= np.quantile(vz, 0.5))
        if flat.sum() < 3:
            flat = z <= np.quantile(z, 0.25)
        d = P[:, 2] - P[:, 1]
        pitch = np.arctan2(d[:, 2], np.linalg.norm(d[:, :2], axis=1))  # toe up > 0
        x[:, model.dof_index(f"ankle_flex_{s}")] -= float(np.median(pitch[flat]))
    return x


def _stance_level(model: BodyModel, x: NDArray, lengths: NDArray, fps: float) -> float:
    """Mean over the feet of the median height of the lowest sole point while the foot is flat (m)."""
    levels = []
    for s in "lr":
        P = landmark_positions(model, x, lengths, (f"ankle_{s}", f"heel_{s}", f"toe_{s}"))
        z = P[:, 0, 2]
        vz = np.abs(np.gradient(z)) * fps
        flat = (z <= np.quantile(z, 0.25)) & (vz <= np.quantile(vz, 0.5))
        if flat.sum() < 3:
            flat = z <= np.quantile(z, 0.25)
        levels.append(float(np.median(P[flat, 1:, 2].min(axis=1))))
    return float(np.mean(levels))


def clamp_feet_to_floor(model: BodyModel, x: NDArray, lengths: NDArray) -> NDArray:
    """Turn the ankles, and lift the body where that is not enough, so that no sole point is below z = 0.

    A rigid foot cannot roll over the toes, so at push-off its toe point would dip below the
    floor (and the heel at heel strike); the ankle of such a frame is dorsiflexed (toe) or
    plantarflexed (heel) by the smallest angle that lifts the offending point to z = 0. The foot
    turns about the shank's y axis, so a sole point's height is z_a + A·cos α + B·sin α and the
    angle is found in closed form. Where the ankle is too low for both heel and toe to be on or
    above the floor at any angle (a recorded ankle centre a few mm lower than the rigid leg's in
    stance), the foot is put flat and the body (``pelvis_tz``) lifted until it stands on the
    floor: the truth of a synthetic trial is a pose a person can take, not a foot through the floor.

    Parameters
    ----------
    model : BodyModel
        The ``legs`` model.
    x : ndarray, shape (F, n_dof)
        States, modified in place and returned.
    lengths : ndarray, shape (n_lengths,)

    Returns
    -------
    ndarray, shape (F, n_dof)
    """
    L = np.asarray(lengths, dtype=float)
    foot, ah = L[model.length_index("foot")], L[model.length_index("ankle_height")]
    local = {"heel": (-0.25 * foot, -ah), "toe": (0.75 * foot, -ah)}
    transforms = bone_transforms(model, x, L)
    lift = np.zeros(len(x))
    for s in "lr":
        k = model.dof_index(f"ankle_flex_{s}")
        T = transforms[f"foot_{s}"]  # the ankle and the shank do not move with the ankle angle
        Rs = T[:, :3, :3] @ _ry(x[:, k])  # shank orientation (foot = shank · Ry(−α))
        za = T[:, 2, 3]
        g = Rs[:, 2, :]  # world up in shank coordinates
        AB = {p: (g[:, 0] * lx + g[:, 2] * lz, -g[:, 0] * lz + g[:, 2] * lx) for p, (lx, lz) in local.items()}
        for point in ("toe", "heel"):
            alpha = x[:, k]
            A, B = AB[point]
            bad = _sole_z(za, A, B, alpha) < 0.0
            if not bad.any():
                continue
            r = np.hypot(A, B)
            phi = np.arctan2(B, A)
            c = np.clip(-za / np.maximum(r, 1e-12), -1.0, 1.0)
            cand = np.stack([phi + np.arccos(c), phi - np.arccos(c)])
            cand = (cand - alpha + np.pi) % (2 * np.pi) - np.pi + alpha  # nearest branch
            best = cand[np.argmin(np.abs(cand - alpha), axis=0), np.arange(alpha.size)]
            x[bad, k] = best[bad]
        # the heel's turn can push the toe back under: then no angle keeps both up; the highest
        # the lower of the two can be is with the sole level (z_toe = z_heel)
        low = np.minimum(_sole_z(za, *AB["toe"], x[:, k]), _sole_z(za, *AB["heel"], x[:, k])) < -1e-9
        if low.any():
            dA, dB = AB["toe"][0] - AB["heel"][0], AB["toe"][1] - AB["heel"][1]
            level = np.arctan(-dA / np.where(np.abs(dB) > 1e-12, dB, 1e-12))
            x[low, k] = level[low]
            lift[low] = np.maximum(lift[low], -_sole_z(za, *AB["heel"], level)[low])
    if lift.any():
        x[:, model.dof_index("pelvis_tz")] += lift
        log.info(
            "recording: the stance ankle is too low for a flat foot in %d frames; "
            "the body lifted by up to %.1f mm there",
            int(np.count_nonzero(lift)),
            1e3 * float(lift.max()),
        )
    return x


def _sole_z(za: NDArray, A: NDArray, B: NDArray, alpha: NDArray) -> NDArray:
    """Height of a sole point at ankle angle α: z_a + A·cos α + B·sin α (:func:`clamp_feet_to_floor`)."""
    return za + A * np.cos(alpha) + B * np.sin(alpha)


def _ry(a: NDArray) -> NDArray:
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(a), np.ones_like(a)
    return np.moveaxis(np.array([[c, o, s], [o, i, o], [-s, o, c]]), (0, 1), (-2, -1))


def belt_speed(model: BodyModel, x: NDArray, lengths: NDArray, fps: float) -> float:
    """Belt speed (m/s, > 0 when the feet move towards −x in stance) from the stance feet."""
    P = landmark_positions(model, x, lengths, ("ankle_l", "ankle_r"))
    vx = np.gradient(P[..., 0], axis=0) * fps  # (F, 2)
    lower = np.argmin(P[..., 2], axis=1)
    z = P[np.arange(len(P)), lower, 2]
    stance = z <= np.quantile(z, 0.5)
    return float(-np.median(vx[np.arange(len(P)), lower][stance]))


def _resample(p: NDArray, fps_in: float, fps_out: float, n_out: int) -> NDArray:
    t_out = np.arange(n_out) / fps_out * fps_in
    i0 = np.clip(np.floor(t_out).astype(int), 0, p.shape[0] - 1)
    i1 = np.clip(i0 + 1, 0, p.shape[0] - 1)
    a = (t_out - i0)[:, None, None]
    return (1 - a) * p[i0] + a * p[i1]


def load_motion(
    path: str | os.PathLike[str],
    *,
    start: int = 0,
    n_frames: int | None = None,
    fps: float | None = None,
    direction: int = 1,
    overground: bool | None = None,
    height_m: float | None = None,
) -> MotionTrack:
    """Read a recording and fit the leg model to it, in the contract's world frame.

    Parameters
    ----------
    path : path
        ``.c3d``, ``.trc``, ``.bvh``, ``.amc``/``.asf`` or a folder with one of each.
    start : int, default 0
        First frame of the recording used (frames of the file); frame 0 of the track.
    n_frames : int, optional
        Number of frames of the track (default: all from ``start``).
    fps : float, optional
        Frame rate of the track; the recording is resampled (linear interpolation of the joint
        centres) when it differs from the file's rate. Default: the file's rate.
    direction : {+1, -1}, default +1
        Walk towards +x or −x.
    overground : bool, optional
        For treadmill recordings, ``True`` adds the belt speed so the subject walks through the
        room; default (None/False): rendered as recorded (on a treadmill if it is one).
    height_m : float, optional
        Subject height (m); default from the file or estimated from the leg length.

    Returns
    -------
    MotionTrack

    Raises
    ------
    InputError
        Unreadable or unsupported file, missing markers, ``start``/``n_frames`` beyond the
        recording (the message names the maximum), bad ``direction``/``fps``/``height_m``.
    """
    if direction not in (1, -1):
        raise InputError(f"direction: must be +1 or -1, got {direction!r}")
    jt: JointTrajectories = read_joints(path)
    F_rec = jt.points.shape[0]
    if not 0 <= start < F_rec:
        raise InputError(f"{path}: --start {start} outside the recording (frames 0..{F_rec - 1})")
    fps_out = float(fps) if fps is not None else jt.fps
    if not fps_out > 0:
        raise InputError(f"fps: must be > 0, got {fps!r}")
    n_max = int(np.floor((F_rec - 1 - start) * fps_out / jt.fps + 1e-9)) + 1
    n = n_max if n_frames is None else int(n_frames)
    if n < 1 or n > n_max:
        raise InputError(
            f"{path}: --frames {n_frames} not available; the recording holds at most {n_max} frames "
            f"after --start {start} at {fps_out:g} fps"
        )
    pts = _fill_gaps(jt.points[start:])
    for j in ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r", "toe_l", "toe_r"):
        if not np.all(np.isfinite(pts[:, jt.names.index(j)])):
            raise InputError(f"{path}: joint {j} has no valid samples in the frames used")
    pts = pts[:n] if fps_out == jt.fps else _resample(pts, jt.fps, fps_out, n)
    pts, treadmill, _ = to_contract_frame(pts, jt.names, jt.up_hint, fps_out, direction)
    J = {name: pts[:, i] for i, name in enumerate(jt.names)}

    model = load_model("legs")

    def med(a: str, b: str) -> float:
        return float(np.nanmedian(np.linalg.norm(J[a] - J[b], axis=1)))

    thigh = 0.5 * (med("hip_l", "knee_l") + med("hip_r", "knee_r"))
    shank = 0.5 * (med("knee_l", "ankle_l") + med("knee_r", "ankle_r"))
    H = height_m if height_m is not None else (jt.height_m or (thigh + shank) / 0.491)
    try:
        lengths = lengths_from_height(model, float(H)).copy()
    except ValueError as exc:
        raise InputError(f"height_m: {exc}") from None
    lengths[model.length_index("thigh")] = thigh
    lengths[model.length_index("shank")] = shank
    lengths[model.length_index("hip_half_width")] = 0.5 * med("hip_l", "hip_r")

    x = fit_legs_to_joints(model, J, lengths)
    x = _flat_foot_offsets(model, x, lengths, fps_out)
    # floor (the flat stance feet at z = 0), origin, no sole point below the floor
    dz = -_stance_level(model, x, lengths, fps_out)
    ix, iy, iz = (model.dof_index(d) for d in ("pelvis_tx", "pelvis_ty", "pelvis_tz"))
    mid_xy = 0.5 * (x[[0, -1]][:, [ix, iy]].sum(axis=0))
    shift = np.array([-mid_xy[0], -mid_xy[1], dz])
    x[:, [ix, iy, iz]] += shift
    pts = pts + shift
    x = clamp_feet_to_floor(model, x, lengths)
    model_j = landmark_positions(model, x, lengths, _FIT_JOINTS)
    rec_j = np.stack([J[j] + shift for j in _FIT_JOINTS], axis=1)
    err = np.linalg.norm(model_j - rec_j, axis=-1)
    rms = {j: float(np.sqrt(np.nanmean(err[:, k] ** 2)) * 1e3) for k, j in enumerate(_FIT_JOINTS)}
    rms["all"] = float(np.sqrt(np.nanmean(err**2)) * 1e3)
    if treadmill and overground:
        v = belt_speed(model, x, lengths, fps_out)
        t = np.arange(n) / fps_out
        x[:, ix] += v * t
        pts[..., 0] += v * t[:, None]
    events = None
    if jt.events is not None:
        scale = fps_out / jt.fps
        events = []
        for e in jt.events:
            fr = (e.frame - start) * scale
            if -0.5 <= fr <= n - 0.5:
                events.append((e.side, e.event, float(fr), float(fr / fps_out)))
    return MotionTrack(
        fps=fps_out, x=x, lengths=lengths, height_m=float(H), source=str(path),
        treadmill=treadmill and not overground, recorded_events=events, joint_rms_mm=rms,
        recorded_joints=pts,
    )  # fmt: skip
