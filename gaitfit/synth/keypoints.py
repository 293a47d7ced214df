"""Synthetic 2D-keypoint trials with known truth, for the demo, tests and benchmarks.

A person walks along +x through a rig of cameras; the leg model's joints are projected into
every camera, disturbed by Gaussian noise and written as OpenPose BODY_25 JSON files, together
with ``cameras.toml``, ``trial.toml`` and ``ground_truth/angles.csv`` / ``joints.csv``. The gait
is a small Fourier series per joint (a stand-in until the motion model of ch. 8 supplies mean
gait coefficients); the pose is within normal ranges so the fit is a fair test.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w
from numpy.typing import NDArray

from gaitfit.body import BodyModel, landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera, write_cameras_toml
from gaitfit.io.atomic import atomic_write_text
from gaitfit.io.keypoints import BODY_25, N_KEYPOINTS
from gaitfit.io.results import JOINT_NAMES, write_angles_csv, write_joints_csv
from gaitfit.synth.detector import body25_points

__all__ = ["SyntheticKeypointTrial", "standard_rig", "walking_states", "write_keypoint_trial"]

# Fourier coefficients (degrees) of θ ↦ angle, cos/sin pairs for k = 1, 2; roughly normal gait.
_GAIT = {
    "hip_flex": (10.0, [(20.0, 5.0), (-2.0, 1.5)]),
    "knee_flex": (22.0, [(-3.0, -19.0), (-12.0, 5.0)]),
    "ankle_flex": (2.0, [(-6.0, 3.0), (2.0, -5.0)]),
    "hip_add": (1.0, [(4.0, 0.5), (0.0, 0.0)]),
}


def _fourier(theta: NDArray, a0: float, terms: Sequence[tuple[float, float]]) -> NDArray:
    out = np.full_like(theta, a0)
    for k, (a, b) in enumerate(terms, start=1):
        out += a * np.cos(2 * np.pi * k * theta) + b * np.sin(2 * np.pi * k * theta)
    return out


def walking_states(
    model: BodyModel,
    n_frames: int,
    fps: float,
    *,
    speed_m_s: float = 1.2,
    stride_s: float = 1.1,
    start_x: float = -1.0,
    direction: float = 1.0,
    hip_height_m: float = 0.93,
) -> NDArray:
    """States (F, n_dof) of straight walking along ±x (m, rad), DOF names of the leg model."""
    t = np.arange(n_frames) / fps
    theta = t / stride_s
    x = np.tile(model.default_state(), (n_frames, 1))
    x[:, model.dof_index("pelvis_tx")] = start_x + direction * speed_m_s * t
    x[:, model.dof_index("pelvis_ty")] = 0.02 * np.sin(2 * np.pi * theta)
    x[:, model.dof_index("pelvis_tz")] = hip_height_m + 0.015 * np.cos(4 * np.pi * theta)
    x[:, model.dof_index("pelvis_rz")] = 0.0 if direction > 0 else math.pi
    for side, shift in (("l", 0.0), ("r", 0.5)):
        for joint, (a0, terms) in _GAIT.items():
            x[:, model.dof_index(f"{joint}_{side}")] = np.radians(_fourier(theta + shift, a0, terms))
    return x


def standard_rig(
    n_cameras: int = 4,
    *,
    width: int = 640,
    height: int = 480,
    focal_px: float = 600.0,
    distance_m: float = 4.0,
) -> list[Camera]:
    """Cameras on both sides of a walkway along x, looking at its centre at hip height."""
    positions = [
        (-2.0, -distance_m, 1.3),
        (2.0, -distance_m, 1.1),
        (2.0, distance_m, 1.3),
        (-2.0, distance_m, 1.1),
        (-4.5, 0.5, 1.5),
        (4.5, -0.5, 1.5),
        (0.0, -distance_m, 2.2),
        (0.0, distance_m, 2.2),
    ]
    if not 1 <= n_cameras <= len(positions):
        raise ValueError(f"n_cameras must be 1..{len(positions)}, got {n_cameras}")
    return [
        Camera.looking_at(f"cam{i}", np.array(pos), np.array([0.0, 0.0, 0.8]), focal_px, width, height)
        for i, pos in enumerate(positions[:n_cameras])
    ]


@dataclass(frozen=True)
class SyntheticKeypointTrial:
    """What :func:`write_keypoint_trial` made: folder, cameras, true states and lengths."""

    folder: Path
    cameras: tuple[Camera, ...]
    model: BodyModel
    frames: NDArray
    fps: float
    x: NDArray
    lengths: NDArray
    keypoints_xy: NDArray  # (F, K, J, 2) noisy, nan where dropped


def write_keypoint_trial(
    folder: str | Path,
    *,
    n_frames: int = 20,
    fps: float = 50.0,
    n_cameras: int = 4,
    noise_px: float = 1.0,
    height_m: float = 1.75,
    seed: int = 0,
    dropout: float = 0.0,
    confidence: float = 0.9,
    cameras: Sequence[Camera] | None = None,
) -> SyntheticKeypointTrial:
    """Write a synthetic keypoint trial.

    The folder gets ``cameras.toml``, ``trial.toml``, ``keypoints/<cam>/`` (BODY_25 JSON, one file
    per frame) and ``ground_truth/`` (``angles.csv``, ``joints.csv``).

    Parameters
    ----------
    noise_px : float
        σ of the Gaussian noise added to every keypoint (px).
    dropout : float
        Probability that a keypoint is missing (written as 0, 0, 0 like OpenPose).
    confidence : float
        Confidence written for every detected keypoint.
    """
    rng = np.random.default_rng(seed)
    root = Path(folder)
    model = load_model("legs")
    cams = tuple(cameras) if cameras is not None else tuple(standard_rig(n_cameras))
    lengths = lengths_from_height(model, height_m)
    x = walking_states(
        model,
        n_frames,
        fps,
        hip_height_m=0.97
        * (
            lengths[model.length_index("thigh")]
            + lengths[model.length_index("shank")]
            + lengths[model.length_index("ankle_height")]
        ),
    )
    frames = np.arange(n_frames)
    w = landmark_positions(model, x, lengths, JOINT_NAMES)  # (F, J, 3)
    full = load_model("full_body")
    x_full = np.tile(full.default_state(), (n_frames, 1))
    x_full[:, : len(model.dofs)] = x
    for side, other in (("l", "r"), ("r", "l")):  # arms swing against the opposite leg
        x_full[:, full.dof_index(f"shoulder_flex_{side}")] = 0.6 * (
            x[:, model.dof_index(f"hip_flex_{other}")] - np.radians(10.0)
        )
    body25 = body25_points(full, x_full, lengths_from_height(full, height_m))  # (F, 25, 3)
    xy25 = np.stack([cam.project(body25) for cam in cams], axis=1)  # (F, K, 25, 2)
    xy25 = xy25 + rng.normal(0.0, noise_px, xy25.shape)
    xy25[rng.random(xy25.shape[:-1]) < dropout] = np.nan
    xy = xy25[:, :, [BODY_25[n] for n in JOINT_NAMES]]
    (root / "ground_truth").mkdir(parents=True, exist_ok=True)
    write_cameras_toml(root / "cameras.toml", {c.name: c for c in cams})
    trial = {
        "trial": {
            "name": root.name,
            "fps": fps,
            "cameras": [c.name for c in cams],
            "subject_height_m": height_m,
        }
    }
    atomic_write_text(root / "trial.toml", tomli_w.dumps(trial))
    for k, cam in enumerate(cams):
        out = root / "keypoints" / cam.name
        out.mkdir(parents=True, exist_ok=True)
        for f in frames:
            kp = np.zeros((N_KEYPOINTS, 3))
            ok = np.all(np.isfinite(xy25[f, k]), axis=-1)
            kp[ok, :2] = xy25[f, k][ok]
            kp[ok, 2] = confidence
            doc = {
                "version": 1.3,
                "people": [
                    {"person_id": [-1], "pose_keypoints_2d": [round(float(v), 4) for v in kp.ravel()]}
                ],
            }
            atomic_write_text(out / f"{cam.name}_{f:012d}_keypoints.json", json.dumps(doc))
    write_angles_csv(root / "ground_truth" / "angles.csv", model, frames, fps, x)
    write_joints_csv(root / "ground_truth" / "joints.csv", frames, fps, w)
    return SyntheticKeypointTrial(root, cams, model, frames, fps, x, lengths, xy)
