import numpy as np
import pytest

from gaitfit.body import bone_transforms, lengths_from_height, load_model
from gaitfit.geometry import invert_rigid
from gaitfit.shape import SkinnedMesh

MODEL = load_model("legs")
L = lengths_from_height(MODEL, 1.75)
BONES = tuple(b.name for b in MODEL.bones)


def box(centre, size):
    c = np.asarray(centre)
    s = np.asarray(size) / 2
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * s + c
    f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]  # fmt: skip
    return v, np.array(f)


def knee_mesh():
    xg = MODEL.default_state()
    T = bone_transforms(MODEL, xg, L)
    knee = T["shank_l"][:3, 3]
    thigh_v, f1 = box(knee + [0, 0, 0.2], [0.1, 0.1, 0.2])
    shank_v, f2 = box(knee - [0, 0, 0.2], [0.1, 0.1, 0.2])
    v = np.concatenate([thigh_v, shank_v, [knee]])
    f = np.concatenate([f1, f2 + 8])
    ti, si = BONES.index("thigh_l"), BONES.index("shank_l")
    idx = np.array([[ti, ti]] * 8 + [[si, si]] * 8 + [[ti, si]])
    w = np.array([[1.0, 0.0]] * 16 + [[0.5, 0.5]])
    return SkinnedMesh(v, f, np.full((17, 3), 0.5), idx, w, BONES, xg, L), xg


def test_rest_pose_and_rigid_vertices():
    mesh, xg = knee_mesh()
    np.testing.assert_allclose(mesh.pose(MODEL, xg), mesh.vertices, atol=1e-14)
    x = xg.copy()
    x[MODEL.dof_index("knee_flex_l")] = 1.0
    x[MODEL.dof_index("pelvis_tx")] = 0.4
    w = mesh.pose(MODEL, x)
    T, Tg = bone_transforms(MODEL, x, L), bone_transforms(MODEL, xg, L)
    for bone, sl in (("thigh_l", slice(0, 8)), ("shank_l", slice(8, 16))):
        M = T[bone] @ invert_rigid(Tg[bone])
        np.testing.assert_allclose(w[sl], mesh.vertices[sl] @ M[:3, :3].T + M[:3, 3], atol=1e-12)
    # the blended vertex lies between the two rigid results (4.31)
    Mt = T["thigh_l"] @ invert_rigid(Tg["thigh_l"])
    Ms = T["shank_l"] @ invert_rigid(Tg["shank_l"])
    p = np.append(mesh.vertices[16], 1.0)
    np.testing.assert_allclose(w[16], 0.5 * (Mt @ p)[:3] + 0.5 * (Ms @ p)[:3], atol=1e-12)


def test_pose_is_vectorised_over_frames():
    mesh, xg = knee_mesh()
    X = np.repeat(xg[None, None], 3, axis=1)
    X[0, :, MODEL.dof_index("knee_flex_l")] = [0.0, 0.5, 1.0]
    w = mesh.pose(MODEL, X)
    assert w.shape == (1, 3, 17, 3)
    np.testing.assert_allclose(w[0, 2], mesh.pose(MODEL, X[0, 2]))
    n = mesh.vertex_normals(w)
    assert n.shape == w.shape
    np.testing.assert_allclose(n[0, 1], mesh.vertex_normals(w[0, 1]))


def test_topology_of_boxes():
    mesh, _ = knee_mesh()
    assert mesh.is_watertight() and mesh.is_consistently_oriented()
    assert mesh.signed_volume() == pytest.approx(2 * 0.1 * 0.1 * 0.2)
    A = mesh.face_adjacency()
    assert A.shape == (24, 24) and (A != A.T).nnz == 0
    assert np.all(np.asarray(A.sum(axis=1)).ravel() == 3)  # each triangle of a closed mesh has 3 neighbours
    assert A[0, 1] and not A[0, 12]  # different boxes are not adjacent
    # outward vertex normals of a box corner point away from its centre
    n = mesh.vertex_normals()
    assert np.all(np.einsum("ij,ij->i", n[:8], mesh.vertices[:8] - mesh.vertices[:8].mean(0)) > 0)


def test_flipped_face_is_detected():
    mesh, xg = knee_mesh()
    f = mesh.faces.copy()
    f[0] = f[0, ::-1]
    bad = SkinnedMesh(mesh.vertices, f, mesh.colours, mesh.bone_index, mesh.bone_weights, BONES, xg, L)
    assert bad.is_watertight() and not bad.is_consistently_oriented()
    open_mesh = SkinnedMesh(
        mesh.vertices, mesh.faces[1:], mesh.colours, mesh.bone_index, mesh.bone_weights, BONES, xg, L
    )
    assert not open_mesh.is_watertight()


def test_validation():
    mesh, xg = knee_mesh()
    w = mesh.bone_weights.copy()
    w[0] = [0.7, 0.7]
    with pytest.raises(ValueError, match="sum to 1"):
        SkinnedMesh(mesh.vertices, mesh.faces, mesh.colours, mesh.bone_index, w, BONES, xg, L)
    with pytest.raises(ValueError, match="colours"):
        SkinnedMesh(
            mesh.vertices, mesh.faces, mesh.colours + 1, mesh.bone_index, mesh.bone_weights, BONES, xg, L
        )
    with pytest.raises(ValueError, match="bones"):
        mesh.pose(load_model("full_body"), load_model("full_body").default_state())
    assert not mesh.vertices.flags.writeable
