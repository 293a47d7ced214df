import numpy as np
import pytest

from gaitfit.body import point_skeleton as ps
from gaitfit.errors import InputError
from gaitfit.estimation import check_jacobian

H = 1.75


def rot_y(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def walking_pose(height=H):
    """A consistent pose: left leg forward, right leg back, knee bent, arms swinging."""
    p = ps.points_of(ps.neutral_pose(height)).copy()
    idx = {n: i for i, n in enumerate(ps.POINTS)}

    def swing(chain, angle):
        pivot = p[idx[chain[0]]].copy()
        R = rot_y(angle)
        for name in chain[1:]:
            p[idx[name]] = pivot + R @ (p[idx[name]] - pivot)

    swing(["hip_l", "knee_l", "ankle_l"], -0.4)  # forward (−ry swings −z towards +x)
    swing(["knee_l", "ankle_l"], 0.5)  # knee flexion: shank backwards
    swing(["hip_r", "knee_r", "ankle_r"], 0.3)
    swing(["shoulder_l", "elbow_l", "hand_l"], 0.3)
    swing(["shoulder_r", "elbow_r", "hand_r"], -0.3)
    return (p + [0.5, 0.2, 0.0]).reshape(-1)


def test_layout_and_lengths():
    assert len(ps.POINTS) == 13 and len(ps.SEGMENTS) == 18 and len(ps.STATE_NAMES) == 39
    s0 = dict(zip(ps.SEGMENTS, ps.segment_lengths(H), strict=True))
    assert s0[("shoulder_l", "elbow_l")] == pytest.approx(0.186 * H)
    assert s0[("elbow_l", "hand_l")] == pytest.approx(0.146 * H)
    assert s0[("hip_l", "knee_l")] == pytest.approx(0.245 * H)
    assert s0[("knee_l", "ankle_l")] == pytest.approx(0.246 * H)
    assert s0[("shoulder_l", "shoulder_r")] == pytest.approx(0.259 * H)
    assert s0[("hip_l", "hip_r")] == pytest.approx(0.109 * H)
    assert np.allclose(ps.segment_lengths(1.2 * H), 1.2 * ps.segment_lengths(H))
    x = ps.neutral_pose(H)
    assert ps.points_of(x)[0, 2] == pytest.approx(H)


def test_rows_jacobians_against_central_differences():
    x0 = walking_pose() + np.random.default_rng(0).normal(0, 0.01, 39)
    targets = {"head": np.array([0.6, 0.2, 1.7]), "ankle_r": np.array([0.3, 0.1, 0.05])}
    kinds = [b.kind for b in ps.rows(x0, targets)]
    assert kinds == ["distance", "friction", "point3d", "equal_height", "equal_height", "upright"]
    for k in range(len(kinds)):
        if kinds[k] == "friction":
            continue  # its right-hand side is zero by construction (relative to the current x)

        def model(x, k=k):
            b = ps.rows(x, targets)[k]
            return -b.r

        def jac(x, k=k):
            b = ps.rows(x, targets)[k]
            J = np.zeros((b.n_rows, 39))
            J[:, b.cols] = b.J
            return J

        assert check_jacobian(model, jac, x0) < 1e-6, kinds[k]


def test_fit_recovers_pose_and_keeps_distances():
    truth = walking_pose()
    rng = np.random.default_rng(1)
    p_true = ps.points_of(truth)
    targets = {n: p_true[i] + rng.normal(0, 0.005, 3) for i, n in enumerate(ps.POINTS)}
    res = ps.fit(targets, ps.neutral_pose(H), height_m=H, upright=False)
    assert res.success, res.message
    assert np.abs(ps.current_lengths(res.x) - ps.segment_lengths(H)).max() < 2e-3
    assert np.abs(ps.points_of(res.x) - p_true).max() < 0.02
    assert res.names == ps.STATE_NAMES and np.all(np.isfinite(res.sd))


def test_fit_to_a_larger_subject_keeps_the_proportions():
    # targets of a 10 % taller person: the distance rows (σ = 1 mm) win over the targets (1 cm)
    big = walking_pose(1.1 * H)
    targets = {n: ps.points_of(big)[i] for i, n in enumerate(ps.POINTS)}
    res = ps.fit(targets, ps.neutral_pose(H), height_m=H, upright=False)
    assert res.success
    err_lengths = np.abs(ps.current_lengths(res.x) - ps.segment_lengths(H))
    assert err_lengths.max() < 0.01 < np.abs(ps.segment_lengths(1.1 * H) - ps.segment_lengths(H)).max()


def trunk_lean(x):
    p = ps.points_of(x)
    shoulders = p[[1, 2]].mean(axis=0)
    hips = p[[7, 8]].mean(axis=0)
    return shoulders[:2] - hips[:2], p[1, 2] - p[2, 2]


def test_upright_conditions_keep_the_trunk_upright():
    x0 = ps.neutral_pose(H)
    p = ps.points_of(x0)
    # pull the head forward and to one side, keep the feet: the trunk wants to lean (fig. 3.4)
    targets = {"head": p[0] + [0.3, 0.15, -0.05], "ankle_l": p[11], "ankle_r": p[12]}
    free = ps.fit(targets, x0, upright=False)
    upright = ps.fit(targets, x0, upright=True)
    assert free.success and upright.success
    lean_free, tilt_free = trunk_lean(free.x)
    lean_up, tilt_up = trunk_lean(upright.x)
    assert np.linalg.norm(lean_free) > 0.1
    assert np.linalg.norm(lean_up) < 0.005 and abs(tilt_up) < 0.005
    head = ps.POINTS.index("head")
    assert np.linalg.norm(ps.points_of(free.x)[head] - targets["head"]) < 1e-3


def test_model_can_lie_down_without_constraints():
    # fig. 3.4: fully movable — the body rotated by 90° about y (lying) is reached exactly;
    # with the upright conditions it is not
    x0 = ps.neutral_pose(H)
    p = ps.points_of(x0) @ rot_y(np.pi / 2).T
    targets = {n: p[i] for i, n in enumerate(ps.POINTS)}
    free = ps.fit(targets, x0, upright=False)
    assert free.success
    q = ps.points_of(free.x)
    assert abs(q[0, 2] - q[11, 2]) < 0.05  # head and ankle at about the same height
    assert np.abs(q - p).max() < 1e-6
    upright = ps.fit(targets, x0, upright=True)
    assert np.abs(ps.points_of(upright.x) - p).max() > 0.1
    lean, _ = trunk_lean(upright.x)
    lean_targets, _ = trunk_lean(p.reshape(-1))
    assert np.linalg.norm(lean_targets) > 0.4  # lying: shoulders 0.29 H away from the hips
    assert np.linalg.norm(lean) < 0.05  # soft conditions (σ 1 mm) against 13 targets (σ 1 cm)


def test_few_targets_leave_directions_that_only_friction_holds():
    # with three targets much of the motion is held by the air friction alone (3.12): the
    # iteration creeps and needs many more steps than with all 13 targets, but gets there
    x0 = ps.neutral_pose(H)
    p = ps.points_of(x0) @ rot_y(np.pi / 6).T
    targets = {n: p[i] for i, n in enumerate(ps.POINTS) if n in ("head", "ankle_l", "hand_r")}
    # friction-damped Gauss–Newton as in the source (3.13); see fit() on LM in curved valleys
    short = ps.fit(targets, x0, upright=False, damping=None, max_iterations=50)
    assert short.status == "max_iterations"
    res = ps.fit(targets, x0, upright=False, damping=None, max_iterations=2000)
    full = ps.fit({n: p[i] for i, n in enumerate(ps.POINTS)}, x0, upright=False, damping=None)
    assert res.success and full.success
    assert res.iterations > 20 * full.iterations
    assert np.abs(ps.current_lengths(res.x) - ps.segment_lengths(H)).max() < 1e-6
    for i, n in enumerate(ps.POINTS):
        if n in targets:
            assert np.allclose(ps.points_of(res.x)[i], targets[n], atol=1e-6)


def test_angle_limits_are_not_expressible():
    # a hyperextended knee (bent 30° the wrong way) is reached without resistance: no row can
    # express "knee flexion ≥ 0" in this model (ch. 3.2)
    x0 = ps.neutral_pose(H)
    p = ps.points_of(x0).copy()
    i = {n: k for k, n in enumerate(ps.POINTS)}
    knee = p[i["knee_l"]]
    p[i["ankle_l"]] = knee + rot_y(-np.radians(30)) @ (p[i["ankle_l"]] - knee)  # ankle forward
    targets = {"hip_l": p[i["hip_l"]], "knee_l": knee, "ankle_l": p[i["ankle_l"]]}
    res = ps.fit(targets, x0)
    assert res.success
    q = ps.points_of(res.x)
    shank = q[i["ankle_l"]] - q[i["knee_l"]]
    assert shank[0] > 0.1  # ankle in front of the knee with the thigh vertical: hyperextension
    included = ps.included_angle(res.x, "hip_l", "knee_l", "ankle_l")
    assert np.degrees(included) == pytest.approx(150.0, abs=1.0)


def test_bad_input():
    with pytest.raises(InputError, match="targets"):
        ps.fit({"nose": [0, 0, 0]})
    with pytest.raises(InputError, match="x"):
        ps.rows(np.zeros(38))
    with pytest.raises(InputError, match="lengths"):
        ps.rows(ps.neutral_pose(), lengths=np.ones(17))
    with pytest.raises(InputError, match="height_m"):
        ps.neutral_pose(17.5)
