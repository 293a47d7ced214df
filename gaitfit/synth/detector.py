"""Synthetic 2D-keypoint detections with the errors of a real detector (OpenPose BODY_25).

True keypoints (joint centres and surface points of the full-body model) are projected into a
camera and disturbed the way real detectors err: Gaussian pixel noise that scales with the image
size, a systematic offset of the hip keypoints (Needham et al. 2021 report 30–50 mm for OpenPose
against marker-based hip joint centres), missed keypoints (confidence 0), occasional left/right
swaps of a whole person, and confidences spread over a range. All parameters are recorded in the
trial's ``trial.toml``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from gaitfit.body import BodyModel, landmark_positions
from gaitfit.camera import Camera
from gaitfit.io.keypoints import BODY_25, N_KEYPOINTS

__all__ = ["DetectorErrors", "body25_points", "detect", "visible_points"]

_LR_PAIRS = [
    (BODY_25[f"{n}_l"], BODY_25[f"{n}_r"])
    for n in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "eye", "ear", "toe", "small_toe", "heel")
]


@dataclass(frozen=True)
class DetectorErrors:
    """Error model of the synthetic detector.

    Attributes
    ----------
    noise_px : float
        σ of the Gaussian pixel noise at 640×480; scaled with the image width.
    hip_offset_m : float
        Systematic 3D offset of both hip keypoints from the hip joint centres (m): upwards and
        outwards in the pelvis frame, as OpenPose's hips sit above and lateral of the joint.
    miss_rate : float
        Probability that a keypoint is not detected (written as 0, 0, 0).
    swap_rate : float
        Probability that a camera frame labels left and right the other way round.
    confidence : tuple of float
        Range of the confidences of detected keypoints.
    occluded_factor : float
        A keypoint hidden behind the body (another limb in front) is still guessed, as detectors
        do, but with its confidence multiplied by this and twice the pixel noise.
    """

    noise_px: float = 4.0
    hip_offset_m: float = 0.04
    miss_rate: float = 0.02
    swap_rate: float = 0.01
    confidence: tuple[float, float] = (0.5, 0.95)
    occluded_factor: float = 0.5

    def to_dict(self) -> dict:
        """The parameters, for ``trial.toml``."""
        d = asdict(self)
        d["confidence"] = list(self.confidence)
        return d


def body25_points(full: BodyModel, x_full: NDArray, lengths: NDArray, hip_offset_m: float = 0.0) -> NDArray:
    """World positions (F, 25, 3) of the BODY_25 keypoints of the full-body model.

    Joint keypoints are the model's joint centres (hips moved by ``hip_offset_m`` upwards and
    outwards); face points are placed on the head, the small toes beside the big toes.
    """
    w = landmark_positions(full, x_full, lengths)
    lm = {n: w[:, i] for i, n in enumerate(full.landmark_names)}
    heading = x_full[:, full.dof_index("pelvis_rz")]
    fwd = np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=-1)
    left = np.stack([-np.sin(heading), np.cos(heading), np.zeros_like(heading)], axis=-1)
    up = np.array([0.0, 0.0, 1.0])
    head = lm["neck"] + 0.55 * (lm["head_top"] - lm["neck"])
    off = hip_offset_m / np.sqrt(2.0)
    pts = {
        "nose": head + 0.09 * fwd,
        "eye_l": head + 0.07 * fwd + 0.035 * left + 0.03 * up,
        "eye_r": head + 0.07 * fwd - 0.035 * left + 0.03 * up,
        "ear_l": head + 0.075 * left,
        "ear_r": head - 0.075 * left,
        "mid_hip": lm["pelvis"] + off * up,
        "hip_l": lm["hip_l"] + off * (up + left),
        "hip_r": lm["hip_r"] + off * (up - left),
        "small_toe_l": lm["toe_l"] + 0.04 * left - 0.02 * fwd,
        "small_toe_r": lm["toe_r"] - 0.04 * left - 0.02 * fwd,
    }
    out = np.zeros((len(x_full), N_KEYPOINTS, 3))
    for name, i in BODY_25.items():
        out[:, i] = pts[name] if name in pts else lm[name]
    return out


def detect(
    camera: Camera,
    points: NDArray,
    errors: DetectorErrors,
    rng: np.random.Generator,
    visible: NDArray | None = None,
) -> NDArray:
    """Detections (F, 25, 3) — x px, y px, confidence — of keypoints ``points`` (F, 25, 3).

    Keypoints outside the image or behind the camera are missed; keypoints not ``visible``
    (F, 25) — hidden behind the body — are guessed with less confidence and more noise.
    """
    F, J = points.shape[:2]
    xy = camera.project(points)
    scale = camera.width / 640.0
    hidden = np.zeros((F, J), bool) if visible is None else ~np.asarray(visible, bool)
    noise = errors.noise_px * scale * np.where(hidden, 2.0, 1.0)
    xy = xy + rng.normal(0.0, 1.0, xy.shape) * noise[..., None]
    conf = rng.uniform(*errors.confidence, size=(F, J)) * np.where(hidden, errors.occluded_factor, 1.0)
    ok = camera.in_front(points) & (xy[..., 0] >= 0) & (xy[..., 0] <= camera.width - 1)
    ok &= (xy[..., 1] >= 0) & (xy[..., 1] <= camera.height - 1)
    ok &= rng.random((F, J)) >= errors.miss_rate
    out = np.concatenate([xy, conf[..., None]], axis=-1)
    swap = rng.random(F) < errors.swap_rate
    for a, b in _LR_PAIRS if J == N_KEYPOINTS else ():
        out[swap, a], out[swap, b] = out[swap, b].copy(), out[swap, a].copy()
        ok[swap, a], ok[swap, b] = ok[swap, b].copy(), ok[swap, a].copy()
    out[~ok] = 0.0
    return out


def visible_points(camera: Camera, points: NDArray, depth: NDArray, tolerance_m: float = 0.12) -> NDArray:
    """Whether keypoints (J, 3) are seen (J,) bool, given the frame's rendered depth buffer (H, W).

    A keypoint is a joint centre inside a limb, so the surface in front of it is a few
    centimetres nearer; it counts as hidden when the first surface along its pixel is more than
    ``tolerance_m`` nearer than the point itself (another limb or the trunk in front).
    """
    p = np.rint(camera.project(points)).astype(int)
    z = camera.world_to_camera(points)[:, 2]
    inside = (
        (p[:, 0] >= 0) & (p[:, 0] < depth.shape[1]) & (p[:, 1] >= 0) & (p[:, 1] < depth.shape[0]) & (z > 0)
    )
    seen = np.zeros(len(points), bool)
    d = depth[p[inside, 1], p[inside, 0]]
    seen[inside] = ~(d < z[inside] - tolerance_m)
    return seen
