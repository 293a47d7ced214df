"""Contour observations and the per-frame contour fit (issue 4 items 3 and 5; R4.5, R6.3, R7.6, R10.1)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import pytest

from gaitfit.body import load_model
from gaitfit.camera import Camera
from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.fit.contour_frame import ContourFrameFit, contour_fit_frame
from gaitfit.fit.contour_model import FittingModel, model_contours, project_contours, world_shapes
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.correspondences import correspondences, visible_contour_points
from gaitfit.render import render
from gaitfit.render.labels import sample_labels, shape_label_image, shape_labels_at
from gaitfit.shape import cones_from_model, templates_from_model
from gaitfit.shape.fitting_mesh import shape_meshes
from gaitfit.synth.trial import SynthOptions, synthesize

HEIGHT = 1.75  # SynthOptions default subject height
PERTURB_DEG = 4.0


@dataclass
class Trial:
    model: object
    cones: list
    templates: list
    cameras: list
    x: np.ndarray
    lengths: np.ndarray
    folder: Path

    @property
    def fitting(self) -> FittingModel:
        return FittingModel(self.model, self.cones, self.templates, self.lengths)

    def masks(self, frame: int) -> list[np.ndarray]:
        return [
            cv2.imread(str(self.folder / "ground_truth" / "masks" / c.name / f"{frame:06d}.png"), 0) > 127
            for c in self.cameras
        ]


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> Trial:
    folder = tmp_path_factory.mktemp("contour_trial")
    res = synthesize(folder, SynthOptions(frames=4, width=320, height=240, seed=3, force=True))
    model = load_model("legs_cones")
    assert model.dof_names == load_model("legs").dof_names
    cones = cones_from_model(model, res.lengths, HEIGHT)
    templates = templates_from_model(model, HEIGHT)
    return Trial(model, cones, templates, list(res.cameras), res.x, res.lengths, folder)


def _perturbed(model, x: np.ndarray, seed: int) -> np.ndarray:  # noqa: ANN001
    rng = np.random.default_rng(seed)
    x0 = x.copy()
    rot = [i for i, d in enumerate(model.dofs) if d.kind == "rotation" and d.name != "pelvis_rz"]
    x0[rot] += np.radians(PERTURB_DEG) * rng.choice([-1.0, 1.0], len(rot))
    x0[model.dof_index("pelvis_tx")] += 0.02
    x0[model.dof_index("pelvis_tz")] += 0.02
    return x0


# --------------------------------------------------------------------------- model contours
def test_model_contours_points_and_normals(trial: Trial) -> None:
    cam = trial.cameras[0]
    n = 10
    cp = model_contours(
        trial.model, trial.cones, cam, trial.x[0], trial.lengths, n, templates=trial.templates
    )
    S = len(trial.cones) + len(trial.templates)
    assert cp.shapes == tuple(c.name for c in trial.cones) + tuple(t.name for t in trial.templates)
    assert len(cp) == 2 * n * S
    assert cp.p.shape == (2 * n * S, 2) and cp.dp_dx.shape == (2 * n * S, 2, 12)
    assert cp.valid.all()  # a side camera sees every cone and both foot outlines
    np.testing.assert_allclose(np.linalg.norm(cp.normals, axis=1), 1.0, atol=1e-12)
    # cone normals point away from the projected axis
    for s, cone in enumerate(trial.cones):
        wo, wu = cone.axis_points(trial.model, trial.x[0], trial.lengths)
        m = cp.label == s
        wa = (1 - cp.u[m])[:, None] * wo + cp.u[m][:, None] * wu
        assert np.all(np.sum((cp.p[m] - cam.project(wa)) * cp.normals[m], axis=1) > 0)
    # the sole's normal points down in the image (rows grow downwards), the upper contour's up
    foot = cp.label == len(trial.cones)
    assert np.all(cp.normals[foot & (cp.side == 1), 1] > 0.5)
    mid = foot & (cp.side == 0) & (cp.u > 0.2) & (cp.u < 0.6)
    assert np.all(cp.normals[mid, 1] < 0)
    # the projected generator points lie on the rendered silhouette's border of the cone
    labels = shape_label_image(cam, shape_meshes(trial.model, trial.cones, trial.x[0], trial.lengths))
    cones_only = cp.label < len(trial.cones)
    inside = labels[tuple(np.rint(cp.p[cones_only] - 1.5 * cp.normals[cones_only])[:, ::-1].astype(int).T)]
    assert np.mean(inside >= 0) > 0.95


@pytest.mark.parametrize("method", ["exact", "calow"])
@pytest.mark.parametrize("cam_index", [0, 2])
def test_model_contours_jacobian(trial: Trial, method: str, cam_index: int) -> None:
    cam = trial.cameras[cam_index]
    x = trial.x[1]

    def contours(z: np.ndarray):  # noqa: ANN202
        return model_contours(
            trial.model, trial.cones, cam, z, trial.lengths, 8, templates=trial.templates, method=method
        )

    err = check_jacobian(lambda z: contours(z).p, lambda z: contours(z).dp_dx, x)
    assert err < 1e-6


def test_model_contours_without_shapes(trial: Trial) -> None:
    cp = model_contours(trial.model, [], trial.cameras[0], trial.x[0], trial.lengths)
    assert len(cp) == 0 and cp.dp_dx.shape == (0, 2, 12)
    with pytest.raises(ValueError, match="n_per_line"):
        model_contours(trial.model, trial.cones, trial.cameras[0], trial.x[0], trial.lengths, 1)


# --------------------------------------------------------------------------- visibility
def test_visibility_drops_far_leg_behind_near_leg(trial: Trial) -> None:
    model = trial.model
    # side view from the subject's right (−y): the right leg is near, the left leg far
    cam = Camera(
        name="side", width=320, height=240, c=-500.0, h=np.array([159.5, 119.5]), s_y=1.0,
        position=np.array([0.0, -3.0, 0.5]), rotation=np.array([0.0, 0.0, np.pi]),
    )  # fmt: skip
    x = model.default_state()
    x[model.dof_index("hip_flex_l")] = np.radians(25)
    x[model.dof_index("hip_flex_r")] = np.radians(-20)
    x[model.dof_index("knee_flex_l")] = np.radians(5)
    x[model.dof_index("knee_flex_r")] = np.radians(40)  # the right shank crosses the left one
    cp = model_contours(model, trial.cones, cam, x, trial.lengths, 24, templates=trial.templates)
    meshes = shape_meshes(model, trial.cones, x, trial.lengths, templates=trial.templates)
    image = shape_label_image(cam, meshes)
    keep = visible_contour_points(cp, partial(shape_labels_at, cam, meshes), hip_zone=0.0)
    # the labels rendered at the probed pixels only decide as the whole label image
    assert np.array_equal(keep, visible_contour_points(cp, partial(sample_labels, image), hip_zone=0.0))

    # independent reference: the near (right) leg rendered alone
    names = np.array(cp.shapes)
    near = np.isin(names[meshes.face_label], ["thigh_r", "shank_r", "foot_r"])
    near_sil = render(cam, meshes.vertices, meshes.faces[near]).silhouette
    dist_to_near = cv2.distanceTransform((~near_sil).astype(np.uint8), cv2.DIST_L2, 3)
    far = np.isin(names[cp.label], ["thigh_l", "shank_l"])
    ij = np.rint(cp.p).astype(int)
    d = dist_to_near[ij[:, 1], ij[:, 0]]
    hidden = far & (d == 0)  # far-leg contour points covered by the near leg
    clear = far & (d > 3)
    assert hidden.sum() >= 5, "the test pose must make the legs cross"
    assert not keep[hidden].any()
    assert keep[clear].mean() > 0.9
    # the near leg's cones stay visible except where the far leg lies just outside them
    near_pts = np.isin(names[cp.label], ["thigh_r", "shank_r"])
    assert keep[near_pts].mean() > 0.6
    # the thigh-top zone is dropped on request (ch. 10.2)
    keep_hz = visible_contour_points(cp, partial(sample_labels, image), hip_zone=0.3)
    thighs = np.isin(names[cp.label], ["thigh_l", "thigh_r"]) & (cp.u < 0.3)
    assert not keep_hz[thighs].any()


def test_observations_match_mask_edges_at_truth(trial: Trial) -> None:
    settings = ContourFitSettings()
    obs = correspondences(trial.fitting, trial.cameras, trial.masks(0), trial.x[0], settings)
    for cam, o in zip(trial.cameras, obs, strict=True):
        cp = model_contours(
            trial.model,
            trial.cones,
            cam,
            trial.x[0],
            trial.lengths,
            settings.n_per_line,
            templates=trial.templates,
        )
        assert o.index.size >= 0.4 * o.n_points
        a = np.sum((o.targets - cp.p[o.index]) * o.normals, axis=1)
        # the cone model is not the clothed synthetic body: edges within a few pixels, most within 2
        assert np.median(np.abs(a)) < 1.5
        assert np.mean(np.abs(a) < 3) > 0.8


def test_fitting_model_is_frozen(trial: Trial) -> None:
    fitting = trial.fitting
    assert isinstance(fitting.cones, tuple) and isinstance(fitting.templates, tuple)
    with pytest.raises(ValueError, match="read-only"):
        fitting.lengths[0] = 1.0
    assert fitting.with_feet(False).templates == () and fitting.with_feet(True) is fitting
    assert fitting.shapes == tuple(c.name for c in trial.cones) + tuple(t.name for t in trial.templates)
    with pytest.raises(ValueError, match=r"FittingModel.lengths must have shape \(5,\), got \(4,\)"):
        fitting.replace(lengths=trial.lengths[:4])


def test_frame_fit_failure_names_the_reason() -> None:
    from types import SimpleNamespace

    def fit(converged: bool = True, violations: tuple = (), **adjustment: object) -> ContourFrameFit:
        adj = SimpleNamespace(**({"rank_defect": 0, "status": "converged", "message": "ok"} | adjustment))
        counts = np.zeros(2, int)
        return ContourFrameFit(adj, violations, 8, 24, converged, counts, counts, counts, np.zeros(2), 0.1)

    assert fit().failure is None
    assert fit(rank_defect=1, message="rank defect: knee_flex_l").failure == "rank defect: knee_flex_l"
    assert fit(status="diverged", message="diverged").failure == "diverged"
    assert fit(converged=False).failure == "not converged after 8 rounds of edge search"
    assert fit(violations=("knee_flex_l > 150°",)).failure == "joint limit at convergence: knee_flex_l > 150°"


# --------------------------------------------------------------------------- the fit
@pytest.mark.parametrize("frame", [0, 2])
def test_contour_fit_moves_towards_truth(trial: Trial, frame: int) -> None:
    model = trial.model
    xt = trial.x[frame]
    x0 = _perturbed(model, xt, seed=frame)
    info = contour_fit_frame(trial.fitting, trial.cameras, trial.masks(frame), x0, ContourFitSettings())
    res, violations = info.adjustment, info.violations
    joints = slice(4, 12)
    before = np.degrees(np.abs(x0 - xt))[joints]
    after = np.degrees(np.abs(res.x - xt))[joints]
    tr = [model.dof_index(d) for d in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]
    print(
        f"frame {frame}: joint angle error RMS {np.sqrt(np.mean(before**2)):.2f}° -> "
        f"{np.sqrt(np.mean(after**2)):.2f}° (max {after.max():.2f}°), pelvis translation error "
        f"{1000 * np.abs(x0 - xt)[tr].max():.0f} -> {1000 * np.abs(res.x - xt)[tr].max():.1f} mm, "
        f"{info.rounds} rounds / {info.iterations} iterations, {info.time_s:.2f} s, "
        f"residual RMS {np.round(info.residual_rms_px, 2)} px, cond {res.condition:.0f}"
    )
    assert info.converged and not res.rank_defect and not violations and not res.undetermined
    assert np.sqrt(np.mean(after**2)) < 0.6 * np.sqrt(np.mean(before**2))
    assert after.max() < before.max() + 1.0
    assert np.abs(res.x - xt)[tr].max() < 0.012
    assert np.all(info.residual_rms_px < 1.5)
    assert np.all(info.n_found > 40)


def _fit_sd(trial: Trial, use_feet: bool) -> tuple[float, float, tuple[str, ...], float]:
    model = trial.model
    xt = trial.x[0]
    res = contour_fit_frame(
        trial.fitting, trial.cameras, trial.masks(0), _perturbed(model, xt, seed=7),
        ContourFitSettings(use_feet=use_feet),
    ).adjustment  # fmt: skip
    i = model.dof_index("pelvis_tz")
    return float(res.sd[i]), float(abs(res.x[i] - xt[i])), res.undetermined, res.condition


def test_feet_determine_pelvis_height_in_double_support(trial: Trial) -> None:
    """R10.1 / R4.5: with cones only the height is poorly determined in double support."""
    from gaitfit.body import landmark_positions

    z = landmark_positions(trial.model, trial.x[0], trial.lengths, ["heel_l", "toe_r"])[:, 2]
    assert np.all(z < 0.01)  # left heel and right toe on the floor: double support
    sd_cones, err_cones, undet_cones, cond_cones = _fit_sd(trial, use_feet=False)
    sd_feet, err_feet, undet_feet, cond_feet = _fit_sd(trial, use_feet=True)
    print(
        f"pelvis_tz: cones only σ̂ {1000 * sd_cones:.1f} mm, error {1000 * err_cones:.1f} mm, "
        f"undetermined {undet_cones}, cond {cond_cones:.3g}; with feet σ̂ {1000 * sd_feet:.1f} mm, "
        f"error {1000 * err_feet:.1f} mm, undetermined {undet_feet}, cond {cond_feet:.3g}"
    )
    assert set(undet_cones) >= {"ankle_flex_l", "ankle_flex_r"}  # nothing sees the feet
    assert not undet_feet
    assert sd_cones > 2.0 * sd_feet
    assert err_feet < 0.005 and err_feet < err_cones


def test_contour_fit_with_keypoints_and_bad_input(trial: Trial) -> None:
    from gaitfit.body import landmark_positions
    from gaitfit.fit.keypoints import FIT_JOINTS

    model = trial.model
    xt = trial.x[1]
    w = landmark_positions(model, xt, trial.lengths, FIT_JOINTS)
    xy = np.stack([c.project(w) for c in trial.cameras])
    conf = np.ones(xy.shape[:2])
    x0 = _perturbed(model, xt, seed=11)
    settings = ContourFitSettings(keypoint_weight=4.0)
    info = contour_fit_frame(trial.fitting, trial.cameras, trial.masks(1), x0, settings, keypoints=(xy, conf))
    res = info.adjustment
    assert info.converged and not res.rank_defect and not info.violations and info.failure is None
    assert set(np.unique(res.kinds)) == {"contour", "point2d"}
    assert np.degrees(np.abs(res.x - xt))[4:].max() < PERTURB_DEG
    with pytest.raises(ValueError, match="masks"):
        contour_fit_frame(trial.fitting, trial.cameras, trial.masks(1)[:2], x0)


# --------------------------------------------------------------------------- shared world shapes
def test_world_shapes_match_per_shape_evaluation(trial: Trial) -> None:
    from gaitfit.body import landmark_jacobian

    x = trial.x[2]
    world = world_shapes(trial.fitting, x, 9)
    for i, cone in enumerate(trial.cones):
        lj = landmark_jacobian(trial.model, x, trial.lengths, (cone.top, cone.bottom))
        np.testing.assert_allclose(world.w_o[i], lj.w[0], atol=1e-12)
        np.testing.assert_allclose(world.w_u[i], lj.w[1], atol=1e-12)
        np.testing.assert_allclose(world.dwo_dx[i], lj.dw_dx[0], atol=1e-12)
        np.testing.assert_allclose(world.dwu_dx[i], lj.dw_dx[1], atol=1e-12)
    for t, tpl in enumerate(trial.templates):
        c, d = tpl.evaluate(trial.model, x, trial.lengths, 9)
        np.testing.assert_allclose(world.template_points[t], c.points, atol=1e-12)
        np.testing.assert_allclose(world.template_normals[t], c.normals, atol=1e-12)
        np.testing.assert_allclose(world.template_dp_dx[t], d, atol=1e-10)


def test_contours_in_cameras_memo_returns_the_same_contours(trial: Trial) -> None:
    from gaitfit.fit.contour_model import contours_in_cameras

    settings = ContourFitSettings()
    fitting, x = trial.fitting, trial.x[1]
    world, projected = contours_in_cameras(fitting, trial.cameras, x, settings)
    again = contours_in_cameras(fitting, trial.cameras, x.copy(), settings)
    assert again[1] is projected  # the same state: the memo's arrays
    assert not projected[0].dp_dx.flags.writeable and not world.w_o.flags.writeable
    fresh = project_contours(
        world_shapes(fitting, x, settings.n_per_line), fitting, trial.cameras, len(trial.model.dofs),
        settings.n_per_line, method=settings.method,
    )  # fmt: skip
    for a, b in zip(projected, fresh, strict=True):
        np.testing.assert_array_equal(a.p, b.p)
        np.testing.assert_array_equal(a.dp_dx, b.dp_dx)
    x2 = x.copy()
    x2[trial.model.dof_index("knee_flex_l")] += 0.1
    other = contours_in_cameras(fitting, trial.cameras, x2, settings)[1]
    assert not np.allclose(other[0].p, projected[0].p, equal_nan=True)
    # another fitting model (same shapes) or the lengths' columns are other entries
    copy = fitting.replace()
    assert contours_in_cameras(copy, trial.cameras, x, settings)[1] is not projected
    with_l = contours_in_cameras(fitting, trial.cameras, x, settings, with_lengths=True)[1]
    assert with_l[0].dp_dx.shape[-1] == len(trial.model.dofs) + len(trial.model.length_names)
    np.testing.assert_array_equal(with_l[0].dp_dx[..., : len(trial.model.dofs)], projected[0].dp_dx)


def test_shape_meshes_follow_the_shapes(trial: Trial) -> None:
    x = trial.x[2]
    meshes = shape_meshes(trial.model, trial.cones, x, trial.lengths, templates=trial.templates)
    world = world_shapes(trial.fitting, x, 16)
    per_cone = 8 * 24 + 2  # mantle grid and the two end-face centres
    for i in range(len(trial.cones)):
        v = meshes.vertices[i * per_cone : (i + 1) * per_cone]
        np.testing.assert_allclose(v[-2], world.w_o[i], atol=1e-12)
        np.testing.assert_allclose(v[-1], world.w_u[i], atol=1e-12)
    start = len(trial.cones) * per_cone
    for t in range(len(trial.templates)):  # the foot prism: both outlines about the template's
        outline = np.concatenate([world.template_points[t, 0], world.template_points[t, 1][::-1]])
        v = meshes.vertices[start + t * 64 : start + (t + 1) * 64]
        np.testing.assert_allclose(0.5 * (v[:32] + v[32:]), outline, atol=1e-12)
    assert meshes.faces.max() == len(meshes.vertices) - 1
    assert np.array_equal(np.unique(meshes.face_label), np.arange(len(trial.cones) + len(trial.templates)))


def test_all_cameras_at_once_match_one_by_one(trial: Trial) -> None:
    from gaitfit.shape import silhouette_points

    model, x = trial.model, trial.x[1]
    world = world_shapes(trial.fitting, x, 7)
    # a camera inside the first cone: that cone has no outline, the others do
    w_mid = 0.5 * (world.w_o[0] + world.w_u[0])
    inside = trial.cameras[0].replace(position=w_mid + [0.001, 0.0, 0.0])
    cams = [*trial.cameras, inside]
    together = project_contours(world, trial.fitting, cams, len(model.dofs), 7)
    for cam, cp in zip(cams, together, strict=True):
        one = model_contours(model, trial.cones, cam, x, trial.lengths, 7, templates=trial.templates)
        np.testing.assert_array_equal(cp.valid, one.valid)
        np.testing.assert_allclose(cp.p, one.p, atol=1e-9)
        np.testing.assert_allclose(cp.normals, one.normals, atol=1e-12)
        np.testing.assert_allclose(cp.dp_dx, one.dp_dx, atol=1e-8)
        ok = np.all(np.isfinite(cp.p), axis=1) & cam.in_front(cp.w)
        np.testing.assert_allclose(cp.p[ok], cam.project(cp.w[ok]), atol=1e-9)
        for i, cone in enumerate(trial.cones):  # the per-cone reference of the generator points
            rows = cp.label == i
            try:
                sil = silhouette_points(world.w_o[i], world.w_u[i], cone.r_o, cone.r_u, cam.position, 7)
            except ValueError:
                assert np.all(np.isnan(cp.p[rows])) and not cp.valid[rows].any()
                assert np.all(cp.dp_dx[rows] == 0)
                continue
            np.testing.assert_allclose(cp.w[rows], np.concatenate([sil.w_l, sil.w_r]), atol=1e-12)
    assert np.all(np.isnan(together[-1].p[together[-1].label == 0]))


def _cut_heel_soles(trial: Trial, frame: int, rows: int = 2, half_width_px: int = 6) -> list[np.ndarray]:
    """The true masks with the lowest ``rows`` of every column near each heel removed in every camera.

    What shadow suppression does to a shoe whose heel faces the light: the sole's lit side reads as
    shadowed floor and is lost, so the silhouette's heel ends too high.
    """
    from gaitfit.body import landmark_positions

    heels = landmark_positions(trial.model, trial.x[frame], trial.lengths, ["heel_l", "heel_r"])
    out = []
    for cam, mask in zip(trial.cameras, trial.masks(frame), strict=True):
        m = mask.copy()
        for u, _ in cam.project(heels):
            for col in range(int(round(u)) - half_width_px, int(round(u)) + half_width_px + 1):
                if 0 <= col < m.shape[1] and m[:, col].any():
                    bottom = np.flatnonzero(m[:, col])[-1]
                    m[max(0, bottom - rows + 1) : bottom + 1, col] = False
        out.append(m)
    return out


def test_soles_are_observed_one_sidedly(trial: Trial) -> None:
    """A sole edge inside the model (a heel sole lost in shadow) does not tilt the foot."""
    model, frame = trial.model, 0
    masks = _cut_heel_soles(trial, frame)
    xt = trial.x[frame]
    ankles = [model.dof_index("ankle_flex_l"), model.dof_index("ankle_flex_r")]
    err = {}
    for one_sided in (None, 0.0):
        settings = ContourFitSettings(floor_sd_m=0.003, sole_one_sided_px=one_sided)
        res = contour_fit_frame(trial.fitting, trial.cameras, masks, xt, settings).adjustment
        err[one_sided] = np.degrees(res.x[ankles] - xt[ankles])
        obs = correspondences(trial.fitting, trial.cameras, masks, xt, settings)
        for cam, o in zip(trial.cameras, obs, strict=True):
            cp = model_contours(model, trial.cones, cam, xt, trial.lengths, settings.n_per_line,
                                templates=trial.templates)  # fmt: skip
            a = np.sum((o.targets - cp.p[o.index]) * o.normals, axis=1)
            sole = np.isin(np.asarray(cp.shapes, dtype=object)[cp.label[o.index]], ["foot_l", "foot_r"])
            sole &= cp.side[o.index] == 1
            if one_sided is not None:
                assert np.all(a[sole] >= -one_sided)  # no sole edge inside the model is kept
    print(f"ankle error with heel soles cut: two-sided {err[None].round(2)}°, one-sided {err[0.0].round(2)}°")
    # two-sided: −4.8°, −5.1°; one-sided −0.9° on the foot whose heel is on the floor, −2.9° on the
    # one up on its toe (cutting its heel's lowest rows also cuts the back of the heel's outline)
    assert np.all(np.abs(err[0.0]) < 0.7 * np.abs(err[None]))
    assert abs(err[0.0][0]) < 1.5 and np.all(np.abs(err[None]) > 3.0)


def _reference_contours(trial: Trial, cams: list, x: np.ndarray, n: int, method: str, radius_cols: list):  # noqa: ANN202
    """Every camera's contour points one shape and one camera at a time, with lengths and radii columns."""
    from gaitfit.body import bone_jacobians, landmark_jacobian
    from gaitfit.shape import silhouette_points

    model, L = trial.model, trial.lengths
    n_x = len(model.dofs) + len(model.length_names)
    n_cols = max(max(rc) for rc in radius_cols) + 1
    lj = landmark_jacobian(model, x, L)
    at = {
        name: (lj.w[j], np.concatenate([lj.dw_dx[j], lj.dw_dlengths[j]], axis=1))
        for j, name in enumerate(lj.names)
    }
    uu = np.linspace(0.0, 1.0, n)

    def image(cam, w, dw_dx, outward):  # noqa: ANN001, ANN202
        p, dp_dw = cam.project_jacobian(w)
        t = np.gradient(p, axis=0)
        nrm = np.stack([-t[:, 1], t[:, 0]], axis=1) / np.linalg.norm(t, axis=1)[:, None]
        h = np.einsum("nij,nj->ni", dp_dw, outward)
        nrm *= np.where(np.sum(nrm * h, axis=1) < 0, -1.0, 1.0)[:, None]
        J = np.zeros((n, 2, n_cols))
        J[..., : dw_dx.shape[-1]] = dp_dw @ dw_dx
        return p, nrm, J, dp_dw, h

    out = []
    for cam in cams:
        rows = []  # (p, normals, J, valid) of every line
        for c, cone in enumerate(trial.cones):
            (wo, dwo), (wu, dwu) = at[cone.top], at[cone.bottom]
            try:
                sil = silhouette_points(wo, wu, cone.r_o, cone.r_u, cam.position, n, method=method)
            except ValueError:
                rows += [
                    (
                        np.full((n, 2), np.nan),
                        np.full((n, 2), np.nan),
                        np.zeros((n, 2, n_cols)),
                        np.zeros(n, bool),
                    )
                ] * 2
                continue
            for w, dw in ((sil.w_l, sil.dw_l), (sil.w_r, sil.dw_r)):
                axis = (1.0 - uu)[:, None] * wo + uu[:, None] * wu
                p, nrm, J, dp_dw, _ = image(cam, w, dw[..., :3] @ dwo + dw[..., 3:6] @ dwu, w - axis)
                for r, i in enumerate(radius_cols[c]):
                    J[..., i] += np.einsum("nij,nj->ni", dp_dw, dw[..., 6 + r])
                rows.append((p, nrm, J, cam.in_front(w)))
        for tpl in trial.templates:
            (pk, dpk), (pf, dpf) = at[tpl.start], at[tpl.end]
            T, dT = bone_jacobians(model, x, L, with_lengths=True)[tpl.bone]
            s, ds = T[:3, :3] @ tpl.side, (dT[:, :3, :3] @ tpl.side).T
            tc = tpl.template.evaluate(pk, pf, n, side=s)
            d = tc.dp_dpk @ dpk + tc.dp_dpf @ dpf + tc.dp_dside @ ds
            for side in (0, 1):
                w = tc.points[side]
                p, nrm, J, _, h = image(cam, w, d[side], tc.normals[side])
                depth = cam.world_to_camera(w)[:, 2]
                rows.append(
                    (p, nrm, J, (np.linalg.norm(h, axis=1) >= 0.25 * abs(cam.c) / depth) & (depth > 0))
                )
        out.append([np.concatenate(a) for a in zip(*rows, strict=True)])
    assert n_x <= n_cols
    return out


@pytest.mark.parametrize("method", ["exact", "calow"])
def test_contours_equal_the_one_shape_one_camera_computation(trial: Trial, method: str) -> None:
    """All shapes and cameras at once (world_shapes, project_contours) against a naive reference."""
    model, x, n = trial.model, trial.x[2], 9
    world = world_shapes(trial.fitting, x, n, with_lengths=True)
    n_x = len(model.dofs) + len(model.length_names)
    inside = trial.cameras[0].replace(position=0.5 * (world.w_o[0] + world.w_u[0]) + [0.001, 0.0, 0.0])
    distorted = trial.cameras[1].replace(distortion=np.array([-0.2, 0.05, 1e-3, -5e-4, 0.01]))
    cams = [*trial.cameras, inside, distorted]
    radius_cols = [(n_x, n_x + 1), (n_x + 2, n_x + 3), (n_x, n_x + 1), (n_x + 4, n_x + 4)]
    got = project_contours(world, trial.fitting, cams, n_x + 5, n, method=method, radius_cols=radius_cols)
    for cp, (p, nrm, J, valid) in zip(
        got, _reference_contours(trial, cams, x, n, method, radius_cols), strict=True
    ):
        np.testing.assert_array_equal(cp.valid, valid & np.all(np.isfinite(p), axis=1))
        np.testing.assert_allclose(cp.p, p, rtol=1e-13, atol=0)
        ok = cp.valid
        np.testing.assert_allclose(cp.normals[ok], nrm[ok], rtol=0, atol=1e-10)
        np.testing.assert_allclose(cp.dp_dx, J, rtol=0, atol=1e-12 * np.abs(J).max())
    if method == "exact":  # the camera inside the first cone sees no outline of it
        assert not got[len(trial.cameras)].valid[got[0].label == 0].any()
