"""estimate_height: the frames triangulated together give the height of frame-by-frame triangulation."""

import numpy as np
from conftest import compact_rig

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.camera import triangulate
from gaitfit.fit.keypoints import FIT_JOINTS, KeypointCandidates
from gaitfit.pipeline.fit_keypoints import estimate_height
from gaitfit.synth import mean_gait

LEGS = load_model("legs")
CAMS = compact_rig()


def candidates(rng: np.random.Generator, n_frames: int) -> KeypointCandidates:
    """A 1.70 m subject with 2 px noise, a bystander in some views, a view without anybody."""
    x = mean_gait(n_frames, 50.0).x
    w = landmark_positions(LEGS, x, lengths_from_height(LEGS, 1.70), FIT_JOINTS)  # (F, J, 3)
    people = []
    for f in range(n_frames):
        per_cam = []
        for k, cam in enumerate(CAMS):
            subject = np.concatenate(
                [cam.project(w[f]) + rng.normal(0, 2.0, (10, 2)), np.full((10, 1), 0.9)], 1
            )
            person = [subject]
            if (f + k) % 3 == 0:  # a bystander, less confident
                person.append(np.concatenate([subject[:, :2] + 80.0, np.full((10, 1), 0.5)], 1))
            if f == 2 and k == 1:
                person = []
            per_cam.append(np.stack(person) if person else np.zeros((0, 10, 3)))
        people.append(tuple(per_cam))
    return KeypointCandidates(tuple(c.name for c in CAMS), FIT_JOINTS, np.arange(n_frames), tuple(people))


def frame_by_frame(cand: KeypointCandidates, min_confidence: float) -> float:
    """The height as estimate_height took it before: one triangulation per frame."""
    j = {n: i for i, n in enumerate(cand.joints)}
    legs = []
    for people in cand.people:
        if any(p.shape[0] == 0 for p in people):
            continue
        best = [p[np.argmax(p[:, :, 2].sum(axis=1))] for p in people]
        xy = np.stack([b[:, :2] for b in best], axis=1)
        wt = np.stack([np.where(b[:, 2] >= min_confidence, np.sqrt(b[:, 2]), 0.0) for b in best], axis=1)
        pts = triangulate(CAMS, xy, wt).points
        for s in "lr":
            hip, knee, ankle = pts[j[f"hip_{s}"]], pts[j[f"knee_{s}"]], pts[j[f"ankle_{s}"]]
            legs.append(np.linalg.norm(hip - knee) + np.linalg.norm(knee - ankle))
    fractions = LEGS.length_fractions[[LEGS.length_index("thigh"), LEGS.length_index("shank")]].sum()
    return float(np.median(legs) / fractions)


def test_all_frames_at_once_equal_frame_by_frame():
    cand = candidates(np.random.default_rng(4), 12)
    height = estimate_height(LEGS, CAMS, cand, 0.3)
    assert height == frame_by_frame(cand, 0.3)
    assert abs(height - 1.70) < 0.02


def test_too_few_frames_give_none():
    cand = candidates(np.random.default_rng(5), 3)
    one = KeypointCandidates(cand.cameras, cand.joints, cand.frames[:1], cand.people[:1])
    assert estimate_height(LEGS, CAMS, one, 0.3) is None  # two legs of one frame
    empty = tuple(tuple(np.zeros((0, 10, 3)) for _ in CAMS) for _ in range(2))
    assert (
        estimate_height(
            LEGS, CAMS, KeypointCandidates(cand.cameras, cand.joints, cand.frames[:2], empty), 0.3
        )
        is None
    )
