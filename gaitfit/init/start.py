"""Starting states for every frame from the head track and the legs' phase (ch. 9.4, R9.5, R9.6, R7.4).

The mean gait (:mod:`gaitfit.body.mean_gait`) evaluated at the gait phase θ_t, placed on the
tracked path with the tracked heading, is the starting state of every frame (R9.6). θ_t comes
from the Gabor phase φ_t of the legs' spread (:func:`gaitfit.init.phase.gabor_phase`), which
counts *steps*: φ_t = 4π θ_t + ψ. The offset ψ is where in the cycle the mean gait's own legs are
widest: the model is rendered over one stride in the camera the spread was measured in and its
spread's second harmonic gives ψ (:func:`spread_phase_offset`), so no trial-specific constant is
needed. What φ cannot tell is which leg leads — θ_t or θ_t + ½.

Which leg leads (the near/far-leg question of ch. 7.4): from the side, the near leg hides the far
one and both hypotheses give the same silhouette; every view at an angle sees the legs' depth
order — the source's disparity of the leg edges (R7.4) is the two-camera case of it. Here the
model of each hypothesis is rendered into *all* cameras at frames where the legs are open, and
its leg silhouette (the rows up to 0.5 m above the floor) is compared with the subject's mask;
the hypothesis whose silhouettes disagree less, summed over cameras and frames, leads
(:func:`silhouette_disagreement`, :func:`choose_leading_leg`). On a treadmill the head does not
give the heading either; the same comparison over a grid of headings does.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.body import BodyModel, landmark_positions
from gaitfit.body.mean_gait import SOLE, mean_gait_angles
from gaitfit.camera import Camera
from gaitfit.init.phase import leg_spread
from gaitfit.render.labels import shape_label_crop, shape_label_image
from gaitfit.shape import Cone, TemplateAttachment
from gaitfit.shape.fitting_mesh import ShapeMeshes, shape_meshes

__all__ = [
    "LEG_BAND_M",
    "Hypothesis",
    "choose_leading_leg",
    "mean_gait_start",
    "model_mask",
    "silhouette_disagreement",
    "spread_phase_offset",
]

LEG_BAND_M = 0.5
"""Height above the floor (m) up to which the leg silhouettes are compared (below the hands)."""


def mean_gait_start(
    model: BodyModel,
    lengths: ArrayLike,
    theta: ArrayLike,
    path: ArrayLike,
    heading: ArrayLike,
    hip_scale: float = 1.0,
    add_offset: float = 0.0,
) -> NDArray:
    """States (F, n_dof) of the mean gait at θ_t on the tracked path and heading (R9.6).

    Parameters
    ----------
    theta : array_like, shape (F,)
        Strides since a right heel strike (the left leg is half a stride on).
    path : array_like, shape (F, 2)
        Pelvis position on the floor (m).
    heading : array_like, shape (F,) or scalar
        Walking direction (rad).
    hip_scale, add_offset : float
        From :func:`gaitfit.body.mean_gait.calibrate`: stride length and step width.

    The pelvis height puts the lowest sole point of either foot on the floor: the supporting
    foot's, except in double support where the mean gait's trailing toe would dip up to 4 cm
    into the floor (:func:`gaitfit.body.mean_gait.place_pelvis` holds the supporting foot only).
    """
    th = np.asarray(theta, dtype=float)
    L = np.asarray(lengths, dtype=float)
    x = mean_gait_angles(model, th + 0.5, th, hip_scale, add_offset, np.broadcast_to(heading, th.shape))
    x[:, model.dof_index("pelvis_tz")] = -landmark_positions(model, x, L, SOLE)[..., 2].min(axis=1)
    P = np.asarray(path, dtype=float)
    x[:, model.dof_index("pelvis_tx")] = P[:, 0]
    x[:, model.dof_index("pelvis_ty")] = P[:, 1]
    return x


def model_mask(
    model: BodyModel,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    lengths: ArrayLike,
    camera: Camera,
    x: ArrayLike,
) -> NDArray:
    """The fitting model's silhouette (H, W) bool at state x in one camera (its index buffer)."""
    return shape_label_image(camera, shape_meshes(model, cones, x, lengths, templates=templates)) >= 0


def spread_phase_offset(
    model: BodyModel,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    lengths: ArrayLike,
    camera: Camera,
    position: ArrayLike,
    heading: float,
    hip_scale: float = 1.0,
    add_offset: float = 0.0,
    samples: int = 40,
) -> float:
    """ψ (rad): the Gabor phase of the mean gait's leg spread in ``camera`` is 4π θ + ψ.

    The model walks one stride on the spot at ``position`` (m, floor) with ``heading``; its
    silhouette's :func:`leg_spread` s(θ) is taken at ``samples`` phases and ψ is the argument of
    its second harmonic Σ s(θ_j) e^{−4πiθ_j}: s ≈ a cos(4πθ + ψ), whose Gabor phase is 4πθ + ψ.
    nan when the legs are outside the image at a quarter or more of the phases.
    """
    th = np.arange(samples) / samples
    pos = np.broadcast_to(np.asarray(position, dtype=float), (samples, 2))
    X = mean_gait_start(model, lengths, th, pos, heading, hip_scale, add_offset)
    masks = [model_mask(model, cones, templates, lengths, camera, x) for x in X]
    s = leg_spread(masks, camera, pos)
    ok = np.isfinite(s)
    if ok.sum() < 0.75 * samples:  # the legs not (wholly) in view: no offset
        return float("nan")
    c = np.sum((s[ok] - s[ok].mean()) * np.exp(-4j * np.pi * th[ok]))
    return float(np.angle(c))


def _crop_mask(camera: Camera, meshes: ShapeMeshes, box: tuple[int, int, int, int]) -> NDArray:
    """The model's silhouette inside ``box`` (x0, y0, x1, y1) only, rendered in its own crop."""
    labels, (lx, ly) = shape_label_crop(camera, meshes)
    x0, y0, x1, y1 = box
    out = np.zeros((y1 - y0, x1 - x0), dtype=bool)
    ax, ay = max(x0, lx), max(y0, ly)
    bx, by = min(x1, lx + labels.shape[1]), min(y1, ly + labels.shape[0])
    if bx > ax and by > ay:
        out[ay - y0 : by - y0, ax - x0 : bx - x0] = labels[ay - ly : by - ly, ax - lx : bx - lx] >= 0
    return out


def _band_box(camera: Camera, p: NDArray, height_m: float) -> tuple[int, int, int, int] | None:
    """Image box (x0, y0, x1, y1) of the leg band at floor position p: ±0.8 m, 0 … height_m."""
    d = (-0.8, 0.8)
    corners = np.array([[p[0] + a, p[1] + b, z] for a in d for b in d for z in (0.0, height_m)])
    if np.any(camera.world_to_camera(corners)[:, 2] <= 0.05):
        return None
    q = camera.project(corners)
    x0, y0 = np.floor(q.min(axis=0)).astype(int)
    x1, y1 = np.ceil(q.max(axis=0)).astype(int) + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, camera.width), min(y1, camera.height)
    return (int(x0), int(y0), int(x1), int(y1)) if x1 - x0 > 2 and y1 - y0 > 2 else None


def silhouette_disagreement(
    model: BodyModel,
    cones: Sequence[Cone],
    templates: Sequence[TemplateAttachment],
    lengths: ArrayLike,
    cameras: Sequence[Camera],
    masks: Sequence[Sequence[NDArray]],
    states: ArrayLike,
    path: ArrayLike,
    band_m: float = LEG_BAND_M,
) -> NDArray:
    """Disagreement of model and subject silhouettes in the leg band, per frame and camera.

    |M_model ⊕ M_subject| / (|M_model| + |M_subject|) over the image box of the band from the floor
    to ``band_m`` (below the hands) at the frame's position: 0 when they coincide, 1 when they do
    not overlap. nan where the band leaves the image, or the subject's mask is empty there.

    Parameters
    ----------
    masks : sequence over frames of sequences over cameras of (H, W) bool
    states : array_like, shape (F, n_dof)
    path : array_like, shape (F, 2)

    Returns
    -------
    ndarray, shape (F, K)
    """
    X, P = np.asarray(states, dtype=float), np.asarray(path, dtype=float)
    out = np.full((X.shape[0], len(cameras)), np.nan)
    for f, x in enumerate(X):
        for k, cam in enumerate(cameras):
            box = _band_box(cam, P[f], band_m)
            if box is None:
                continue
            x0, y0, x1, y1 = box
            obs = np.asarray(masks[f][k], dtype=bool)[y0:y1, x0:x1]
            if not obs.any():
                continue
            mod = _crop_mask(cam, shape_meshes(model, cones, x, lengths, templates=templates), box)
            out[f, k] = float((obs ^ mod).sum()) / float(obs.sum() + mod.sum())
    return out


@dataclass(frozen=True)
class Hypothesis:
    """One starting hypothesis: θ shift (0 or ½ stride) and heading offset (rad), with its score."""

    theta_shift: float
    heading_offset: float
    score: float


def choose_leading_leg(
    score: Callable[[float, float], float],
    headings: Iterable[float] = (0.0,),
    shifts: Sequence[float] = (0.0, 0.5),
) -> list[Hypothesis]:
    """All hypotheses ``shifts`` (θ shift: 0 or ½) × ``headings``, best (least disagreement) first.

    ``score(theta_shift, heading_offset)`` is the mean silhouette disagreement of a hypothesis.
    """
    hyps = [Hypothesis(s, h, float(score(s, h))) for h in headings for s in shifts]
    return sorted(hyps, key=lambda h: (np.nan_to_num(h.score, nan=np.inf), h.theta_shift, h.heading_offset))
