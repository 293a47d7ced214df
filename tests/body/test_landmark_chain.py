"""The compiled kinematic chain (LandmarkChain) against landmark_jacobian and central differences."""

import numpy as np
import pytest

from gaitfit.body import (
    bone_jacobians,
    bone_transforms,
    landmark_jacobian,
    landmark_positions,
    lengths_from_height,
    load_model,
    parse_model,
)
from gaitfit.body.kinematics import landmark_chain
from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.io.results import JOINT_NAMES

#: A length in two operations of one chain and in a landmark's coordinates, a constant scaling
#: (the chain's frames are not rigid) and a bone without operations.
TWISTED = """
[model]
name = "twisted"
[dofs]
tx = { kind = "translation" }
a = { kind = "rotation", limits = [-90, 90] }
b = { kind = "rotation", limits = [-90, 90] }
[lengths]
seg = { fraction = 0.25 }
foot = { fraction = 0.1 }
[[bones]]
name = "root"
ops = [
  { op = "tx", dof = "tx" }, { op = "rz", dof = "a" },
  { op = "sx", value = 1.3 }, { op = "ty", length = "seg" },
]
[[bones]]
name = "child"
parent = "root"
ops = [
  { op = "tz", length = "seg", sign = -1.0 }, { op = "ry", dof = "b", sign = -1.0 },
  { op = "rx", value = 0.2 },
]
[[bones]]
name = "marker"
parent = "child"
ops = []
[landmarks]
base = { bone = "root", at = [0.1, 0.0, 0.0] }
tip = { bone = "child", at = ["0.5*foot", 0.0, "-seg"] }
mark = { bone = "marker", at = [0.0, 0.05, 0.0] }
"""


def models():
    return [load_model("legs"), load_model("legs_obliquity"), load_model("full_body"), parse_model(TWISTED)]


@pytest.mark.parametrize("model", models(), ids=lambda m: m.name)
@pytest.mark.parametrize("batch", [(), (4,), (2, 3)])
def test_equals_landmark_jacobian(model, batch):
    rng = np.random.default_rng(1)
    L = lengths_from_height(model, 1.75)
    x = np.clip(
        model.default_state() + rng.normal(0, 0.4, batch + (len(model.dofs),)), model.lower, model.upper
    )
    for names in (None, tuple(model.landmark_names[::-2])):
        ref = landmark_jacobian(model, x, L, names)
        got = landmark_chain(model, names).jacobian(x, L)
        assert got.names == ref.names
        np.testing.assert_allclose(got.w, ref.w, rtol=0, atol=1e-15)  # the same products, own sums
        np.testing.assert_allclose(got.dw_dx, ref.dw_dx, rtol=0, atol=1e-13)
        np.testing.assert_allclose(got.dw_dlengths, ref.dw_dlengths, rtol=0, atol=1e-13)


@pytest.mark.parametrize("model", [load_model("legs"), parse_model(TWISTED)], ids=lambda m: m.name)
def test_matches_central_differences(model):
    rng = np.random.default_rng(2)
    L = lengths_from_height(model, 1.8)
    names = JOINT_NAMES if model.name == "legs" else None
    chain = landmark_chain(model, names)
    for _ in range(3):
        x = np.clip(model.default_state() + rng.normal(0, 0.5, len(model.dofs)), model.lower, model.upper)
        lj = chain.jacobian(x, L)
        assert check_jacobian(lambda v: landmark_positions(model, v, L, names), lj.dw_dx, x) < 1e-6
        assert check_jacobian(lambda v, x=x: landmark_positions(model, x, v, names), lj.dw_dlengths, L) < 1e-6


def test_compiled_once_per_model_and_names():
    legs = load_model("legs")
    assert landmark_chain(legs, JOINT_NAMES) is landmark_chain(legs, list(JOINT_NAMES))
    assert landmark_chain(legs) is not landmark_chain(legs, JOINT_NAMES)
    assert landmark_chain(load_model("legs"), JOINT_NAMES) is not landmark_chain(legs, JOINT_NAMES)
    with pytest.raises(ValueError, match="x must have shape"):
        landmark_chain(legs).jacobian(np.zeros(3), lengths_from_height(legs, 1.7))


#: TWISTED with a length that also scales a bone: a direction's derivative along a length.
SCALED = TWISTED.replace(
    '{ op = "rx", value = 0.2 },', '{ op = "rx", value = 0.2 }, { op = "sy", length = "foot" },'
).replace('name = "twisted"', 'name = "scaled"')


def _directions(model, rng):  # noqa: ANN001, ANN202
    return [(b.name, rng.normal(size=3)) for b in model.bones[::2]] + [
        (model.bones[-1].name, [0.0, 0.0, 1.0])
    ]


@pytest.mark.parametrize("model", [*models(), parse_model(SCALED)], ids=lambda m: m.name)
@pytest.mark.parametrize("batch", [(), (3,)])
def test_bone_fixed_directions_are_the_rotation_part_of_bone_jacobians(model, batch):
    rng = np.random.default_rng(4)
    L = lengths_from_height(model, 1.7)
    x = np.clip(
        model.default_state() + rng.normal(0, 0.4, batch + (len(model.dofs),)), model.lower, model.upper
    )
    names = tuple(model.landmark_names[::-2])
    dirs = _directions(model, rng)
    lm, dj = landmark_chain(model, names, dirs).jacobians(x, L)
    ref = landmark_jacobian(model, x, L, names)
    np.testing.assert_allclose(lm.w, ref.w, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(
        lm.w, landmark_chain(model, names).jacobian(x, L).w
    )  # as without directions
    np.testing.assert_array_equal(lm.dw_dx, landmark_chain(model, names).jacobian(x, L).dw_dx)
    np.testing.assert_array_equal(lm.dw_dlengths, landmark_chain(model, names).jacobian(x, L).dw_dlengths)
    assert dj.bones == tuple(b for b, _ in dirs)
    n_dof = len(model.dofs)
    tree = bone_jacobians(model, x, L, with_lengths=True)
    for v, (bone, vec) in enumerate(dirs):
        T, dT = tree[bone]
        s = np.einsum("...ij,j->...i", T[..., :3, :3], vec)
        ds = np.einsum("...kij,j->...ik", dT[..., :3, :3], vec)  # (..., 3, n_dof + n_lengths)
        np.testing.assert_allclose(dj.s[..., v, :], s, rtol=0, atol=1e-14)
        np.testing.assert_allclose(dj.ds_dx[..., v, :, :], ds[..., :n_dof], rtol=0, atol=1e-14)
        np.testing.assert_allclose(dj.ds_dlengths[..., v, :, :], ds[..., n_dof:], rtol=0, atol=1e-14)


@pytest.mark.parametrize("model", [load_model("legs_cones"), parse_model(SCALED)], ids=lambda m: m.name)
def test_directions_match_central_differences(model):
    rng = np.random.default_rng(5)
    L = lengths_from_height(model, 1.8)
    dirs = _directions(model, rng)
    chain = landmark_chain(model, model.landmark_names[:2], dirs)

    def world(x, lengths):  # noqa: ANN001, ANN202
        T = bone_transforms(model, x, lengths)
        return np.stack([T[bone][:3, :3] @ np.asarray(vec) for bone, vec in dirs])

    for _ in range(3):
        x = np.clip(model.default_state() + rng.normal(0, 0.5, len(model.dofs)), model.lower, model.upper)
        _, dj = chain.jacobians(x, L)
        assert check_jacobian(lambda v, L=L: world(v, L), dj.ds_dx, x) < 1e-6
        assert check_jacobian(lambda v, x=x: world(x, v), dj.ds_dlengths, L) < 1e-6
    if model.name == "scaled":
        assert np.abs(dj.ds_dlengths).max() > 0.1  # the scaling length turns up


def test_chains_with_other_directions_are_other_chains():
    legs = load_model("legs")
    a = landmark_chain(legs, JOINT_NAMES, [("foot_l", [0, 0, 1])])
    assert a is landmark_chain(legs, JOINT_NAMES, [("foot_l", np.array([0.0, 0.0, 1.0]))])
    assert a is not landmark_chain(legs, JOINT_NAMES, [("foot_l", [0, 1, 0])])
    assert a is not landmark_chain(legs, JOINT_NAMES)
    assert landmark_chain(legs, JOINT_NAMES).jacobians(legs.default_state(), lengths_from_height(legs, 1.7))[
        1
    ].s.shape == (0, 3)
