"""Shape estimation (4.12): lengths and cone radii from contours, the floor condition (issue 4)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.camera import Camera
from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.fit.contour_model import FittingModel, project_contours, world_shapes
from gaitfit.fit.contour_rows import floor_contact_rows
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.shape_fit import contour_fit_shape
from gaitfit.render.labels import sample_labels, shape_label_crop, shape_label_image, shape_labels_at
from gaitfit.shape import cones_from_model, templates_from_model
from gaitfit.shape.fitting_mesh import ShapeMeshes, shape_meshes
from gaitfit.synth import default_rig, mean_gait

HEIGHT = 1.75
GROUPS = {"thigh": ("thigh_l", "thigh_r"), "shank": ("shank_l", "shank_r")}


@pytest.fixture(scope="module")
def scene():  # noqa: ANN201
    model = load_model("legs_cones")
    lengths = lengths_from_height(model, HEIGHT)
    cams = default_rig(np.array([[-1.5, 0.0], [1.5, 0.0]]), 4, width=320, height=240)
    x = mean_gait(25, 25.0).x[[2, 8, 14, 20]]
    x[:, model.dof_index("pelvis_tx")] -= x[:, model.dof_index("pelvis_tx")].mean()
    cones = cones_from_model(model, lengths, HEIGHT)
    return model, lengths, cams, x, cones, templates_from_model(model, HEIGHT)


def _masks(model, cones, cams, x, lengths, templates):  # noqa: ANN001, ANN202
    """Silhouettes of the fitting model itself: no model error, so the shape must come back."""
    meshes = shape_meshes(model, cones, x, lengths, templates=templates)
    return [shape_label_image(cam, meshes) >= 0 for cam in cams]


def test_length_and_radius_columns_against_central_differences(scene) -> None:  # noqa: ANN001
    model, lengths, cams, x, cones, templates = scene
    n_dof, n_len = len(model.dofs), len(lengths)
    order = [c.name for c in cones]
    groups = [0 if n.startswith("thigh") else 1 for n in order]  # thigh radii, then shank radii
    radius_cols = [(n_dof + n_len + 2 * g, n_dof + n_len + 2 * g + 1) for g in groups]
    r0 = np.array([cones[order.index("thigh_l")].r_o, cones[order.index("thigh_l")].r_u,
                   cones[order.index("shank_l")].r_o, cones[order.index("shank_l")].r_u])  # fmt: skip

    def split(z: np.ndarray):  # noqa: ANN202
        L = z[n_dof : n_dof + n_len]
        r = z[n_dof + n_len :].reshape(2, 2)
        cz = [replace(c, r_o=r[0 if c.name.startswith("thigh") else 1, 0],
                      r_u=r[0 if c.name.startswith("thigh") else 1, 1]) for c in cones]  # fmt: skip
        return z[:n_dof], L, cz

    def project(z: np.ndarray):  # noqa: ANN202
        xz, L, cz = split(z)
        fitting = FittingModel(model, cz, templates, L)
        world = world_shapes(fitting, xz, 7, True)
        return project_contours(world, fitting, cams[:2], n_dof + n_len + 4, 7, radius_cols=radius_cols)

    z = np.concatenate([x[1], lengths, r0])
    p = lambda v: np.stack([c.p for c in project(v)])  # noqa: E731
    J = lambda v: np.stack([c.dp_dx for c in project(v)])  # noqa: E731
    assert np.all(np.isfinite(p(z)))
    err = check_jacobian(p, J, z)
    assert err < 1e-6
    assert np.abs(J(z)[..., n_dof:]).max(axis=(0, 1, 2)).min() > 0.1  # each length and radius moves them


def test_floor_row_is_the_lowest_sole_point(scene) -> None:  # noqa: ANN001
    model, lengths, _, x, cones, templates = scene
    state = x[0].copy()
    state[model.dof_index("pelvis_tz")] += 0.02  # lifted: the row pulls it down by 2 cm
    fitting = FittingModel(model, cones, templates, lengths)
    world = world_shapes(fitting, state, 12)
    row = floor_contact_rows(world, 0.003, np.arange(len(model.dofs)))
    soles = landmark_positions(model, state, lengths, ("heel_l", "toe_l", "heel_r", "toe_r"))
    assert row.r[0] == pytest.approx(-soles[:, 2].min(), abs=1e-9)
    assert row.sigma[0] == 0.003 and row.kind == "floor"

    def lowest(z: np.ndarray) -> np.ndarray:
        w = world_shapes(fitting, z, 12)
        return np.array([w.template_points[:, 1].reshape(-1, 3)[:, 2].min()])

    assert check_jacobian(lowest, row.J, state) < 1e-6


def test_shape_fit_recovers_lengths_and_radii(scene) -> None:  # noqa: ANN001
    model, lengths, cams, x, cones, templates = scene
    true_cones = [replace(c, r_o=c.r_o * 1.12, r_u=c.r_u * 0.92) for c in cones]
    masks = [_masks(model, true_cones, cams, xf, lengths, templates) for xf in x]
    start = lengths.copy()
    for name, d in (("hip_half_width", 0.025), ("thigh", 0.026), ("shank", -0.015)):
        start[model.length_index(name)] += d
    settings = ContourFitSettings(floor_sd_m=0.003)
    fitting = FittingModel(model, cones, templates, start)
    fit = contour_fit_shape(fitting, cams, masks, x, settings, radius_groups=GROUPS)
    assert not fit.result.rank_defect, fit.result.message
    # the thigh is the weakest: its top (u < 0.3) is not observed, and its length trades off
    # against the top radius (σ̂ 3–7 mm; within 3σ̂ of the truth on these noise-free masks)
    for name, tol in (("hip_half_width", 0.003), ("thigh", 0.012), ("shank", 0.005)):
        i = model.length_index(name)
        err = abs(fit.lengths[i] - lengths[i])
        sd = fit.lengths_sd[i]
        print(f"{name}: start {start[i]:.4f} fit {fit.lengths[i]:.4f} ± {sd:.4f}, true {lengths[i]:.4f}")
        assert err < tol and err < 0.5 * abs(start[i] - lengths[i])
        assert 0 < sd < 0.01
    for g, members in GROUPS.items():
        c = next(c for c in true_cones if c.name == members[0])
        assert fit.radii[g][0] == pytest.approx(c.r_o, abs=0.004)
        assert fit.radii[g][1] == pytest.approx(c.r_u, abs=0.003)
    fixed = model.length_index("foot")
    assert fit.lengths[fixed] == start[fixed] and fit.lengths_sd[fixed] == 0
    assert np.degrees(np.abs(fit.x - x)[:, 4:]).max() < 2.5


def test_shape_fit_rows_in_worker_processes_give_the_same_fit(scene) -> None:  # noqa: ANN001
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    model, lengths, cams, x, cones, templates = scene
    true_cones = [replace(c, r_o=c.r_o * 1.1) for c in cones]
    masks = [_masks(model, true_cones, cams, xf, lengths, templates) for xf in x[:3]]
    fitting = FittingModel(model, cones, templates, lengths)
    here = contour_fit_shape(fitting, cams, masks, x[:3], radius_groups=GROUPS, max_rounds=2)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
        there = contour_fit_shape(
            fitting, cams, masks, x[:3], radius_groups=GROUPS, max_rounds=2, task_map=pool.map
        )
    np.testing.assert_array_equal(here.x, there.x)
    np.testing.assert_array_equal(here.lengths, there.lengths)
    np.testing.assert_array_equal(here.lengths_sd, there.lengths_sd)
    assert here.radii == there.radii and here.rounds == there.rounds
    assert here.lengths_jackknife.keys() == there.lengths_jackknife.keys()


def test_shape_fit_bad_input(scene) -> None:  # noqa: ANN001
    model, lengths, cams, x, cones, templates = scene
    masks = [_masks(model, cones, cams, xf, lengths, templates) for xf in x[:2]]
    fitting = FittingModel(model, cones, (), lengths)
    with pytest.raises(ValueError, match="masks of 2 frames"):
        contour_fit_shape(fitting, cams, masks, x)
    with pytest.raises(ValueError, match="unknown length 'arm'"):
        contour_fit_shape(fitting, cams, masks, x[:2], free=("arm",))
    with pytest.raises(ValueError, match="no cone 'calf'"):
        contour_fit_shape(fitting, cams, masks, x[:2], radius_groups={"c": ("calf",)})


def test_label_crop_is_the_full_index_buffer(scene) -> None:  # noqa: ANN001
    from gaitfit.render import render

    model, lengths, cams, x, cones, templates = scene
    meshes = shape_meshes(model, cones, x[1], lengths, templates=templates)
    for cam in cams:
        index = np.asarray(render(cam, meshes.vertices, meshes.faces).index)
        full = np.where(index > 0, meshes.face_label[np.maximum(index, 1) - 1], -1)
        crop, (x0, y0) = shape_label_crop(cam, meshes)
        assert crop.size < 0.5 * full.size and (full >= 0).sum() > 500
        got = shape_label_image(cam, meshes)
        # the same pixels up to a rounding flip on a triangle edge (principal point shifted by whole px)
        assert np.sum(got != full) <= 3
        assert np.array_equal(got[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]], crop)


def test_meshes_from_the_contour_models_landmarks_are_the_chains(scene) -> None:  # noqa: ANN001
    """shape_meshes given the landmarks world_shapes found (the visibility test) = from the chain."""
    model, lengths, cams, x, cones, templates = scene
    fitting = FittingModel(model, cones, templates, lengths)
    for f in range(len(x)):
        world = world_shapes(fitting, x[f], 12)
        ends = (np.stack([world.w_o, world.w_u], axis=1), world.template_ends, world.template_sides)
        given = shape_meshes(model, cones, x[f], lengths, templates=templates, ends=ends)
        own = shape_meshes(model, cones, x[f], lengths, templates=templates)
        np.testing.assert_allclose(given.vertices, own.vertices, rtol=0, atol=1e-12)
        assert np.array_equal(given.faces, own.faces) and np.array_equal(given.face_label, own.face_label)
        assert len(set(given.face_label.tolist())) == len(cones) + len(templates) == 6


def test_labels_at_pixels_are_the_label_crops(scene) -> None:  # noqa: ANN001
    """shape_labels_at renders only the probed pixels and must read exactly what the crop holds."""
    model, lengths, cams, x, cones, templates = scene
    rng = np.random.default_rng(3)
    for f in (0, 2):
        meshes = shape_meshes(model, cones, x[f], lengths, templates=templates)
        for cam in cams:
            crop, origin = shape_label_crop(cam, meshes)
            h, w = crop.shape
            # points all over the crop (the silhouette and its edges), around it, outside the image
            q = np.vstack([
                origin + rng.uniform(-0.5, 1.0, (3000, 2)) * [w, h],
                rng.uniform(-20.0, 1.0, (50, 2)) * [cam.width, cam.height] / 10.0,
                [[np.nan, 10.0], [np.inf, 0.0], [cam.width + 0.4, 5.0], [-0.6, 5.0], [-0.4, 5.0]],
                [[1e30, 5.0], [-1e30, 5.0], [5.0, 1e300], [-np.inf, 3.0]],
            ])  # fmt: skip
            q = np.vstack([q, q[:200]])  # the same pixel probed twice
            want = sample_labels(crop, q, origin, (cam.width, cam.height))
            got = shape_labels_at(cam, meshes, q)
            assert np.array_equal(got, want)
            assert (want >= 0).sum() > 300 and (want == -1).sum() > 300 and (want == -2).sum() >= 3
    far = Camera.looking_at("away", [0.0, -3.0, 1.0], [0.0, -6.0, 1.0], 300.0, 320, 240)  # sees nothing
    assert np.array_equal(shape_labels_at(far, meshes, np.array([[10.0, 10.0], [np.nan, 0.0]])), [-1, -2])
    # a vertex far to the side of a long lens: it projects beyond 2⁶³ px, the box stays the image's
    tele = Camera.looking_at("tele", [0.0, -300.0, 1.0], [0.0, 0.0, 1.0], 30000.0, 320, 240)
    for wx in (1e19, -1e19, 1e21):
        v = meshes.vertices.copy()
        v[0] = [wx, 5.0, 1.0]
        far_vertex = ShapeMeshes(v, meshes.faces, meshes.face_label)
        crop, origin = shape_label_crop(tele, far_vertex)
        q = origin + rng.uniform(0.0, 1.0, (2000, 2)) * crop.shape[::-1]
        want = sample_labels(crop, q, origin, (tele.width, tele.height))
        assert np.array_equal(shape_labels_at(tele, far_vertex, q), want) and (want >= 0).sum() > 100
    no_faces = ShapeMeshes(meshes.vertices, np.zeros((0, 3), int), np.zeros(0, int))  # a box, no faces
    crop, origin = shape_label_crop(cam, no_faces)
    want = sample_labels(crop, q, origin, (cam.width, cam.height))
    assert np.array_equal(shape_labels_at(cam, no_faces, q), want) and (want == -1).any()


def test_control_point_columns_against_central_differences(scene) -> None:  # noqa: ANN001
    model, lengths, cams, x, cones, templates = scene
    n_dof, n_len = len(model.dofs), len(lengths)
    N = templates[0].template.n_control
    # both feet share the upper contour's control points (columns 0..N-1); the soles are N..2N-1
    cc = np.stack([np.arange(N), N + np.arange(N)])
    c0 = np.array(templates[0].template.left)

    def world(z: np.ndarray):  # noqa: ANN202
        tz = [replace(t, template=t.template.replace_control_points(z[n_dof + n_len :], t.template.right))
              for t in templates]  # fmt: skip
        fitting = FittingModel(model, cones, tz, z[n_dof : n_dof + n_len])
        return world_shapes(fitting, z[:n_dof], 7, True, [cc, cc])

    z = np.concatenate([x[2], lengths, c0])
    J = world(z).template_dp_dx[..., : n_dof + n_len + N]
    assert check_jacobian(lambda v: world(v).template_points, J, z) < 1e-6
    assert np.abs(world(z).template_dp_dx[..., n_dof + n_len + N :]).max() > 0  # the soles' columns


def test_shape_fit_recovers_the_foot_outline(scene) -> None:  # noqa: ANN001
    model, lengths, cams, x, cones, templates = scene
    up = np.array(templates[0].template.left) * 1.4 + 0.01  # a higher shoe than the model's
    true_t = [replace(t, template=t.template.replace_control_points(up, t.template.right)) for t in templates]
    masks = [_masks(model, cones, cams, xf, lengths, true_t) for xf in x]
    # two-sided soles: these masks of the model itself have no sole lost in shadow, and the prisms'
    # lower edges seen from above hold the foot down (one-sided, the upper contour overshoots more)
    settings = ContourFitSettings(floor_sd_m=0.003, sole_one_sided_px=None)
    fit = contour_fit_shape(
        FittingModel(model, cones, templates, lengths), cams, masks, x, settings,
        free=(), template_groups={"foot": ("foot_l", "foot_r")}, control_prior_sd_m=0.05,
    )  # fmt: skip
    got, sd = np.array(fit.control_points["foot"]), np.array(fit.control_points_sd["foot"])
    start = np.array(templates[0].template.left)
    print(f"foot upper contour: start {start.round(3)} fit {got.round(3)}, truth {up.round(3)}")
    # the masks are of the feet's prisms (the outline extruded sideways), which oblique cameras see
    # taller than the planar outline: every control point moves most of the way, none all of it
    assert np.all(np.abs(got - up) < 0.6 * np.abs(start - up))
    assert np.all(sd > 0) and np.all(sd < 0.01)
    assert fit.templates[0].template.left.tolist() == got.tolist()
