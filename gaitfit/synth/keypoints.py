"""Keypoint-only synthetic trials with known truth: fast and exact, for tests and benchmarks.

The normative mean gait walks through the default rig; the BODY_25 points of the full-body
model are projected into every camera, disturbed by plain Gaussian noise (optionally with
misses) and written as OpenPose JSON with ``cameras.toml``, ``trial.toml`` and
``ground_truth/angles.csv`` / ``joints.csv`` — no rendering. ``gaitfit synth``
(:mod:`gaitfit.synth.trial`) makes full trials with videos and a real detector's errors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera, write_cameras_toml
from gaitfit.io.keypoints import BODY_25, N_KEYPOINTS, write_openpose_folder
from gaitfit.io.results import JOINT_NAMES, write_angles_csv, write_joints_csv
from gaitfit.io.trial import Trial, write_trial
from gaitfit.synth.detector import body25_points
from gaitfit.synth.mean_gait import mean_gait
from gaitfit.synth.scene import default_rig
from gaitfit.synth.trial import full_body_states

__all__ = ["SyntheticKeypointTrial", "write_keypoint_trial"]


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
    track = mean_gait(n_frames, fps, height_m=height_m, seed=seed)
    x, lengths = track.x, track.lengths
    cams = tuple(cameras) if cameras is not None else tuple(default_rig(x[:, :2], n_cameras))
    frames = np.arange(n_frames)
    w = landmark_positions(model, x, lengths, JOINT_NAMES)  # (F, J, 3)
    full = load_model("full_body")
    x_full = full_body_states(full, x, len(model.dofs))
    body25 = body25_points(full, x_full, lengths_from_height(full, height_m))  # (F, 25, 3)
    xy25 = np.stack([cam.project(body25) for cam in cams], axis=1)  # (F, K, 25, 2)
    xy25 = xy25 + rng.normal(0.0, noise_px, xy25.shape)
    xy25[rng.random(xy25.shape[:-1]) < dropout] = np.nan
    xy = xy25[:, :, [BODY_25[n] for n in JOINT_NAMES]]
    (root / "ground_truth").mkdir(parents=True, exist_ok=True)
    write_cameras_toml(root / "cameras.toml", {c.name: c for c in cams})
    names = tuple(c.name for c in cams)
    write_trial(Trial(root, root.name, fps=fps, cameras=names, subject_height_m=height_m))
    for k, cam in enumerate(cams):
        kp = np.concatenate([xy25[:, k], np.full((n_frames, N_KEYPOINTS, 1), confidence)], axis=-1)
        write_openpose_folder(root / "keypoints" / cam.name, cam.name, frames, kp, decimals=4)
    write_angles_csv(root / "ground_truth" / "angles.csv", model, frames, fps, x)
    write_joints_csv(root / "ground_truth" / "joints.csv", frames, fps, w)
    return SyntheticKeypointTrial(root, cams, model, frames, fps, x, lengths, xy)
