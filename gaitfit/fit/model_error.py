"""The contour model's own error: a σ floor per DOF for what neither the rows nor the cameras show.

The σ̂ of a contour analysis hold the rows' noise (times the serial-correlation factor) and, with
three or more cameras, the camera jackknife: errors some views share and others do not. What
stays is an error *every* view shares: the truncated cones and the foot template are not the
subject's shape (a calf that bulges behind the knee–ankle axis, a shoe, clothing), and the pose
that fits the silhouettes best is off by a small, roughly constant amount over the trial — a
hip flexion of +0.8°, a pelvis 4.5 mm behind where it is, on one rig and motion; other signs and
sizes on others. No quantity within one trial measures it; it is measured against ground truth,
as the type-B part of an uncertainty budget is (GUM 4.3), and added in quadrature:

    σ̂² = σ̂_rows² + σ̂_jackknife² + σ_model².

σ_model is the RMS over bench runs of the DOFs' mean error over a trial (`bench/bench_rigs.py`,
100 frames at 50 Hz, automatic start), taken from the default rig (mean gait, test_small.c3d)
and the generated rigs gen-00…gen-03 (mean gait) and checked on runs not used for it (docs/rigs.md):

========================  ==============================  ========
DOF                       mean error per trial (6 runs)    σ_model
========================  ==============================  ========
hip flexion l/r           −0.64 … +0.85°, RMS 0.48°        0.5°
hip adduction l/r         −0.83 … +0.14°, RMS 0.45°        0.5°
knee flexion l/r          −0.93 … +0.69°, RMS 0.51°        0.5°
ankle l/r                 −0.63 … +0.76°, RMS 0.47°        0.5°
pelvis rotation           +0.09 … +0.89°, RMS 0.47°        0.5°
pelvis_tx (along the      −4.54 … −0.84 mm, RMS 3.1 mm     3 mm
walk)
pelvis_tz (height)        −1.5 … +12.6 mm, RMS 7.4 mm      6 mm
========================  ==============================  ========

The pelvis height's error comes from the segment lengths: the cones and the foot template fitted
to a leg with a calf, a knee and a shoe put the knee 1.5–2.5 cm high, and with the soles on the
floor the shank comes out 1–3 cm long and the thigh up to 2 cm short, even with the true
silhouettes and the true pose to start from (docs/rigs.md). The views disagree about it enough
for the camera jackknife to hold part of it; σ_model(pelvis_tz) is the part it does not:
sqrt(mean over the six runs of max(0, bias² − σ̂²)) = 6.1 mm, σ̂ the RMS σ̂ without the floor.
pelvis_ty (RMS 0.6 mm) gets none. The keypoint fit (`fit-keypoints`) has its own error model and
no floor from here.

The segment lengths the contours estimate (shape fit, sequence adjustment) carry the same model
error in the σ̂ that ``fit.json`` reports (the rows' σ̂ are 1–3 mm, the errors on the bench rigs
centimetres): the RMS of their errors over the same six runs, :data:`LENGTH_MODEL_ERROR_SD`. Only
the reported σ̂ hold it; the σ̂ that weigh the lengths as priors in the motion model do not.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel

__all__ = ["LENGTH_MODEL_ERROR_SD", "MODEL_ERROR_SD", "length_model_error_sd", "model_error_sd"]

#: σ_model per DOF name prefix (deg for rotations, mm for translations); DOFs not listed get 0.
MODEL_ERROR_SD: dict[str, float] = {
    "hip_flex": 0.5,
    "hip_add": 0.5,
    "knee_flex": 0.5,
    "ankle_flex": 0.5,
    "pelvis_rz": 0.5,
    "pelvis_tx": 3.0,
    "pelvis_tz": 6.0,
}

#: σ_model of the segment lengths the contours estimate (mm), the RMS of their errors over the six
#: runs: hip_half_width −2.6 … +0.1 mm (RMS 1.7), thigh −21.3 … −0.6 mm (RMS 13.7), shank
#: +12.3 … +22.3 mm (RMS 18.2). The others come from body height and get none.
LENGTH_MODEL_ERROR_SD: dict[str, float] = {"hip_half_width": 2.0, "thigh": 14.0, "shank": 18.0}


def model_error_sd(model: BodyModel) -> NDArray:
    """σ_model of every DOF of ``model``, shape (n_dof,), in the states' units (rad, m)."""
    out = np.zeros(len(model.dofs))
    for i, d in enumerate(model.dofs):
        v = next((s for prefix, s in MODEL_ERROR_SD.items() if d.name.startswith(prefix)), 0.0)
        out[i] = np.radians(v) if d.kind == "rotation" else v / 1000.0
    return out


def length_model_error_sd(model: BodyModel) -> NDArray:
    """σ_model of every segment length of ``model``, shape (n_lengths,), in m (0 where none)."""
    return np.array([LENGTH_MODEL_ERROR_SD.get(nm, 0.0) / 1000.0 for nm in model.length_names])
