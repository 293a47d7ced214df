"""Per-camera left/right label swaps of 2D detectors, caught by the other cameras (fit/left_right.py)."""

import json
import logging
from dataclasses import replace

import numpy as np
import pytest
from conftest import compact_rig

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.errors import InputError
from gaitfit.fit.keypoint_trial import fit_trial
from gaitfit.fit.keypoints import (
    FIT_JOINTS,
    KeypointFitSettings,
    KeypointObservations,
    frame_subject,
)
from gaitfit.fit.left_right import (
    SwapRule,
    exchange_left_right,
    find_left_right_swaps,
    left_right_permutation,
)
from gaitfit.io.keypoints import BODY_25
from gaitfit.synth import default_rig, mean_gait

LEGS = load_model("legs")
L = lengths_from_height(LEGS, 1.75)
CAMS = compact_rig()
NAMES = tuple(c.name for c in CAMS)
PERM = left_right_permutation(FIT_JOINTS)
ANGLES = [i for i, d in enumerate(LEGS.dof_names) if not d.startswith("pelvis_t")]
SETTINGS = KeypointFitSettings(sigma_px=1.0)  # Huber, as the CLI fits


def projected(X, cams=CAMS):
    w = landmark_positions(LEGS, X, L, FIT_JOINTS)
    return np.stack([c.project(w) for c in cams], axis=-3)  # (F, K, J, 2)


def displacement_px(true_xy):
    """Median distance (px) between each view's legs and the same view with the labels exchanged."""
    return np.median(np.linalg.norm(true_xy[..., PERM, :] - true_xy, axis=-1), axis=-1)


def test_permutation_pairs_the_sides_and_keeps_unpaired_joints():
    joints = ("hip_l", "knee_l", "hip_r", "pelvis", "knee_r", "toe_l")
    np.testing.assert_array_equal(left_right_permutation(joints), [2, 4, 0, 3, 1, 5])
    xy = np.arange(2 * 6 * 2, dtype=float).reshape(2, 6, 2)
    conf = np.tile(np.linspace(0.1, 0.6, 6), (2, 1))
    new_xy, new_conf = exchange_left_right(xy, conf, np.array([False, True]), joints)
    np.testing.assert_array_equal(new_xy[0], xy[0])
    np.testing.assert_array_equal(new_xy[1], xy[1][[2, 4, 0, 3, 1, 5]])
    np.testing.assert_array_equal(new_conf[1], conf[1][[2, 4, 0, 3, 1, 5]])
    assert np.all(xy == np.arange(24).reshape(2, 6, 2))  # inputs untouched


def test_bad_arguments_name_themselves():
    with pytest.raises(InputError, match="ratio"):
        SwapRule(ratio=1.5)
    with pytest.raises(InputError, match="predicted"):
        find_left_right_swaps(
            np.zeros((4, 10, 2)), np.ones((4, 10)), CAMS, FIT_JOINTS, 0.3, np.zeros((3, 10, 2))
        )


def test_a_swapped_camera_is_found_exactly_and_the_fit_is_the_unswapped_one(caplog):
    """cam1 swapped in 5 of 20 frames, frame 0 (no prediction yet) among them: exactly those are
    exchanged, the fit equals the fit of the unswapped keypoints, and without the check the
    Huber fit averages the swapped view in (degrees off in every swapped frame)."""
    F, frames, k = 20, [0, 4, 9, 13, 17], 1
    X = mean_gait(F, 50.0).x
    true = projected(X)
    assert np.all(displacement_px(true[frames, k]) > 15)  # the swaps are visible in that view
    xy = true + np.random.default_rng(0).normal(0, 1.0, true.shape)
    conf = np.ones((F, 4, 10))
    bad = xy.copy()
    bad[frames, k] = bad[frames, k][:, PERM]
    clean = fit_trial(
        LEGS, CAMS, KeypointObservations(NAMES, FIT_JOINTS, np.arange(F), xy, conf), L, SETTINGS
    )
    swapped_obs = KeypointObservations(NAMES, FIT_JOINTS, np.arange(F), bad, conf)
    with caplog.at_level(logging.INFO, logger="gaitfit.fit.keypoint_trial"):
        fixed = fit_trial(LEGS, CAMS, swapped_obs, L, SETTINGS)
    assert clean.swapped == {}
    assert fixed.swapped == {f: ("cam1",) for f in frames}
    np.testing.assert_array_equal(fixed.observations.xy, xy)  # the corrected labels are kept
    np.testing.assert_allclose(fixed.x, clean.x, atol=1e-9)
    lines = [r.getMessage() for r in caplog.records if "left/right" in r.getMessage()]
    assert lines == ["camera cam1: left/right labels exchanged in 5 of 20 frames (0, 4, 9, 13, 17)"]
    as_is = fit_trial(LEGS, CAMS, swapped_obs, L, replace(SETTINGS, check_left_right=False))
    assert as_is.swapped == {}
    worst_deg = np.degrees(np.abs(as_is.x - clean.x)[frames][:, ANGLES]).max(axis=1)
    assert worst_deg.min() > 1.0, worst_deg
    truth_err = {
        n: np.degrees(np.abs(r.x - X)[frames][:, ANGLES]).max()
        for n, r in (("fixed", fixed), ("as_is", as_is))
    }
    assert truth_err["as_is"] > 1.5 * truth_err["fixed"], truth_err


@pytest.mark.parametrize("noise_px", [1.0, 2.0])
def test_no_swaps_no_false_positives(noise_px):
    """Correct labels at 1–2 px noise: nothing exchanged over a whole trial, nor by the
    cross-view search alone (no prediction) in any frame of two rigs."""
    F = 60
    X = mean_gait(F, 50.0).x
    rng = np.random.default_rng(int(noise_px))
    xy = projected(X) + rng.normal(0, noise_px, (F, 4, 10, 2))
    obs = KeypointObservations(NAMES, FIT_JOINTS, np.arange(F), xy, np.full((F, 4, 10), 0.9))
    assert fit_trial(LEGS, CAMS, obs, L, SETTINGS).swapped == {}
    for cams in (CAMS, default_rig(X[:, :2], 4), default_rig(X[:, :2], 6)):
        xy = projected(X, cams) + rng.normal(0, noise_px, (F, len(cams), 10, 2))
        found = [
            find_left_right_swaps(xy[f], np.ones((len(cams), 10)), cams, FIT_JOINTS, 0.3) for f in range(F)
        ]
        assert not np.any(found)


def test_two_cameras_need_a_prediction():
    """Two cameras cannot outvote each other: without a prediction nothing is flipped (frame 0);
    with the previous frame's fit the swapped view is found."""
    F, cams = 12, CAMS[:2]
    X = mean_gait(F, 50.0).x
    true = projected(X, cams)
    xy = true + np.random.default_rng(1).normal(0, 1.0, true.shape)
    xy[[0, 6], 1] = xy[[0, 6], 1][:, PERM]
    conf = np.ones((2, 10))
    assert displacement_px(true[0, 1]) > 15
    assert not find_left_right_swaps(xy[0], conf, cams, FIT_JOINTS, 0.3).any()
    np.testing.assert_array_equal(
        find_left_right_swaps(xy[0], conf, cams, FIT_JOINTS, 0.3, predicted=true[0]), [False, True]
    )
    obs = KeypointObservations(("cam0", "cam1"), FIT_JOINTS, np.arange(F), xy, np.ones((F, 2, 10)))
    assert fit_trial(LEGS, cams, obs, L, SETTINGS).swapped == {6: ("cam1",)}


def test_the_majority_keeps_its_labels_and_all_cameras_are_never_flipped():
    X = mean_gait(20, 50.0).x
    true_all = projected(X)
    rng = np.random.default_rng(2)
    conf = np.ones((4, 10))
    for f in range(4, 20, 3):
        true = true_all[f]
        assert np.all(displacement_px(true) > 15)
        xy = true + rng.normal(0, 1.0, true.shape)
        for pair in ([1, 2], [2, 3], [0, 2]):
            two = xy.copy()
            two[pair] = two[pair][:, PERM]
            # two of four swapped: a mirror tie without a prediction, resolved by the prediction
            assert not find_left_right_swaps(two, conf, CAMS, FIT_JOINTS, 0.3).any(), (f, pair)
            np.testing.assert_array_equal(
                find_left_right_swaps(two, conf, CAMS, FIT_JOINTS, 0.3, predicted=true_all[f - 1]),
                np.isin(np.arange(4), pair),
            )
        # every view disagrees with the prediction: the prediction is the mirror image, not the views
        assert not find_left_right_swaps(xy[:, PERM], conf, CAMS, FIT_JOINTS, 0.3, predicted=true).any()
    # a camera that does not see the legs is not judged
    conf[3, :] = 0.0
    one = xy.copy()
    one[3] = one[3][PERM]
    assert not find_left_right_swaps(one, conf, CAMS, FIT_JOINTS, 0.3).any()


def test_a_swap_smaller_than_a_tenth_of_the_leg_is_left_alone():
    """Legs nearly overlapping in a view (frame 0, cam2: 7 px apart, the leg 108 px long): the
    exchanged labels fit the prediction exactly, but the difference is within a detector's
    scatter and is not acted on."""
    true = projected(mean_gait(20, 50.0).x)[0]
    leg_px = np.linalg.norm(true[2, FIT_JOINTS.index("hip_l")] - true[2, FIT_JOINTS.index("ankle_l")])
    assert SwapRule().min_px < displacement_px(true[2]) < 0.1 * leg_px
    assert displacement_px(true[1]) > 0.1 * leg_px
    for k, expected in ((2, False), (1, True)):
        xy = true.copy()
        xy[k] = xy[k][PERM]
        found = find_left_right_swaps(xy, np.ones((4, 10)), CAMS, FIT_JOINTS, 0.3, predicted=true)
        np.testing.assert_array_equal(found, np.arange(4) == k if expected else np.zeros(4, bool))


def test_whole_person_swaps_of_the_synthetic_detector_are_caught():
    """gaitfit.synth.detector swaps all left/right keypoints of a camera frame at ``swap_rate``
    (here 15 %), with its other errors (4 px noise, hip offset, misses, confidences 0.5–0.95):
    every swap that moves the legs by more than 20 px is found, no correct view is flipped, and
    the angle errors of the frames with a swap halve."""
    from gaitfit.synth.detector import DetectorErrors, body25_points, detect
    from gaitfit.synth.trial import full_body_states

    full = load_model("full_body")
    F = 30
    track = mean_gait(F, 50.0)
    cams = default_rig(track.x[:, :2], 4)
    points = body25_points(
        full, full_body_states(full, track.x, len(LEGS.dofs)), lengths_from_height(full, 1.75)
    )
    idx = [BODY_25[n] for n in FIT_JOINTS]
    rng = np.random.default_rng(1)
    det = np.stack([detect(c, points, DetectorErrors(swap_rate=0.15), rng)[:, idx] for c in cams], axis=1)
    truth = np.stack([c.project(points[:, idx]) for c in cams], axis=1)
    seen = det[..., 2] > 0

    def median_px(a, b):
        return np.nanmedian(np.where(seen, np.linalg.norm(a - b, axis=-1), np.nan), axis=-1)

    swapped = median_px(det[..., :2], truth[:, :, PERM]) < median_px(det[..., :2], truth)
    clear = swapped & (displacement_px(truth) > 20)
    assert clear.sum() >= 8
    xy = np.where(seen[..., None], det[..., :2], np.nan)
    obs = KeypointObservations(tuple(c.name for c in cams), FIT_JOINTS, np.arange(F), xy, det[..., 2])
    settings = KeypointFitSettings()
    r = fit_trial(LEGS, cams, obs, track.lengths, settings)
    found = np.zeros((F, 4), bool)
    for f, names in r.swapped.items():
        found[f, [obs.cameras.index(n) for n in names]] = True
    assert not (found & ~swapped).any()
    assert found[clear].all()
    as_is = fit_trial(LEGS, cams, obs, track.lengths, replace(settings, check_left_right=False))
    frames = swapped.any(axis=1)
    err_deg = {
        n: np.median(np.degrees(np.abs(f.x - track.x)[frames][:, ANGLES]))
        for n, f in (("fixed", r), ("as_is", as_is))
    }
    assert err_deg["as_is"] > 1.5 * err_deg["fixed"], err_deg  # measured 3.9° and 1.9°


def test_fit_json_lists_the_swaps(tmp_path):
    """fit-keypoints writes the exchanged (camera, frames) and their count into fit.json."""
    from gaitfit.pipeline.fit_keypoints import run_fit_keypoints
    from gaitfit.synth import write_keypoint_trial

    trial = write_keypoint_trial(tmp_path / "walk", n_frames=12, noise_px=0.5, seed=3)
    cam = trial.cameras[2].name
    pairs = [(BODY_25[f"{n}_l"], BODY_25[f"{n}_r"]) for n in ("hip", "knee", "ankle", "heel", "toe")]
    w = landmark_positions(LEGS, trial.x, trial.lengths, FIT_JOINTS)
    assert np.all(displacement_px(trial.cameras[2].project(w)[[0, 7]]) > 15)
    for f in (0, 7):
        path = trial.folder / "keypoints" / cam / f"{cam}_{f:012d}_keypoints.json"
        doc = json.loads(path.read_text())
        kp = np.array(doc["people"][0]["pose_keypoints_2d"]).reshape(25, 3)
        for a, b in pairs:
            kp[[a, b]] = kp[[b, a]]
        doc["people"][0]["pose_keypoints_2d"] = kp.ravel().tolist()
        path.write_text(json.dumps(doc))
    summary = run_fit_keypoints(trial.folder / "keypoints", trial.folder / "cameras.toml", tmp_path / "out")
    fit = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert fit["left_right_swaps"] == summary["left_right_swaps"]
    assert fit["left_right_swaps"]["count"] == 2
    assert fit["left_right_swaps"]["frames"] == {
        c.name: ([0, 7] if c.name == cam else []) for c in trial.cameras
    }
    assert fit["settings"]["check_left_right"] is True


def test_a_view_swapped_by_more_than_a_leg_is_still_the_subject():
    """The person nearest the prediction *or its mirror image* is the subject: a view whose sides
    are swapped lies farther from the prediction than a leg length when the legs are far apart in
    it (a lunge seen from the side; the Pose2Sim demo, cam02, frames 41–57), and was taken for
    somebody else — its observations dropped instead of corrected."""
    true = projected(mean_gait(2, 50.0).x)[0]  # (K, J, 2)
    pred = true.copy()
    k = 1
    # spread the legs in view k: left leg 250 px to the left of the right one, hip to ankle 220 px
    side = np.where(np.array([n.endswith("_l") for n in FIT_JOINTS]), -125.0, 125.0)
    pred[k, :, 0] = 320.0 + side
    level = [np.char.startswith(FIT_JOINTS, p) for p in ("hip", "knee")]
    pred[k, :, 1] = np.select(level, [100.0, 210.0], 320.0)
    swapped = pred[k][PERM]
    assert np.median(np.linalg.norm(swapped - pred[k], axis=-1)) > 220.0  # farther than the leg
    people = [np.concatenate([p, np.ones((len(FIT_JOINTS), 1))], axis=-1)[None] for p in pred]
    people[k] = np.concatenate([swapped, np.ones((len(FIT_JOINTS), 1))], axis=-1)[None]
    xy, conf, flip = frame_subject(people, pred, pred, CAMS, FIT_JOINTS, 0.3)
    np.testing.assert_array_equal(flip, [False, True, False, False])
    np.testing.assert_allclose(xy, pred)
    assert np.all(conf == 1.0)
    # somebody else as far away is still refused
    people[k] = np.concatenate([pred[k] + [400.0, 0.0], np.ones((len(FIT_JOINTS), 1))], axis=-1)[None]
    xy, conf, flip = frame_subject(people, pred, pred, CAMS, FIT_JOINTS, 0.3)
    assert np.isnan(xy[k]).all() and not conf[k].any() and not flip.any()
