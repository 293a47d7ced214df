import numpy as np
import pytest

from gaitfit.body import (
    bone_jacobians,
    bone_transforms,
    clamp_to_limits,
    landmark_jacobian,
    landmark_positions,
    lengths_from_height,
    limit_violations,
    load_model,
    point_jacobian,
)
from gaitfit.estimation.numdiff import check_jacobian

LEGS = load_model("legs")
FULL = load_model("full_body")


def random_state(model, rng):
    x = rng.uniform(np.maximum(model.lower, -1.0), np.minimum(model.upper, 1.0))
    x[model.dof_index("pelvis_tz")] = rng.uniform(0.8, 1.0)
    return x


@pytest.mark.parametrize("model", [LEGS, FULL], ids=["legs", "full_body"])
def test_landmark_jacobian_matches_central_differences(model):
    rng = np.random.default_rng(7)
    L = lengths_from_height(model, 1.8)
    for _ in range(5):
        x = random_state(model, rng)
        lj = landmark_jacobian(model, x, L)
        assert check_jacobian(lambda v: landmark_positions(model, v, L), lj.dw_dx, x) < 1e-6
        assert check_jacobian(lambda v, x=x: landmark_positions(model, x, v), lj.dw_dlengths, L) < 1e-6


def test_point_jacobian_on_any_bone_matches_central_differences():
    rng = np.random.default_rng(3)
    L = lengths_from_height(LEGS, 1.7)
    x = random_state(LEGS, rng)
    local = rng.normal(size=(4, 3)) * 0.1
    for bone in ("pelvis", "thigh_l", "foot_r"):
        w, dw_dx = point_jacobian(LEGS, x, L, bone, local)
        f = lambda v, b=bone: point_jacobian(LEGS, v, L, b, local)[0]  # noqa: E731
        assert check_jacobian(f, dw_dx, x) < 1e-6
        T = bone_transforms(LEGS, x, L)[bone]
        np.testing.assert_allclose(w, local @ T[:3, :3].T + T[:3, 3])


@pytest.mark.parametrize("model", [LEGS, FULL], ids=["legs", "full_body"])
def test_bone_jacobians_of_every_bone_match_central_differences_and_batch(model):
    rng = np.random.default_rng(11)
    L = lengths_from_height(model, 1.75)
    X = np.stack([random_state(model, rng) for _ in range(3)])
    tree = bone_jacobians(model, X, L, with_lengths=True)
    assert set(tree) == {b.name for b in model.bones}
    n_dof = len(model.dofs)
    for f in range(3):
        one = bone_jacobians(model, X[f], L, with_lengths=True)
        for bone in ("pelvis", "shank_l", "foot_r"):
            T, dT = tree[bone]
            np.testing.assert_allclose(T[f], bone_transforms(model, X[f], L)[bone], atol=1e-12)
            np.testing.assert_allclose(one[bone][1], dT[f], atol=1e-12)  # batched = one by one
            flat = np.moveaxis(dT[f], 0, -1).reshape(16, -1)  # (16, n_dof + n_len)
            by_x = lambda v, b=bone: bone_transforms(model, v, L)[b].ravel()  # noqa: E731
            assert check_jacobian(by_x, flat[:, :n_dof], X[f]) < 1e-6
            assert check_jacobian(
                lambda v, b=bone, f=f: bone_transforms(model, X[f], v)[b].ravel(), flat[:, n_dof:], L
            ) < 1e-6
    # only the bones asked for, and their ancestors
    assert set(bone_jacobians(model, X, L, bones=("shank_l",))) == {"pelvis", "thigh_l", "shank_l"}


def test_chain_follows_source_equations():
    """(3.29)-(3.38): hips at ±L_h, knee at -L_o, ankle at -L_u below in the zero pose."""
    L = lengths_from_height(LEGS, 1.83)
    x = np.zeros(12)
    x[LEGS.dof_index("pelvis_tx")], x[LEGS.dof_index("pelvis_tz")] = 1.0, 0.9
    p = dict(zip(LEGS.landmark_names, landmark_positions(LEGS, x, L), strict=True))
    Lh, Lo, Lu = (L[LEGS.length_index(n)] for n in ("hip_half_width", "thigh", "shank"))
    assert Lh == pytest.approx(0.1, abs=1e-3)  # the source's 100 mm at 1830 mm
    np.testing.assert_allclose(p["hip_l"], [1.0, Lh, 0.9])
    np.testing.assert_allclose(p["knee_r"], [1.0, -Lh, 0.9 - Lo])
    np.testing.assert_allclose(p["ankle_l"], [1.0, Lh, 0.9 - Lo - Lu])
    assert p["toe_l"][0] > p["ankle_l"][0] > p["heel_l"][0]


def test_clinical_sign_conventions():
    L = lengths_from_height(LEGS, 1.8)
    base = np.zeros(12)
    base[LEGS.dof_index("pelvis_tz")] = 0.9

    def moved(dof, value, joint):
        x = base.copy()
        x[LEGS.dof_index(dof)] = value
        i = LEGS.landmark_names.index(joint)
        return landmark_positions(LEGS, x, L)[i] - landmark_positions(LEGS, base, L)[i]

    assert moved("hip_flex_l", 0.3, "knee_l")[0] > 0  # thigh forward
    assert moved("hip_flex_r", 0.3, "knee_r")[0] > 0
    assert moved("hip_add_l", 0.2, "knee_l")[1] < 0  # left knee towards midline (-y)
    assert moved("hip_add_r", 0.2, "knee_r")[1] > 0  # right knee towards midline (+y)
    assert moved("knee_flex_l", 0.5, "ankle_l")[0] < 0  # shank backwards
    assert moved("ankle_flex_r", 0.3, "toe_r")[2] > 0  # dorsiflexion lifts the toes
    x = base.copy()
    x[LEGS.dof_index("pelvis_rz")] = np.pi / 2  # heading +y: the left hip moves to -x
    assert landmark_positions(LEGS, x, L, ["hip_l"])[0, 0] < -0.05


def test_batched_frames_equal_single_frames():
    rng = np.random.default_rng(5)
    L = lengths_from_height(LEGS, 1.75)
    X = np.stack([random_state(LEGS, rng) for _ in range(4)])
    batch = landmark_jacobian(LEGS, X, L)
    for f in range(4):
        one = landmark_jacobian(LEGS, X[f], L)
        np.testing.assert_allclose(batch.w[f], one.w)
        np.testing.assert_allclose(batch.dw_dx[f], one.dw_dx)


def test_joint_limits_are_checked_and_clamped():
    x = LEGS.default_state()
    x[LEGS.dof_index("knee_flex_l")] = np.radians(170)
    bad = limit_violations(LEGS, x)
    assert [v.dof for v in bad] == ["knee_flex_l"]
    assert "knee_flex_l = 170°" in str(bad[0])
    assert not limit_violations(LEGS, clamp_to_limits(LEGS, x))
    frames = np.stack([LEGS.default_state(), x])
    assert limit_violations(LEGS, frames)[0].frame == 1


def test_bad_state_shape():
    with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., 12\)"):
        landmark_positions(LEGS, np.zeros(11), lengths_from_height(LEGS, 1.8))


def test_a_length_used_twice_in_one_chain_sums_both_derivatives():
    """(E.2) with the product rule: a length in two operations of one chain, and in a landmark."""
    from gaitfit.body import parse_model

    text = """
[model]
name = "arm"
[dofs]
a = { kind = "rotation" }
b = { kind = "rotation" }
[lengths]
seg = { fraction = 0.2 }
[[bones]]
name = "upper"
ops = [{ op = "rz", dof = "a" }, { op = "tx", length = "seg" }]
[[bones]]
name = "lower"
parent = "upper"
ops = [{ op = "ry", dof = "b" }, { op = "tx", length = "seg", sign = -0.5 }, { op = "tz", length = "seg" }]
[landmarks]
tip = { bone = "lower", at = ["2*seg", 0.0, 0.1] }
"""
    m = parse_model(text, "arm.toml")
    x = np.array([0.4, -0.7])
    L = np.array([0.35])
    lj = landmark_jacobian(m, x, L)
    assert check_jacobian(lambda v: landmark_positions(m, x, v), lj.dw_dlengths, L) < 1e-6
    assert check_jacobian(lambda v: landmark_positions(m, v, L), lj.dw_dx, x) < 1e-6
