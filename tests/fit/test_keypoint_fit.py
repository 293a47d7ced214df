"""Fit of the leg model to 2D keypoints (6.7): Jacobians, covariance, rank defect, recovery."""

import numpy as np
import pytest
from conftest import compact_rig

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.fit.keypoint_trial import fit_trial
from gaitfit.fit.keypoints import (
    FIT_JOINTS,
    KeypointFitSettings,
    KeypointObservations,
    fit_frame,
    hips_seen,
    initial_state,
    keypoint_rows,
    trial_keypoint_rows,
)
from gaitfit.synth import mean_gait

LEGS = load_model("legs")
L = lengths_from_height(LEGS, 1.75)
CAMS = compact_rig()
PLAIN = KeypointFitSettings(sigma_px=1.0, robust=None, min_confidence=0.0)


def true_pose(frame=7):
    return mean_gait(20, 50.0).x[frame]


def project(x, cams=CAMS, lengths=L):
    w = landmark_positions(LEGS, x, lengths, FIT_JOINTS)
    return np.stack([c.project(w) for c in cams])  # (K, J, 2)


def test_composed_jacobian_dp_dx_matches_central_differences():
    """∂p/∂x = ∂p/∂w · ∂w/∂x (5.13) and ∂p/∂lengths, as assembled into rows (6.7)."""
    rng = np.random.default_rng(0)
    x = true_pose() + rng.normal(0, 0.05, 12)
    xy = project(true_pose())
    conf = np.ones(xy.shape[:2])
    li = {LEGS.length_index(n): 12 + k for k, n in enumerate(("thigh", "shank", "foot"))}

    def residual(z):
        Lz = L.copy()
        Lz[list(li)] = z[12:]
        blocks = keypoint_rows(LEGS, CAMS, z[:12], Lz, xy, conf, PLAIN, length_cols=li)
        return np.concatenate([b.r for b in blocks])

    def jacobian(z):
        Lz = L.copy()
        Lz[list(li)] = z[12:]
        blocks = keypoint_rows(LEGS, CAMS, z[:12], Lz, xy, conf, PLAIN, length_cols=li)
        J = np.zeros((sum(b.J.shape[0] for b in blocks), z.size))
        row = 0
        for b in blocks:
            J[row : row + b.J.shape[0], b.cols] = b.J
            row += b.J.shape[0]
        return -J  # r = observed − model

    z = np.concatenate([x, L[list(li)]])
    assert check_jacobian(residual, jacobian, z) < 1e-6


def test_rows_of_all_frames_at_once_are_those_of_frame_by_frame():
    """trial_keypoint_rows: the blocks of keypoint_rows per frame (columns shifted), same numbers."""
    rng = np.random.default_rng(5)
    X = mean_gait(20, 50.0).x[2:8] + rng.normal(0, 0.02, (6, 12))
    xy = np.stack([project(x) for x in mean_gait(20, 50.0).x[2:8]]) + rng.normal(0, 2.0, (6, 4, 10, 2))
    conf = rng.uniform(0.0, 1.0, (6, 4, 10))
    xy[1] = np.nan  # a frame without keypoints gives no block
    xy[3, 2, 4] = np.nan
    settings = KeypointFitSettings(min_confidence=0.3)
    li = {LEGS.length_index("thigh"): 72, LEGS.length_index("foot"): 73}
    together = trial_keypoint_rows(LEGS, CAMS, X, L, xy, conf, settings, length_cols=li)
    alone = []
    for f in range(6):
        cols = np.arange(12 * f, 12 * f + 12)
        alone += keypoint_rows(LEGS, CAMS, X[f], L, xy[f], conf[f], settings, x_cols=cols, length_cols=li)
    assert len(together) == len(alone) == 5
    for a, b in zip(together, alone, strict=True):
        for name in ("cols", "J", "r", "sigma", "group"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.kind == b.kind == "point2d"


def test_exact_keypoints_recover_the_pose():
    x_true = true_pose()
    res, violations = fit_frame(
        LEGS,
        CAMS,
        L,
        project(x_true),
        np.ones((4, 10)),
        LEGS.default_state() + [0, 0, 0.0, 0.1, *[0.0] * 8],
        PLAIN,
    )
    assert res.success and not violations
    np.testing.assert_allclose(res.x, x_true, atol=1e-7)


@pytest.mark.parametrize("robust", [None, "huber"])
def test_covariance_matches_monte_carlo_scatter(robust):
    """500 noisy re-fits (σ = 1 px, 4 cameras): empirical SD within 15 % of σ̂, ≥ 99 % inside ±3σ̂.

    Also with Huber re-weighting, the CLI's default: σ̂0 then carries Huber's correction.
    """
    settings = KeypointFitSettings(sigma_px=1.0, robust=robust, min_confidence=0.0)
    rng = np.random.default_rng(42)
    x_true = true_pose()
    clean = project(x_true)
    conf = np.ones(clean.shape[:2])
    n_runs = 500
    est = np.empty((n_runs, 12))
    sd = np.empty((n_runs, 12))
    for i in range(n_runs):
        res, _ = fit_frame(LEGS, CAMS, L, clean + rng.normal(0, 1.0, clean.shape), conf, x_true, settings)
        assert res.success
        est[i], sd[i] = res.x, res.sd
    err = est - x_true
    predicted = sd.mean(axis=0)
    empirical = err.std(axis=0, ddof=1)
    ratio = empirical / predicted
    assert np.all(np.abs(ratio - 1) < 0.15), dict(zip(LEGS.dof_names, ratio.round(3), strict=True))
    inside = np.abs(err) <= 3 * sd
    # pooled over DOFs as the criterion reads; per DOF the binomial scatter of 500 runs
    # (expected 99.6 % with σ̂0 estimated from 68 redundant rows, SD 0.3 %) allows a little less
    assert inside.mean() >= 0.99
    assert inside.mean(axis=0).min() >= 0.98


@pytest.mark.parametrize("missing", [None, "hip_l", "hip_r", "both"])
def test_the_hips_alone_give_the_pelvis_position_of_the_full_start(missing, monkeypatch):
    """A chain's start triangulates the hips only: the same pelvis position (to rounding), the same
    None where neither hip is seen by two cameras; the feet's heading is what it leaves out."""
    import gaitfit.fit.keypoints as keypoints_module

    x_true = true_pose()
    xy = project(x_true) + np.random.default_rng(3).normal(0.0, 0.5, (4, 10, 2))
    conf = np.ones((4, 10))
    hip = {name: FIT_JOINTS.index(name) for name in ("hip_l", "hip_r")}
    gone = {"hip_l": [hip["hip_l"]], "hip_r": [hip["hip_r"]], "both": list(hip.values())}.get(missing, [])
    xy[1:, gone] = np.nan  # seen by camera 0 alone
    full = initial_state(LEGS, CAMS, L, xy, conf, PLAIN)
    points = []
    triangulate = keypoints_module.triangulate
    monkeypatch.setattr(
        keypoints_module, "triangulate", lambda c, p, w: points.append(len(p)) or triangulate(c, p, w)
    )
    hips = initial_state(LEGS, CAMS, L, xy, conf, PLAIN, hips_only=True)
    assert points == [2]  # the two hips, not the 10 joints
    assert hips_seen(xy, conf, PLAIN) == (missing != "both")  # the chain's test where it starts from a fit
    if missing == "both":
        assert full is None and hips is None
        return
    t = [LEGS.dof_index(d) for d in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]
    np.testing.assert_allclose(hips[t], full[t], rtol=0.0, atol=1e-9)
    if missing is None:  # and it is the pelvis (one hip alone stands for it, a hip's width off)
        np.testing.assert_allclose(hips[t[:2]], x_true[t[:2]], atol=0.05)


def test_a_start_with_the_hips_alone_leaves_the_feet_heading_out():
    """Heels and toes exchanged in every view (the feet point backwards): the full start turns the
    pelvis to the feet's heading, the hips-only start keeps the hips' own (the chain overwrites it)."""
    x_true = true_pose()
    xy = project(x_true)
    j = {n: i for i, n in enumerate(FIT_JOINTS)}
    for side in "lr":
        heel, toe = j[f"heel_{side}"], j[f"toe_{side}"]
        xy[:, [heel, toe]] = xy[:, [toe, heel]]
    conf = np.ones((4, 10))
    rz = LEGS.dof_index("pelvis_rz")
    full = initial_state(LEGS, CAMS, L, xy, conf, PLAIN)
    hips = initial_state(LEGS, CAMS, L, xy, conf, PLAIN, hips_only=True)
    assert np.cos(full[rz] - hips[rz]) < 0  # the feet turned it round
    assert np.cos(hips[rz] - x_true[rz]) > 0.99


def test_the_chain_starts_a_frame_from_the_fit_before_it_and_after_a_gap_from_the_hips(monkeypatch):
    """A frame after a fitted one starts from that fit's state, untriangulated; the first frame
    from the full start; a frame after one not fitted from the hips alone (the pelvis where it is
    now, the angles of the last fit); a frame whose hips no two cameras see is not fitted."""
    import gaitfit.fit.keypoint_trial as trial_module

    calls, starts, fits = [], [], []
    start, fit = trial_module.initial_state, trial_module.fit_frame

    def spy_start(*args, hips_only=False, **kwargs):
        calls.append(hips_only)
        return start(*args, hips_only=hips_only, **kwargs)

    def spy_fit(model, cameras, lengths, xy, conf, x0, *args):
        starts.append(np.array(x0))
        result = fit(model, cameras, lengths, xy, conf, x0, *args)
        fits.append(result[0].x)
        return result

    monkeypatch.setattr(trial_module, "initial_state", spy_start)
    monkeypatch.setattr(trial_module, "fit_frame", spy_fit)
    xs = mean_gait(6, 50.0).x
    xy = np.stack([project(x) for x in xs])
    hips = [FIT_JOINTS.index("hip_l"), FIT_JOINTS.index("hip_r")]
    xy[2, 1:, hips] = np.nan  # frame 2: the hips seen by camera 0 alone
    obs = KeypointObservations(tuple(c.name for c in CAMS), FIT_JOINTS, np.arange(6), xy, np.ones((6, 4, 10)))
    fit_result = fit_trial(LEGS, CAMS, obs, L, PLAIN)
    assert fit_result.failed == {2: "hips not seen by two cameras"}
    assert calls == [False, True]  # frame 0, and frame 3 after the gap
    assert len(starts) == 5  # frames 0, 1, 3, 4, 5
    np.testing.assert_array_equal(starts[1], fits[0])  # frame 1 from frame 0's fit
    np.testing.assert_array_equal(starts[3], fits[2])  # frame 4 from frame 3's
    np.testing.assert_array_equal(starts[4], fits[3])
    t = [LEGS.dof_index(d) for d in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]
    rest = np.setdiff1d(np.arange(12), t)
    np.testing.assert_array_equal(starts[2][rest], fits[1][rest])  # frame 3: the angles of frame 1's fit,
    assert np.max(np.abs(starts[2][t[:2]] - xs[3][t[:2]])) < 0.05  # the pelvis where frame 3's hips are
    assert np.max(np.abs(starts[2][t] - fits[1][t])) > 0.01  # (it walked on from frame 1)
    np.testing.assert_allclose(fit_result.x[[0, 1, 3, 4, 5]], xs[[0, 1, 3, 4, 5]], atol=1e-5)


def test_one_camera_reports_undetermined_dofs():
    """One camera: depth only from the perspective size of known segments (condition > 10³)."""
    x_true = true_pose()
    res, _ = fit_frame(LEGS, CAMS[:1], L, project(x_true, CAMS[:1]), np.ones((1, 10)), x_true, PLAIN)
    assert res.rank_defect > 0 and not res.success
    assert "pelvis_ty" in res.undetermined  # cam0 looks along +y: depth
    assert all(n in res.message for n in res.undetermined)
    assert np.all(np.isnan(res.sd[[LEGS.dof_index(n) for n in res.undetermined]]))
    res4, _ = fit_frame(LEGS, CAMS, L, project(x_true), np.ones((4, 10)), x_true, PLAIN)
    assert res4.success and res4.condition < 1e3
    # the whole-trial path never returns such a frame as numbers
    obs = KeypointObservations(
        ("cam0",), FIT_JOINTS, np.arange(1), project(x_true, CAMS[:1])[None], np.ones((1, 1, 10))
    )
    r = fit_trial(LEGS, CAMS[:1], obs, L, PLAIN)
    assert 0 in r.failed and np.all(np.isnan(r.x[0]))


def test_points_only_on_one_leg_name_the_other_legs_dofs():
    x_true = true_pose()
    xy = project(x_true)
    conf = np.ones((4, 10))
    conf[:, 5:] = 0.0  # right leg not detected
    res, _ = fit_frame(LEGS, CAMS, L, xy, conf, x_true, PLAIN)
    assert res.rank_defect >= 3
    assert {"knee_flex_r", "ankle_flex_r", "hip_add_r"} <= set(res.undetermined)
    assert "knee_flex_l" not in res.undetermined


def test_a_joint_seen_by_one_camera_still_contributes():
    """The right foot's heel and toe in one camera each still determine the ankle angle (R6.2)."""
    x_true = true_pose()
    xy = project(x_true)
    conf = np.ones((4, 10))
    conf[:, [FIT_JOINTS.index("heel_r"), FIT_JOINTS.index("toe_r")]] = 0.0
    without, _ = fit_frame(LEGS, CAMS, L, xy, conf, x_true, PLAIN)
    assert "ankle_flex_r" in without.undetermined
    conf[0, FIT_JOINTS.index("toe_r")] = 1.0
    conf[2, FIT_JOINTS.index("heel_r")] = 1.0
    with_one, _ = fit_frame(LEGS, CAMS, L, xy, conf, x_true, PLAIN)
    assert with_one.success and with_one.n_observations == without.n_observations + 4
    assert with_one.x[LEGS.dof_index("ankle_flex_r")] == pytest.approx(
        x_true[LEGS.dof_index("ankle_flex_r")], abs=1e-7
    )


def test_trial_fit_estimates_segment_lengths():
    rng = np.random.default_rng(3)
    F = 12
    X = mean_gait(F, 50.0).x
    true_L = lengths_from_height(LEGS, 1.75)
    true_L[LEGS.length_index("thigh")] *= 1.06  # this subject has long thighs
    xy = np.stack([project(x, lengths=true_L) for x in X]) + rng.normal(0, 0.5, (F, 4, 10, 2))
    obs = KeypointObservations(tuple(c.name for c in CAMS), FIT_JOINTS, np.arange(F), xy, np.ones((F, 4, 10)))
    settings = KeypointFitSettings(
        sigma_px=0.5, robust=None, estimate_lengths=("hip_half_width", "thigh", "shank", "foot")
    )
    r = fit_trial(LEGS, CAMS, obs, lengths_from_height(LEGS, 1.75), settings)
    assert not r.failed and r.trial_result is not None and r.trial_result.success
    for name in settings.estimate_lengths:
        i = LEGS.length_index(name)
        assert abs(r.lengths[i] - true_L[i]) < max(4 * r.lengths_sd[i], 1e-3), name
    assert np.nanmedian(r.reprojection_px) < 1.0
    assert np.all(np.abs(r.x - X) < 4.5 * r.sd)


def test_several_people_take_the_one_nearest_the_previous_fit():
    from gaitfit.fit.keypoints import KeypointCandidates

    X = mean_gait(4, 50.0).x
    people = []
    for f, x in enumerate(X):
        subject = np.concatenate([project(x), np.ones((4, 10, 1))], axis=-1)
        bystander = subject.copy()
        bystander[..., :2] += 150.0  # someone else, far away in every view
        bystander[..., 2] = 1.0 if f else 0.5  # more confident than the subject after frame 0
        people.append(tuple(np.stack([subject[k], bystander[k]]) for k in range(4)))
    cand = KeypointCandidates(tuple(c.name for c in CAMS), FIT_JOINTS, np.arange(4), tuple(people))
    r = fit_trial(LEGS, CAMS, cand, L, PLAIN)
    assert not r.failed
    np.testing.assert_allclose(r.x, X, atol=1e-6)


@pytest.mark.parametrize("dof", ["knee_flex_l"])
def test_limit_still_violated_at_convergence_is_a_failed_fit(dof):
    x = true_pose()
    x[LEGS.dof_index(dof)] = np.radians(-40)  # hyperextended beyond the -15° limit
    obs = KeypointObservations(
        tuple(c.name for c in CAMS), FIT_JOINTS, np.arange(1), project(x)[None], np.ones((1, 4, 10))
    )
    r = fit_trial(LEGS, CAMS, obs, L, PLAIN)
    assert 0 in r.failed and dof in r.failed[0]
    assert np.all(np.isnan(r.x[0]))


def test_first_frame_bystander_more_confident_in_one_view_is_not_taken():
    """Before any fit, a camera whose most confident person is a bystander takes the person the
    other cameras agree on; later, a view showing only the bystander gives no observations."""
    from gaitfit.fit.keypoints import KeypointCandidates

    X = mean_gait(2, 50.0).x
    people = []
    for f, x in enumerate(X):
        subject = np.concatenate([project(x), np.full((4, 10, 1), 0.8)], axis=-1)
        per_cam = [subject[k][None] for k in range(4)]
        bystander = subject[1].copy()
        bystander[:, :2] += 200.0
        bystander[:, 2] = 0.95
        per_cam[1] = np.stack([bystander, subject[1]]) if f == 0 else bystander[None]
        people.append(tuple(per_cam))
    cand = KeypointCandidates(tuple(c.name for c in CAMS), FIT_JOINTS, np.arange(2), tuple(people))
    r = fit_trial(LEGS, CAMS, cand, L, PLAIN)
    assert not r.failed
    np.testing.assert_allclose(r.observations.xy[0, 1], project(X[0])[1])
    assert np.all(r.observations.confidence[1, 1] == 0)  # frame 1: camera 1 sees only the bystander
    np.testing.assert_allclose(r.x, X, atol=1e-6)


def test_first_frame_cameras_agree_on_the_person_seen_consistently():
    """Before any fit, with a bystander more confident in every view but not one 3D person (shifted
    150 px in each image), every camera takes the subject: the views agree on it; a second real
    person, more confident and consistent across the views, is the one taken."""
    from gaitfit.fit.keypoint_subject import choose_subject

    x = true_pose()
    subject = np.concatenate([project(x), np.full((4, 10, 1), 0.7)], axis=-1)
    shifted = subject.copy()
    shifted[..., 0] += 150.0
    shifted[..., 2] = 1.0
    people = [np.stack([shifted[k], subject[k]]) for k in range(4)]
    xy, conf = choose_subject(people, None, CAMS, FIT_JOINTS, 0.3)
    np.testing.assert_array_equal(xy, subject[..., :2])
    other = x.copy()
    other[LEGS.dof_index("pelvis_ty")] += 1.5  # someone else beside the walkway
    person = np.concatenate([project(other), np.full((4, 10, 1), 0.9)], axis=-1)
    people = [np.stack([subject[k], person[k]]) for k in range(4)]
    xy, _ = choose_subject(people, None, CAMS, FIT_JOINTS, 0.3)
    np.testing.assert_array_equal(xy, person[..., :2])


def test_median_of_the_subject_choice_is_numpys():
    from gaitfit.fit.keypoint_subject import _median

    rng = np.random.default_rng(8)
    for n in range(9):
        for _ in range(200):
            d = rng.normal(0, 100.0, n)
            d[rng.uniform(size=n) < 0.2] = np.nan
            if np.isnan(d).all():
                assert np.isnan(_median(d))
            else:
                assert _median(d) == np.nanmedian(d)
