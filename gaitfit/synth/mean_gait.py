"""A mean gait from normative data for synthetic trials (issue 3 item 4a, R8.1, R9.6).

The joint angles are the Fourier series of :mod:`gaitfit.body.mean_gait`. The pelvis follows
from the feet, so the motion is physically consistent:

- **phase**: φ_l(t) grows by one per stride at the stride frequency cadence/120 Hz with seeded
  stride-to-stride variation of the stride time; φ_r = φ_l + 0.5 (+ a small seeded offset);
- **angles**: hip flexion (amplitude scaled so the kinematic stride length matches
  speed / stride frequency), hip adduction (offset so the heels land ``step_width_m`` apart),
  knee flexion, ankle dorsiflexion; per-stride amplitude variation and a slight left/right
  asymmetry (both ``variation``); pelvis rotation adds to the heading;
- **horizontal pelvis** (tx, ty): integrated so that the stance foot's contact point (the lower of
  heel and toe) does not move; in double support the foot that struck last is held (the
  trailing foot's toe may slide a little while it unloads);
- **vertical pelvis** (tz): the lowest sole point of the supporting foot touches z = 0 in every
  frame; where the other foot's heel or toe would dip below the floor its ankle is turned until
  it touches (:func:`gaitfit.synth.motion.clamp_feet_to_floor`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, lengths_from_height, load_model
from gaitfit.body.mean_gait import (
    STANCE_FRACTION,
    calibrate,
    fourier_curve,
    mean_gait_angles,
    mean_gait_coefficients,
    place_pelvis,
)
from gaitfit.errors import InputError
from gaitfit.synth.motion import MotionTrack, clamp_feet_to_floor

__all__ = ["STANCE_FRACTION", "fourier_curve", "mean_gait", "mean_gait_coefficients"]


def _phase(n: int, fps: float, f_stride: float, rng: np.random.Generator, variation: float) -> NDArray:
    """Left gait phase per frame with seeded stride-time variation (θ grows by 1 per stride)."""
    t = np.arange(n) / fps
    n_strides = int(np.ceil(t[-1] * f_stride)) + 3 if n else 1
    T = (1.0 / f_stride) * np.clip(1.0 + variation * rng.standard_normal(n_strides), 0.8, 1.2)
    start = np.concatenate([[0.0], np.cumsum(T)]) - float(rng.uniform(0.0, 1.0)) * T[0]
    k = np.clip(np.searchsorted(start, t, side="right") - 1, 0, n_strides - 1)
    return k + (t - start[k]) / T[k]


def _place_pelvis(
    model: BodyModel, x: NDArray, lengths: NDArray, phase_l: NDArray, phase_r: NDArray
) -> NDArray:
    """:func:`gaitfit.body.mean_gait.place_pelvis`, then the feet kept out of the floor."""
    return clamp_feet_to_floor(model, place_pelvis(model, x, lengths, phase_l, phase_r), lengths)


def mean_gait(
    n_frames: int,
    fps: float,
    *,
    speed_m_s: float | None = None,
    cadence_steps_per_min: float | None = None,
    step_width_m: float = 0.1,
    height_m: float | None = 1.75,
    start_x: float | None = None,
    direction: int = 1,
    seed: int = 0,
    variation: float = 0.02,
) -> MotionTrack:
    """A mean walking motion of the ``legs`` model from normative data.

    Parameters
    ----------
    n_frames : int
        Number of frames F (≥ 2).
    fps : float
        Frame rate (Hz).
    speed_m_s : float, optional
        Walking speed; default 1.3 m/s scaled by sqrt(height / 1.75 m) (typical free speed).
    cadence_steps_per_min : float, optional
        Cadence; default 110 steps/min scaled by sqrt(1.75 m / height).
    step_width_m : float, default 0.1
        Lateral distance of the heels (m).
    height_m : float, default 1.75
        Body height; segment lengths from the model's anthropometry (None: 1.75 m).
    start_x : float, optional
        Pelvis x at frame 0; default so that the walk is centred on x = 0.
    direction : {+1, -1}
        Walk towards +x or −x.
    seed : int, default 0
        Seed of the stride-to-stride variation and the asymmetry.
    variation : float, default 0.02
        Relative stride-time and amplitude variation (SD); also the left/right asymmetry.

    Returns
    -------
    MotionTrack
        ``source="mean_gait"``, ``treadmill=False``, no recorded events or joint RMS.

    Raises
    ------
    InputError
        Bad arguments.
    """
    if n_frames < 2 or not fps > 0:
        raise InputError(f"n_frames must be ≥ 2 and fps > 0, got {n_frames}, {fps}")
    if direction not in (1, -1):
        raise InputError(f"direction: must be +1 or -1, got {direction!r}")
    if not 0.0 <= variation < 0.2:
        raise InputError(f"variation must lie in [0, 0.2), got {variation}")
    model = load_model("legs")
    height_m = 1.75 if height_m is None else float(height_m)
    try:
        lengths = lengths_from_height(model, height_m)
    except ValueError as e:
        raise InputError(f"height_m: {e}") from None
    cadence = cadence_steps_per_min or 110.0 * np.sqrt(1.75 / height_m)
    speed = speed_m_s or 1.3 * np.sqrt(height_m / 1.75)
    if not (cadence > 0 and speed > 0):
        raise InputError("speed_m_s and cadence_steps_per_min must be > 0")
    f_stride = cadence / 120.0
    target_stride = speed / f_stride
    rng = np.random.default_rng(seed)
    phase_l = _phase(n_frames, fps, f_stride, rng, variation)
    phase_r = phase_l + 0.5 + variation * 0.25 * rng.standard_normal()
    asym = variation * rng.uniform(-0.5, 0.5)
    amp = {}
    for s, sign in (("l", 1.0), ("r", -1.0)):
        stride_idx = np.floor(phase_l if s == "l" else phase_r).astype(int)
        per = 1.0 + variation * rng.standard_normal(stride_idx.max() - stride_idx.min() + 1)
        amp[s] = (1.0 + sign * asym) * per[stride_idx - stride_idx.min()]
    heading = 0.0 if direction > 0 else np.pi
    # a long regular walk to calibrate hip amplitude and adduction offset
    ph_cal = np.arange(int(np.ceil(4 * fps / f_stride))) * f_stride / fps
    scale, offset = calibrate(model, lengths, target_stride, step_width_m, _place_pelvis, ph_cal)
    x = mean_gait_angles(model, phase_l, phase_r, scale, offset, heading, amp)
    x = _place_pelvis(model, x, lengths, phase_l, phase_r)
    ix = model.dof_index("pelvis_tx")
    if start_x is None:
        x[:, ix] -= 0.5 * (x[0, ix] + x[-1, ix])
    else:
        x[:, ix] += start_x - x[0, ix]
    return MotionTrack(fps=float(fps), x=x, lengths=np.asarray(lengths, float).copy(),
                       height_m=float(height_m), source="mean_gait")  # fmt: skip
