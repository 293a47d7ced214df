"""Tests of the software renderer (ch. 5.3): silhouette geometry, buffers, occlusion, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_dilation
from scipy.spatial import cKDTree

from gaitfit.camera import Camera
from gaitfit.render import (
    Rendering,
    face_adjacency,
    index_buffer,
    occlusion_edges,
    pixel_points,
    render,
    silhouette_contour,
)
from gaitfit.render.raster import rasterize_kernel

DISTORTION = np.array([-0.3, 0.12, 0.002, -0.001, 0.0])


# ---------------------------------------------------------------------------- mesh helpers
def frame_of(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = axis / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, a)
    u /= np.linalg.norm(u)
    return a, u, np.cross(a, u)  # u × v = a


def tube(p0, p1, r0, r1, n_around=32, n_along=16, caps=False):
    """Truncated cone from p0 (radius r0) to p1 (radius r1), faces counter-clockwise outside."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    a, u, v = frame_of(p1 - p0)
    t = np.linspace(0.0, 1.0, n_along + 1)
    theta = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    centre = p0 + t[:, None] * (p1 - p0)
    radius = r0 + t * (r1 - r0)
    e = np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v
    verts = (centre[:, None, :] + radius[:, None, None] * e[None]).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_along), np.arange(n_around), indexing="ij")
    i, j = i.ravel(), j.ravel()
    jn = (j + 1) % n_around

    def vid(ii, jj):
        return ii * n_around + jj

    faces = np.concatenate(
        [
            np.stack([vid(i, j), vid(i, jn), vid(i + 1, jn)], axis=1),
            np.stack([vid(i, j), vid(i + 1, jn), vid(i + 1, j)], axis=1),
        ]
    )
    if caps:
        n = len(verts)
        verts = np.vstack([verts, p0, p1])
        jj = np.arange(n_around)
        jn = (jj + 1) % n_around
        bottom = np.stack([np.full(n_around, n), vid(0, jn), vid(0, jj)], axis=1)
        top = np.stack([np.full(n_around, n + 1), vid(n_along, jj), vid(n_along, jn)], axis=1)
        faces = np.concatenate([faces, bottom, top])
    return verts, faces


def merge(*meshes):
    verts, faces, offset = [], [], 0
    for v, f in meshes:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(verts), np.vstack(faces)


def side_camera(distortion=None, width=640, height=480, focal=450.0) -> Camera:
    return Camera.looking_at("side", [0.3, -1.6, 1.1], [0.0, 0.0, 1.0], focal, width, height, distortion)


def pixel_grid(shape):
    rows, cols = np.indices(shape)
    return np.stack([cols, rows], axis=-1).astype(float)  # (x, y) of pixel centres


def edge_pixels(index: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour of another index (incl. background) or on the image border."""
    padded = np.pad(index, 1, constant_values=-1)
    centre = padded[1:-1, 1:-1]
    out = np.zeros(index.shape, bool)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        out |= padded[1 + dy : padded.shape[0] - 1 + dy, 1 + dx : padded.shape[1] - 1 + dx] != centre
    return out


def backproject(camera: Camera, xy, depth_m):
    """World points at camera depth ``depth_m`` that project (no distortion) to pixels ``xy``."""
    xy = np.asarray(xy, float)
    lz = np.broadcast_to(np.asarray(depth_m, float), xy.shape[:-1])
    l_cam = np.stack(
        [
            (xy[..., 0] - camera.h[0]) * lz / camera.c,
            (xy[..., 1] - camera.h[1]) * lz / (camera.c * camera.s_y),
            lz,
        ],
        axis=-1,
    )
    T = camera.T_world_cam
    return l_cam @ T[:3, :3].T + T[:3, 3]


# ---------------------------------------------------------------------------- cone outline
CONE_P0 = np.array([-0.45, 0.05, 0.75])
CONE_P1 = np.array([0.45, -0.05, 1.35])
CONE_R0, CONE_R1 = 0.16, 0.07


def cone_generators(camera_position: np.ndarray, s: np.ndarray) -> list[np.ndarray]:
    """Points of the two silhouette generator lines of the cone seen from ``camera_position``.

    The surface P(s, θ) = p0 + s·a + r(s)·e(θ), r(s) = r0 − k·s, has the normal e(θ) + k·a along
    the generator θ; the tangent plane there passes through the camera centre C when
    e(θ)·D + k·(a·D) = r0 with D = C − p0, i.e. R·cos(θ − φ) = r0 − k·(a·D).
    """
    length = np.linalg.norm(CONE_P1 - CONE_P0)
    a, u, v = frame_of(CONE_P1 - CONE_P0)
    k = (CONE_R0 - CONE_R1) / length
    D = camera_position - CONE_P0
    R = np.hypot(D @ u, D @ v)
    phi = np.arctan2(D @ v, D @ u)
    delta = np.arccos((CONE_R0 - k * (D @ a)) / R)
    out = []
    for theta in (phi + delta, phi - delta):
        e = np.cos(theta) * u + np.sin(theta) * v
        ss = s * length
        out.append(CONE_P0 + ss[:, None] * a + (CONE_R0 - k * ss)[:, None] * e)
    return out


@pytest.mark.parametrize("distortion", [None, DISTORTION], ids=["pinhole", "distorted"])
def test_cone_silhouette_matches_analytic_generators(distortion):
    cam = side_camera(distortion)
    verts, faces = tube(CONE_P0, CONE_P1, CONE_R0, CONE_R1, n_around=128, n_along=48)
    r = render(cam, verts, faces)
    contour = np.argwhere(silhouette_contour(r))[:, ::-1].astype(float)  # (x, y)
    assert len(contour) > 500
    tree = cKDTree(contour)
    s = np.linspace(0.0, 1.0, 4001)
    middle = (s > 0.12) & (s < 0.88)
    gens = [cam.project(g) for g in cone_generators(cam.position, s)]
    # Every analytic outline point has a contour pixel within 1 px ...
    for g in gens:
        dist, _ = tree.query(g[middle])
        assert dist.max() < 1.0
    # ... and every contour pixel whose nearest outline point is away from the rims is within 1 px.
    samples = np.vstack(gens)
    s_of = np.concatenate([s, s])
    dist, nearest = cKDTree(samples).query(contour)
    away = (s_of[nearest] > 0.12) & (s_of[nearest] < 0.88)
    assert away.sum() > 300
    assert dist[away].max() < 1.0
    if distortion is not None:
        # The test is sensitive to the lens model: the pinhole outline is off by pixels.
        pin = cam.replace(distortion=None)
        g0 = [pin.project(g) for g in cone_generators(cam.position, s)]
        assert max(tree.query(g[middle])[0].max() for g in g0) > 1.5


# ------------------------------------------------------------------- interpolation buffer
@pytest.mark.parametrize("distortion", [None, DISTORTION], ids=["pinhole", "distorted"])
def test_pixel_points_reproject_to_pixel_centres(distortion):
    cam = side_camera(distortion)
    verts, faces = tube(CONE_P0, CONE_P1, CONE_R0, CONE_R1, n_around=64, n_along=24, caps=True)
    r = render(cam, verts, faces)
    w = pixel_points(r, verts, faces)
    fg = r.silhouette
    assert np.all(np.isnan(w[~fg])) and np.all(np.isfinite(w[fg]))
    err = np.linalg.norm(cam.project(w[fg]) - pixel_grid(r.shape)[fg], axis=1)
    interior = ~edge_pixels(r.index)[fg]
    assert interior.sum() > 1000
    assert err[interior].max() < 0.5
    assert np.median(err) < 0.1
    if distortion is None:
        assert err.max() < 1e-3  # exact for a pinhole camera, up to float32 weights
    # the depth buffer is l_z of the same points
    lz = cam.world_to_camera(w[fg])[:, 2]
    np.testing.assert_allclose(r.depth[fg], lz, rtol=1e-5)
    np.testing.assert_allclose(r.bary[fg].sum(axis=1), 1.0, atol=1e-5)
    assert r.bary[fg].min() >= -1e-6


# --------------------------------------------------------------------------- index buffer
def naive_coverage(p: np.ndarray, shape) -> np.ndarray:
    """Brute-force point-in-triangle test of every pixel centre (numpy, no fill rule)."""
    q = pixel_grid(shape)
    e = []
    for k in range(3):
        a, b = p[k], p[(k + 1) % 3]
        e.append((b[0] - a[0]) * (q[..., 1] - a[1]) - (b[1] - a[1]) * (q[..., 0] - a[0]))
    e = np.stack(e)
    assert np.abs(e).min() > 1e-9  # no centre exactly on an edge: the reference is unambiguous
    return np.all(e > 0, axis=0) | np.all(e < 0, axis=0)


@pytest.mark.parametrize("distortion", [None, DISTORTION], ids=["pinhole", "distorted"])
def test_index_buffer_matches_naive_point_in_triangle(distortion):
    rng = np.random.default_rng(7)
    cam = Camera.looking_at("small", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 60.0, 64, 48, distortion)
    for _ in range(20):
        xy = rng.uniform([-8, -8], [72, 56], size=(3, 2))
        tri = backproject(cam, xy, rng.uniform(2.0, 4.0, size=3))
        r = render(cam, tri, [[0, 1, 2]])
        expected = naive_coverage(cam.project(tri), r.shape)
        np.testing.assert_array_equal(r.index > 0, expected)
        assert set(np.unique(r.index)) <= {0, 1}


def test_index_ids_are_valid_faces():
    cam = side_camera(width=160, height=120, focal=112.5)
    verts, faces = tube(CONE_P0, CONE_P1, CONE_R0, CONE_R1, caps=True)
    r = render(cam, verts, faces)
    assert r.index.min() >= 0 and r.index.max() <= len(faces)
    assert np.array_equal(r.silhouette, r.index > 0)
    # every visible face faces the camera (the tube is closed)
    fid = np.unique(r.index[r.index > 0]) - 1
    tri = verts[faces[fid]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("nd,nd->n", n, cam.position - tri.mean(axis=1)) > 0)


@pytest.mark.parametrize("distortion", [None, DISTORTION], ids=["pinhole", "distorted"])
def test_index_buffer_of_a_box_is_that_part_of_the_rendering(distortion):
    cam = side_camera(width=160, height=120, focal=112.5).replace(distortion=distortion)
    verts, faces = tube(CONE_P0, CONE_P1, CONE_R0, CONE_R1, caps=True)
    full = render(cam, verts, faces).index
    assert full.max() > 0
    np.testing.assert_array_equal(index_buffer(cam, verts, faces), full)
    for box in [(0, 0, 160, 120), (37, 21, 101, 95), (150, 0, 160, 7), (60, 40, 60, 50)]:
        x0, y0, x1, y1 = box
        np.testing.assert_array_equal(index_buffer(cam, verts, faces, box), full[y0:y1, x0:x1])


def _covers(a, b, c, x, y):  # noqa: ANN001, ANN202
    """Edge functions of the clockwise triangle abc at pixel (x, y), with the top-left rule."""

    def top_left(p, q):  # noqa: ANN001, ANN202
        return (p[1] == q[1] and q[0] > p[0]) or (q[1] < p[1])

    for p, q in ((b, c), (c, a), (a, b)):
        w = (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
        if w < 0.0 or (w == 0.0 and not top_left(p, q)):
            return False
    return True


def test_rows_are_scanned_only_where_the_triangle_is():
    # thin slivers, horizontal and vertical edges, vertices on pixel centres: the index buffer is
    # every pixel whose centre passes the three edge tests, as over the whole bounding box
    rng = np.random.default_rng(11)
    for trial in range(12):
        px = rng.uniform(-6.0, 30.0, size=(3, 2))
        if trial % 3 == 0:
            px = np.round(px * 2.0) / 2.0
        if trial % 4 == 1:
            px[1, 1] = px[0, 1]  # a horizontal edge
        if trial % 4 == 2:
            px[2] = px[0] + (px[1] - px[0]) * 0.5 + [0.0, 0.02]  # a sliver
        area = (px[1, 0] - px[0, 0]) * (px[2, 1] - px[0, 1]) - (px[1, 1] - px[0, 1]) * (px[2, 0] - px[0, 0])
        if area == 0.0:
            continue
        a, b, c = (px[0], px[1], px[2]) if area > 0 else (px[0], px[2], px[1])
        index = np.zeros((24, 32), np.int32)
        bary, depth = np.zeros((24, 32, 3), np.float32), np.full((24, 32), np.inf, np.float32)
        rasterize_kernel(px, np.ones(3), np.array([[0, 1, 2]]), np.ones(1, bool), index, bary, depth)
        expected = np.array([[_covers(a, b, c, float(x), float(y)) for x in range(32)] for y in range(24)])
        np.testing.assert_array_equal(index == 1, expected)


def test_fill_rule_covers_shared_edges_exactly_once():
    # A 7 × 5 grid of unit squares at integer pixel coordinates, split along both diagonals.
    height, width = 10, 12
    xs, ys = np.meshgrid(np.arange(2, 10), np.arange(2, 8))
    px = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(float)

    def vid(i, j):
        return j * 8 + i

    faces = []
    for j in range(5):
        for i in range(7):
            if (i + j) % 2:
                faces += [
                    [vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)],
                    [vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)],
                ]
            else:
                faces += [
                    [vid(i, j), vid(i + 1, j), vid(i, j + 1)],
                    [vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)],
                ]
    faces = np.array(faces, dtype=np.int64)
    faces[::3] = faces[::3, ::-1]  # both windings
    count = np.zeros((height, width), int)
    for f in range(len(faces)):
        index = np.zeros((height, width), np.int32)
        bary = np.zeros((height, width, 3), np.float32)
        depth = np.full((height, width), np.inf, np.float32)
        ok = np.zeros(len(faces), bool)
        ok[f] = True
        rasterize_kernel(px, np.ones(len(px)), faces, ok, index, bary, depth)
        count += index > 0
    expected = np.zeros((height, width), int)
    expected[2:7, 2:9] = 1  # half-open: top and left edges in, bottom and right out
    np.testing.assert_array_equal(count, expected)


# ---------------------------------------------------------------------------- depth order
def quad(cam: Camera, x0, y0, x1, y1, depth_m):
    xy = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)
    return backproject(cam, xy, depth_m), np.array([[0, 1, 2], [0, 2, 3]])


def test_nearer_quad_wins_regardless_of_draw_order():
    cam = Camera.looking_at("c", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 100.0, 80, 60)
    near = quad(cam, 10.3, 10.3, 50.7, 40.7, 2.0)
    far = quad(cam, 30.3, 20.3, 70.7, 55.7, 3.0)
    for first, second, near_ids in ((near, far, {1, 2}), (far, near, {3, 4})):
        verts, faces = merge(first, second)
        r = render(cam, verts, faces)
        overlap = r.index[21:41, 31:51]
        assert set(np.unique(overlap)) <= near_ids
        np.testing.assert_allclose(r.depth[21:41, 31:51], 2.0, rtol=1e-5)
        assert set(np.unique(r.index[45:55, 55:70])) <= {5 - min(near_ids), 6 - min(near_ids)} | (
            {3, 4} if near_ids == {1, 2} else {1, 2}
        )
        np.testing.assert_allclose(r.depth[45:55, 55:70], 3.0, rtol=1e-5)
        assert np.all(np.isinf(r.depth[r.index == 0]))


# ------------------------------------------------------------------------------ occlusion
def crossing_tubes():
    front = tube([-0.25, -0.12, 0.5], [0.25, -0.12, 1.5], 0.06, 0.06, caps=True)
    back = tube([0.25, 0.12, 0.5], [-0.25, 0.12, 1.5], 0.06, 0.06, caps=True)
    return front, back


def test_occlusion_edges_mark_front_tube_outline_over_back_tube():
    cam = Camera.looking_at("side", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 600.0, 640, 480)
    front, back = crossing_tubes()
    verts, faces = merge(front, back)
    n_front = len(front[1])
    r = render(cam, verts, faces)
    occ = occlusion_edges(r, face_adjacency(faces, rings=2))
    ys, xs = np.nonzero(occ)
    assert len(ys) > 40
    # all marks are on the front tube, next to a pixel of the back tube
    assert np.all(r.index[occ] <= n_front)
    padded = np.pad(r.index, 1)
    back_next = np.zeros_like(occ)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        back_next |= padded[1 + dy : 481 + dy, 1 + dx : 641 + dx] > n_front
    assert np.all(back_next[occ])
    # and every front-tube pixel touching the back tube is marked
    assert np.array_equal(occ, back_next & (r.index > 0) & (r.index <= n_front))
    # marks lie near the crossing (image centre column ~ x = 0 world), not along the whole tubes
    centre = cam.project([0.0, -0.12, 1.0])
    assert np.abs(xs - centre[0]).max() < 60 and np.abs(ys - centre[1]).max() < 90
    # with the one-ring adjacency the same boundary is found (plus slivers at the limbs, below)
    assert np.all(occlusion_edges(r, face_adjacency(faces))[occ])


def test_no_occlusion_edges_inside_a_single_tube():
    # Near a limb the triangles are foreshortened below a pixel, so a pixel step can skip a
    # whole sliver and land on a face that shares no vertex (the one-ring adjacency then
    # reports a spurious occlusion); the two-ring adjacency bridges one skipped triangle.
    cam = Camera.looking_at("side", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 600.0, 640, 480)
    for verts, faces in crossing_tubes():
        r = render(cam, verts, faces)
        assert r.silhouette.sum() > 5000
        assert not occlusion_edges(r, face_adjacency(faces, rings=2)).any()
        one_ring = occlusion_edges(r, face_adjacency(faces))
        near_limb = binary_dilation(silhouette_contour(r), iterations=3)
        assert np.all(near_limb[one_ring])


def test_face_adjacency():
    faces = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 5], [6, 7, 8]])
    A = face_adjacency(faces)
    expected = np.array([[1, 1, 0, 0], [1, 1, 1, 0], [0, 1, 1, 0], [0, 0, 0, 1]], bool)
    assert A.dtype == bool and A.shape == (4, 4)
    np.testing.assert_array_equal(A.toarray(), expected)
    A2 = face_adjacency(faces, rings=2).toarray()
    assert A2[0, 2] and not A2[0, 3]
    with pytest.raises(ValueError, match="faces"):
        face_adjacency(np.array([[0, 1], [1, 2]]))
    with pytest.raises(ValueError, match="rings"):
        face_adjacency(faces, rings=0)


# ------------------------------------------------------------------ colour and compositing
def test_background_compositing_shapes_and_colours():
    cam = side_camera(width=160, height=120, focal=112.5)
    verts, faces = tube(CONE_P0, CONE_P1, CONE_R0, CONE_R1, caps=True)
    bg = np.random.default_rng(1).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    r = render(cam, verts, faces, background=bg)
    assert isinstance(r, Rendering)
    assert r.color.shape == (120, 160, 3) and r.color.dtype == np.uint8
    assert r.silhouette.shape == (120, 160) and r.silhouette.dtype == bool
    assert r.index.dtype == np.int32 and r.bary.dtype == np.float32 and r.depth.dtype == np.float32
    assert r.bary.shape == (120, 160, 3) and r.shape == (120, 160)
    np.testing.assert_array_equal(r.color[~r.silhouette], bg[~r.silhouette])
    assert np.all(r.bary[~r.silhouette] == 0)
    assert not r.color.flags.writeable and not r.index.flags.writeable
    # white, full ambient → pure white; red stays red; default: black background, grey object
    white = render(cam, verts, faces, np.ones((len(verts), 3)), ambient=1.0)
    assert np.all(white.color[white.silhouette] == 255) and np.all(white.color[~white.silhouette] == 0)
    red = render(cam, verts, faces, np.tile([1.0, 0.0, 0.0], (len(verts), 1)))
    fg = red.color[red.silhouette]
    assert np.all(fg[:, 1:] == 0) and fg[:, 0].min() >= int(0.35 * 255) and fg[:, 0].max() > 200
    for shading in ("gouraud", "flat"):
        g = render(cam, verts, faces, shading=shading, light_dir=-(cam.position - CONE_P0))
        vals = g.color[g.silhouette]
        assert np.all(vals[:, 0] == vals[:, 1]) and vals.max() <= round(0.8 * 255)
        assert vals.min() >= round(0.8 * 0.35 * 255) - 1
    # explicit normals equal to the computed ones give the same image
    n_given = render(cam, verts, faces, normals=np.zeros((len(verts), 3)) + [0.0, -1.0, 0.0], ambient=0.0,
                     light_dir=[0.0, -1.0, 0.0])  # fmt: skip
    assert np.all(n_given.color[n_given.silhouette] == round(0.8 * 255))


def test_triangles_behind_camera_or_beyond_distortion_range_are_skipped():
    cam = Camera.looking_at("c", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 100.0, 80, 60)
    front = backproject(cam, [[10.0, 10.0], [60.0, 12.0], [30.0, 50.0]], 2.0)
    behind = front.copy()
    behind[2] = backproject(cam, [[30.0, 50.0]], -1.0)[0]
    assert render(cam, front, [[0, 1, 2]]).index.max() == 1
    assert render(cam, behind, [[0, 1, 2]]).index.max() == 0
    # k1 = −0.5 folds normalised radii beyond sqrt(2/3) back into the image
    bent = cam.replace(distortion=[-0.5, 0.0, 0.0, 0.0, 0.0])
    far_out = backproject(cam, [[cam.h[0] + 150.0, cam.h[1]]], 2.0)[0]  # normalised radius 1.5
    assert np.abs(bent.project(far_out)[0] - cam.h[0]) < 40  # it would land inside the image
    tri = np.vstack([front[:2], far_out])
    assert render(bent, tri, [[0, 1, 2]]).index.max() == 0


def test_empty_mesh():
    cam = Camera.looking_at("c", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 100.0, 40, 30)
    r = render(cam, np.zeros((0, 3)), np.zeros((0, 3), int))
    assert not r.silhouette.any() and np.all(np.isinf(r.depth))
    assert np.all(np.isnan(pixel_points(r, np.zeros((0, 3)), np.zeros((0, 3), int))))


# -------------------------------------------------------------------------------- errors
def test_bad_inputs_name_the_argument():
    cam = Camera.looking_at("c", [0.0, -3.0, 1.0], [0.0, 0.0, 1.0], 100.0, 40, 30)
    v = backproject(cam, [[5.0, 5.0], [30.0, 6.0], [15.0, 25.0]], 2.0)
    f = np.array([[0, 1, 2]])
    cases = [
        (dict(vertices=v[:, :2]), "vertices"),
        (dict(vertices=v * np.nan), "vertices"),
        (dict(faces=np.array([[0, 1]])), "faces"),
        (dict(faces=np.array([[0, 1, 3]])), "faces"),
        (dict(faces=np.array([[0, -1, 2]])), "faces"),
        (dict(faces=f.astype(float)), "faces"),
        (dict(colors=np.ones((2, 3))), "colors"),
        (dict(colors=np.full((3, 3), 1.5)), "colors"),
        (dict(background=np.zeros((30, 40, 3))), "background"),
        (dict(background=np.zeros((40, 30, 3), np.uint8)), "background"),
        (dict(ambient=1.5), "ambient"),
        (dict(light_dir=[0.0, 0.0, 0.0]), "light_dir"),
        (dict(normals=np.ones((3, 2))), "normals"),
        (dict(shading="phong"), "shading"),
        (dict(camera="cam0"), "camera"),
    ]
    for change, name in cases:
        args = dict(camera=cam, vertices=v, faces=f, colors=None) | change
        with pytest.raises(ValueError, match=name):
            render(args.pop("camera"), args.pop("vertices"), args.pop("faces"), args.pop("colors"), **args)
    r = render(cam, v, f)
    with pytest.raises(ValueError, match="faces"):
        pixel_points(r, v, np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="rendering"):
        pixel_points(r.index, v, f)
    with pytest.raises(ValueError, match="adjacency"):
        occlusion_edges(r, np.zeros((0, 0), bool))
    with pytest.raises(ValueError, match="adjacency"):
        occlusion_edges(r, np.zeros((2, 3), bool))
    with pytest.raises(ValueError, match="min_depth_gap"):
        occlusion_edges(r, face_adjacency(f), min_depth_gap=-1.0)
