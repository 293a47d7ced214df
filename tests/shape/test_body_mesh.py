import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.shape import Clothing, body_mesh, rest_state

MODEL = load_model("full_body")
H = 1.75
L = lengths_from_height(MODEL, H)
MESH = body_mesh(MODEL, L, H)


def region(mesh, name):
    return mesh.vertex_region == mesh.regions.index(name)


def test_closed_oriented_and_within_budget():
    assert MESH.is_watertight() and MESH.is_consistently_oriented()
    assert 4000 <= MESH.n_faces <= 12000
    assert MESH.signed_volume() > 0.05  # m³, roughly a person (parts overlap a little)
    small = body_mesh(MODEL, L, H, detail=0.5)
    assert small.n_faces < 0.5 * MESH.n_faces and small.is_watertight()
    assert MESH.colours.dtype == np.float32 and MESH.faces.dtype == np.int32


def test_soles_on_the_floor_in_the_rest_pose():
    z = MESH.vertices[:, 2]
    assert z.min() == pytest.approx(0.0, abs=1e-9)
    soles = region(MESH, "sole")
    assert np.sum(z[soles] < 0.003) > 20  # a flat sole, not a point
    assert z.max() == pytest.approx(H, abs=0.03)
    feet = landmark_positions(MODEL, MESH.rest_state, L, ("heel_l", "toe_l", "heel_r", "toe_r"))
    np.testing.assert_allclose(feet[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(MESH.pose(MODEL, MESH.rest_state), MESH.vertices, atol=1e-12)
    np.testing.assert_allclose(rest_state(MODEL, L), MESH.rest_state)


def test_knee_flexion_bends_the_shank_only():
    x = MESH.rest_state.copy()
    x[MODEL.dof_index("knee_flex_l")] = np.radians(60)
    w = MESH.pose(MODEL, x)
    moved = np.linalg.norm(w - MESH.vertices, axis=1)
    bones = np.array(MESH.bone_names)
    b0, b1 = bones[MESH.bone_index[:, 0]], bones[MESH.bone_index[:, 1]]
    rigid = MESH.bone_weights[:, 1] == 0
    thigh = rigid & (b0 == "thigh_l")
    shank = rigid & (b0 == "shank_l")
    assert thigh.sum() > 100 and shank.sum() > 100
    assert moved[thigh].max() < 1e-12
    assert np.median(moved[shank]) > 0.05
    right = rigid & np.isin(b0, ["thigh_r", "shank_r", "foot_r"])
    assert moved[right].max() < 1e-12
    knee_zone = (b0 == "thigh_l") & (b1 == "shank_l") & ~rigid
    assert knee_zone.sum() > 20  # the knee is blended (4.31)


def test_calf_bulges_backwards():
    shank = MESH.bone_index[:, 0] == MESH.bone_names.index("shank_l")
    knee = landmark_positions(MODEL, MESH.rest_state, L, ("knee_l",))[0]
    v = MESH.vertices[shank]
    upper = (v[:, 2] < knee[2] - 0.25 * L[MODEL.length_index("shank")]) & (
        v[:, 2] > knee[2] - 0.4 * L[MODEL.length_index("shank")]
    )
    dx = v[upper, 0] - knee[0]
    assert -dx.min() > 1.3 * dx.max()  # posterior bulge larger than the anterior extent


def test_sizes_scale_with_height():
    small = body_mesh(MODEL, lengths_from_height(MODEL, 1.5), 1.5)
    ext_small = np.ptp(small.vertices, axis=0)
    ext = np.ptp(MESH.vertices, axis=0)
    np.testing.assert_allclose(ext_small / ext, 1.5 / H, rtol=1e-6)


def test_left_and_right_legs_look_the_same():
    bones = np.array(MESH.bone_names)[MESH.bone_index[:, 0]]
    for a, b in (("thigh_l", "thigh_r"), ("shank_l", "shank_r"), ("foot_l", "foot_r")):
        ca, cb = MESH.colours[bones == a], MESH.colours[bones == b]
        assert ca.shape == cb.shape
        np.testing.assert_allclose(np.sort(ca, axis=0), np.sort(cb, axis=0), atol=1e-6)
    # texture: not flat
    skin = region(MESH, "skin")
    assert np.std(MESH.colours[skin, 0]) > 0.01
    for name in ("skin", "shirt", "shorts", "shoe", "sole", "hair"):
        assert region(MESH, name).sum() > 10


def test_seed_and_clothing():
    a = body_mesh(MODEL, L, H, seed=1, clothing=Clothing(stripes=False, noise=0.0))
    shirt = region(a, "shirt")
    np.testing.assert_allclose(
        a.colours[shirt], np.broadcast_to(np.float32(Clothing().shirt), (shirt.sum(), 3))
    )
    assert not np.array_equal(body_mesh(MODEL, L, H, seed=2).colours, MESH.colours)
    with pytest.raises(ValueError, match="full_body"):
        body_mesh(load_model("legs"), lengths_from_height(load_model("legs"), H), H)
    with pytest.raises(ValueError, match="Clothing.shirt"):
        Clothing(shirt=(2.0, 0.0, 0.0))
