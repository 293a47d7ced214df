"""Starting states from the mean gait (ch. 9.4, R9.6, R7.4): states, masks, phase offset, leading leg."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.body.mean_gait import calibrate, fourier_curve, mean_gait_angles, mean_gait_coefficients
from gaitfit.init.phase import gabor_phase, leg_spread
from gaitfit.init.start import (
    LEG_BAND_M,
    Hypothesis,
    choose_leading_leg,
    mean_gait_start,
    model_mask,
    silhouette_disagreement,
    spread_phase_offset,
)
from gaitfit.render.labels import shape_label_image
from gaitfit.shape import cones_from_model, templates_from_model
from gaitfit.shape.fitting_mesh import shape_meshes
from gaitfit.synth import default_rig

HEIGHT = 1.75
FPS = 25.0
SOLE = ("heel_l", "toe_l", "heel_r", "toe_r")


@pytest.fixture(scope="module")
def fitting():  # noqa: ANN201
    """The fitting model with its segment lengths, cones and foot templates at 1.75 m."""
    model = load_model("legs_cones")
    L = lengths_from_height(model, HEIGHT)
    return model, L, cones_from_model(model, L, HEIGHT), templates_from_model(model, HEIGHT)


@pytest.fixture(scope="module")
def rig():  # noqa: ANN201
    return default_rig(np.array([[-1.5, 0.0], [1.5, 0.0]]), 4, width=320, height=240)


def _wrap(d, period):  # noqa: ANN001, ANN202
    return (np.asarray(d) + period / 2) % period - period / 2


# --------------------------------------------------------------------------- mean_gait_start


def test_mean_gait_start_on_the_path(fitting):
    model, L, _, _ = fitting
    F = 40
    theta = 0.2 + np.arange(F) / 20.0  # two strides, 20 frames each
    path = np.column_stack([np.linspace(-1.0, 1.0, F), 0.1 * np.sin(np.arange(F) / 5.0)])
    heading = np.linspace(0.1, -0.3, F)
    scale, offset = calibrate(model, L, 1.2, 0.12)
    x = mean_gait_start(model, L, theta, path, heading, scale, offset)
    assert x.shape == (F, len(model.dofs))
    np.testing.assert_array_equal(x[:, model.dof_index("pelvis_tx")], path[:, 0])
    np.testing.assert_array_equal(x[:, model.dof_index("pelvis_ty")], path[:, 1])
    # the pelvis rotation: the heading minus the mean gait's own rotation (mean_gait_angles at heading 0
    # gives minus that rotation), with the left leg half a stride on
    ref = mean_gait_angles(model, theta + 0.5, theta, scale, offset)
    iz = model.dof_index("pelvis_rz")
    np.testing.assert_allclose(x[:, iz], heading + ref[:, iz], atol=1e-12)
    assert np.ptp(ref[:, iz]) > np.radians(4.0)
    # θ counts strides since the RIGHT heel strike: the right knee follows the series at θ
    c = mean_gait_coefficients()["dofs"]["knee_flex"]
    np.testing.assert_allclose(np.degrees(x[:, model.dof_index("knee_flex_r")]), fourier_curve(c, theta),
                               atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(np.degrees(x[:, model.dof_index("knee_flex_l")]),
                               fourier_curve(c, theta + 0.5), atol=1e-9)  # fmt: skip
    # the joint angles are the calibrated mean gait's
    j = [model.dof_index(n) for n in model.dof_names[4:]]
    np.testing.assert_allclose(x[:, j], ref[:, j], atol=1e-12)


def test_mean_gait_start_puts_the_lowest_sole_on_the_floor(fitting):
    model, L, _, _ = fitting
    F = 50
    theta = np.arange(F) / 25.0 + 0.07
    path = np.column_stack([np.linspace(0.0, 2.5, F), np.full(F, 0.4)])
    x = mean_gait_start(model, L, theta, path, 0.3)
    P = landmark_positions(model, x, L, SOLE)
    assert np.max(np.abs(P[..., 2].min(axis=1))) < 2e-3  # every frame: on the floor, not in it
    # in single support (the other foot beyond 60 % of its cycle, in swing) the stance foot touches
    w = np.stack([np.mod(theta + 0.5, 1.0), np.mod(theta, 1.0)], axis=1)  # left, right
    single = np.flatnonzero((w < 0.6).sum(axis=1) == 1)
    assert single.size > 20
    stance = np.argmin(w[single], axis=1)
    lowest = P[single[:, None], 2 * stance[:, None] + np.arange(2), 2].min(axis=1)
    assert np.all(lowest > -1e-9)
    # ... except where the mean gait's swing toe would be lower (just after toe off, up to 2.4 cm
    # here): the swing toe touches then
    assert np.mean(np.abs(lowest) < 2e-3) > 0.6
    # the height does not depend on where the walk is or which way it goes
    y = mean_gait_start(model, L, theta, path + [5.0, -3.0], -2.0)
    iz = model.dof_index("pelvis_tz")
    np.testing.assert_allclose(y[:, iz], x[:, iz], atol=1e-12)
    assert np.all((x[:, iz] > 0.8) & (x[:, iz] < 0.95))


# --------------------------------------------------------------------------- masks and disagreement


@pytest.fixture(scope="module")
def one_state(fitting, rig):  # noqa: ANN001, ANN201
    model, L, cones, templates = fitting
    path = np.array([[0.3, 0.05]])
    x = mean_gait_start(model, L, [0.3], path, 0.2)
    masks = [[model_mask(model, cones, templates, L, cam, x[0]) for cam in rig]]
    return x, path, masks


def test_model_mask_is_the_rendered_fitting_model(fitting, rig, one_state):
    model, L, cones, templates = fitting
    x, _, masks = one_state
    meshes = shape_meshes(model, cones, x[0], L, templates=templates)
    knees = landmark_positions(model, x[0], L, ("knee_l", "knee_r", "ankle_l", "ankle_r"))
    hip_z = landmark_positions(model, x[0], L, ("pelvis",))[0, 2]
    for cam, mask in zip(rig, masks[0], strict=True):
        assert mask.shape == (cam.height, cam.width) and mask.dtype == bool
        np.testing.assert_array_equal(mask, shape_label_image(cam, meshes) >= 0)  # the crop is exact
        assert mask.sum() > 500
        for u, v in np.rint(cam.project(knees)).astype(int):  # the joints lie inside the leg shapes
            assert mask[v, u]
        above = cam.project(np.array([[*x[0, :2], hip_z + 0.3]]))[0]  # legs only: nothing above the hips
        assert not mask[: int(above[1])].any()


def test_disagreement_is_zero_for_the_own_silhouette_and_grows_when_shifted(fitting, rig, one_state):
    model, L, cones, templates = fitting
    x, path, masks = one_state
    d = silhouette_disagreement(model, cones, templates, L, rig, masks, x, path)
    assert d.shape == (1, 4)
    np.testing.assert_array_equal(d, 0.0)
    for k, cam in enumerate(rig):
        los = path[0] - np.asarray(cam.position)[:2]
        los /= np.linalg.norm(los)
        side = np.array([-los[1], los[0]])  # horizontal, across the line of sight
        moved = x.copy()
        moved[0, :2] += 0.15 * side
        e = silhouette_disagreement(model, cones, templates, L, rig, masks, moved, path)
        assert e[0, k] > 0.2
        assert np.all((e >= 0) & (e <= 1))


def test_disagreement_tells_the_leading_leg_in_oblique_views(fitting, rig, one_state):
    model, L, cones, templates = fitting
    x, path, masks = one_state
    wrong = mean_gait_start(model, L, [0.8], path, 0.2)  # the other leg leads
    e = silhouette_disagreement(model, cones, templates, L, rig, masks, wrong, path)
    assert np.all(e[0, 2:] > 0.3)  # the oblique views see the legs' depth order
    assert np.all(e[0] > 0.1)


def test_disagreement_looks_only_at_the_leg_band(fitting, rig, one_state):
    model, L, cones, templates = fitting
    x, path, masks = one_state
    with_body = []
    for cam, mask in zip(rig, masks[0], strict=True):
        m = mask.copy()
        top = cam.project(np.array([[*path[0], LEG_BAND_M + 0.1], [*path[0], 1.5]]))
        u = int(round(top[0, 0]))
        m[int(top[1, 1]) : int(top[0, 1]), u - 5 : u + 6] = True  # a trunk above the band
        with_body.append(m)
    d = silhouette_disagreement(model, cones, templates, L, rig, [with_body], x, path)
    np.testing.assert_array_equal(d, 0.0)
    # a band height reaching the trunk counts it
    e = silhouette_disagreement(model, cones, templates, L, rig, [with_body], x, path, band_m=1.6)
    assert np.all(e > 0.0)


def test_disagreement_is_nan_without_a_subject_or_outside_the_image(fitting, rig, one_state):
    model, L, cones, templates = fitting
    x, path, masks = one_state
    empty = [[np.zeros((c.height, c.width), bool) for c in rig]]
    d = silhouette_disagreement(model, cones, templates, L, rig, empty, x, path)
    assert np.all(np.isnan(d))
    # one camera's mask empty: only that one is nan
    part = [[np.zeros_like(masks[0][0]), *masks[0][1:]]]
    d = silhouette_disagreement(model, cones, templates, L, rig, part, x, path)
    assert np.isnan(d[0, 0]) and np.all(d[0, 1:] == 0.0)
    # the band far outside every image (and behind some cameras)
    far = np.array([[60.0, 0.0]])
    d = silhouette_disagreement(model, cones, templates, L, rig, masks, x, far)
    assert np.all(np.isnan(d))


# --------------------------------------------------------------------------- phase offset ψ


@pytest.mark.parametrize(("f_stride", "theta0"), [(1.0, 0.0), (0.9, 0.3)])
def test_gabor_phase_of_the_rendered_mean_gait_minus_psi_is_theta(fitting, f_stride, theta0):
    """Rendered walk at θ_t = θ0 + f·t: (φ_t − ψ)/4π = θ_t mod ½ (which leg leads φ cannot tell).

    75 frames (3 s): with 60 the Gabor centre frequency, on the 0.1 Hz grid of the padded FFT,
    is 0.05 Hz off. Near the ends the reflected padding bends the Gabor phase further in than the
    σ/2 that gabor_phase straightens (even for a pure cosine, 0.03 cycles at 5 frames from the
    end of 75): 0.05 there, 0.02 from 15 frames in.
    """
    model, L, cones, templates = fitting
    F = 75
    t = np.arange(F) / FPS
    theta = theta0 + f_stride * t
    stride = 1.3 / f_stride  # m, at 1.3 m/s
    path = np.column_stack([1.3 * (t - t.mean()), np.zeros(F)])
    cam = default_rig(path, 1, width=320, height=240)[0]  # the side view sized for the walkway
    gait = calibrate(model, L, stride, 0.1)
    x = mean_gait_start(model, L, theta, path, 0.0, *gait)
    masks = [model_mask(model, cones, templates, L, cam, s) for s in x]
    psi = spread_phase_offset(model, cones, templates, L, cam, path[F // 2], 0.0, *gait)
    assert -np.pi <= psi <= np.pi
    phase, f0 = gabor_phase(leg_spread(masks, cam, path), FPS)
    assert f0 == pytest.approx(2 * f_stride, abs=0.06)  # one spread cycle per step
    err = _wrap((phase - psi) / (4 * np.pi) - theta, 0.5)
    assert np.max(np.abs(err[5:-5])) < 0.05
    assert np.max(np.abs(err[15:-15])) < 0.02
    assert abs(np.mean(err[15:-15])) < 0.01  # ψ itself: without it the error would be ≈ 0.035


def test_psi_is_the_second_harmonic_of_the_spread(fitting, rig):
    """ψ: the spread of the model walking on the spot peaks (legs open) where 4πθ + ψ = 0 mod 2π."""
    model, L, cones, templates = fitting
    cam = rig[0]
    pos = np.array([0.2, 0.0])
    psi = spread_phase_offset(model, cones, templates, L, cam, pos, 0.0, samples=40)
    th = np.arange(80) / 80
    path = np.broadcast_to(pos, (80, 2))
    x = mean_gait_start(model, L, th, path, 0.0)
    s = leg_spread([model_mask(model, cones, templates, L, cam, v) for v in x], cam, path)
    # fit s ≈ c + a cos 4πθ + b sin 4πθ; then a cos + b sin = r cos(4πθ + ψ) with ψ = atan2(−b, a)
    A = np.column_stack([np.ones(80), np.cos(4 * np.pi * th), np.sin(4 * np.pi * th)])
    c, a, b = np.linalg.lstsq(A, s, rcond=None)[0]
    assert np.hypot(a, b) > 0.02  # m: the legs open and close
    assert abs(_wrap(psi - np.arctan2(-b, a), 2 * np.pi)) < 0.1
    # the widest opening comes shortly after each heel strike (θ = 0, ½) in the mean gait
    widest = _wrap(-psi / (4 * np.pi), 0.5)
    assert abs(widest) < 0.1


# --------------------------------------------------------------------------- choose_leading_leg


def test_choose_leading_leg_orders_by_score_nan_last():
    table = {(0.0, 0.0): 0.3, (0.5, 0.0): 0.1, (0.0, 1.0): np.nan, (0.5, 1.0): 0.2}
    calls = []

    def score(shift: float, heading: float) -> float:
        calls.append((shift, heading))
        return table[(shift, heading)]

    hyps = choose_leading_leg(score, headings=(0.0, 1.0))
    assert sorted(calls) == sorted(table)
    order = [(h.theta_shift, h.heading_offset) for h in hyps]
    assert order == [(0.5, 0.0), (0.5, 1.0), (0.0, 0.0), (0.0, 1.0)]
    assert [h.score for h in hyps[:3]] == [0.1, 0.2, 0.3] and np.isnan(hyps[3].score)
    assert all(isinstance(h, Hypothesis) for h in hyps)


def test_choose_leading_leg_default_heading_and_all_nan():
    hyps = choose_leading_leg(lambda s, h: 0.4 if s == 0.0 else 0.25)
    assert [(h.theta_shift, h.heading_offset, h.score) for h in hyps] == [(0.5, 0.0, 0.25), (0.0, 0.0, 0.4)]
    hyps = choose_leading_leg(lambda s, h: float("nan"))
    assert len(hyps) == 2 and all(np.isnan(h.score) for h in hyps)
    worse = choose_leading_leg(lambda s, h: float("nan") if s == 0.0 else 5.0)
    assert worse[0].theta_shift == 0.5 and worse[0].score == 5.0


def test_choose_leading_leg_with_the_shift_given():
    hyps = choose_leading_leg(lambda s, h: 1.0 - h, headings=(0.0, 0.5), shifts=(0.0,))
    assert [(h.theta_shift, h.heading_offset, h.score) for h in hyps] == [(0.0, 0.5, 0.5), (0.0, 0.0, 1.0)]
