"""The automatic initialisation on a rendered scene (ch. 9, fig. 9.2): masks and heads → starting states.

The masks are the fitting model's own silhouettes at the true states of a mean gait (no
segmentation); the fitting model has no head, so the head observations are the projections of a
head above the pelvis (centre at 0.93 of the body height, top at the body height).
"""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import lengths_from_height, load_model
from gaitfit.body.mean_gait import fourier_curve, mean_gait_coefficients
from gaitfit.errors import MeasurementError
from gaitfit.init import HeadObservation
from gaitfit.init.auto import AutoStart, automatic_start, frame_ranges
from gaitfit.init.start import model_mask
from gaitfit.shape import cones_from_model, templates_from_model
from gaitfit.synth import default_rig, mean_gait

HEIGHT = 1.75
FPS = 25.0
F = 50
CADENCE = 110.0  # steps/min: mean_gait's default at 1.75 m
ABSENT = HeadObservation(False, np.full(2, np.nan), np.full(2, np.nan), 0, float("nan"))


def _truth_theta(model, x):  # noqa: ANN001, ANN202
    """Strides since the right heel strike of a mean gait without variation.

    Its right phase grows at the stride frequency cadence/120 from an unknown start; the right
    knee flexion (not touched by the feet's floor clamp) is the series at that phase.
    """
    c = mean_gait_coefficients()["dofs"]["knee_flex"]
    ramp = CADENCE / 120.0 * np.arange(x.shape[0]) / FPS
    knee = np.degrees(x[:, model.dof_index("knee_flex_r")])
    grid = np.arange(4000) / 4000
    rms = [np.sqrt(np.mean((fourier_curve(c, ramp + g) - knee) ** 2)) for g in grid]
    i = int(np.argmin(rms))
    assert rms[i] < 0.1  # degrees: it is the series
    return ramp + grid[i]


def _scene(direction: int, seed: int, hide: tuple[int, ...] = ()):  # noqa: ANN202
    """Model, cameras, masks [f][k], heads [f][k], true states and θ; cameras ``hide`` lose the
    subject in the second half of the frames."""
    model = load_model("legs_cones")
    walk = mean_gait(F, FPS, seed=seed, variation=0.0, direction=direction, height_m=HEIGHT)
    x = walk.x
    L = lengths_from_height(model, HEIGHT)
    np.testing.assert_allclose(walk.lengths, L)  # the fitting model's lengths: "legs" and "legs_cones" agree
    cones, templates = cones_from_model(model, L, HEIGHT), templates_from_model(model, HEIGHT)
    path = x[:, :2]
    cams = default_rig(path, 4, width=320, height=240)
    masks, heads = [], []
    for f in range(F):
        mrow, hrow = [], []
        for k, cam in enumerate(cams):
            if k in hide and f >= F // 2:
                mrow.append(np.zeros((cam.height, cam.width), bool))
                hrow.append(ABSENT)
                continue
            mrow.append(model_mask(model, cones, templates, L, cam, x[f]))
            centre, top = cam.project(np.array([[*path[f], 0.93 * HEIGHT], [*path[f], HEIGHT]]))
            hrow.append(HeadObservation(True, centre, top, 15, 0.9))
        masks.append(mrow)
        heads.append(hrow)
    return model, cams, masks, heads, x, _truth_theta(model, x)


def _run(scene, **kw) -> AutoStart:  # noqa: ANN001
    model, cams, masks, heads, _, _ = scene
    return automatic_start(model, cams, lambda f, k: masks[f][k], heads, FPS, **kw)


# (direction, seed): with these seeds the Gabor phase's θ needs no shift in one walk and half a
# stride in the other, so both outcomes of the leading-leg test are exercised
WALKS = {1: 3, -1: 0}


@pytest.fixture(scope="module")
def runs():  # noqa: ANN201
    out = {}
    for direction, seed in WALKS.items():
        scene = _scene(direction, seed)
        out[direction] = (scene, _run(scene, height_m=HEIGHT))
    return out


@pytest.fixture(params=list(WALKS), ids=["towards+x", "towards-x"])
def walked(request, runs):  # noqa: ANN001, ANN201
    return (request.param, *runs[request.param])


def test_both_leading_legs_are_exercised(runs):
    shifts = {res.summary["leading_leg"]["theta_shift"] for _, res in runs.values()}
    assert shifts == {0.0, 0.5}, "choose other seeds in WALKS: each hypothesis must win once"


def test_theta_is_the_gait_phase_of_every_frame(walked):
    _, scene, res = walked
    theta_true = scene[5]
    assert res.theta.shape == (F,)
    err = (res.theta - theta_true + 0.5) % 1.0 - 0.5  # cycles; the wrong leg would be ±0.5
    assert np.max(np.abs(err)) < 0.08
    assert np.max(np.abs(err[12:-12])) < 0.025  # away from the Gabor filter's ends
    assert np.all(np.diff(res.theta) > 0)
    assert res.cadence_steps_per_min == pytest.approx(CADENCE, rel=0.03)


def test_the_other_leg_leading_disagrees_clearly(walked):
    _, _, res = walked
    best, other = res.hypotheses
    lead = res.summary["leading_leg"]
    assert {best.theta_shift, other.theta_shift} == {0.0, 0.5}
    assert lead["theta_shift"] == best.theta_shift
    assert lead["disagreement_best"] == best.score < other.score == lead["disagreement_other"]
    assert lead["relative_margin"] > 0.2
    assert lead["relative_margin"] == pytest.approx((other.score - best.score) / best.score)
    assert len(lead["test_frames"]) >= 2 and all(0 <= f < F for f in lead["test_frames"])


def test_heading_track_and_states(walked):
    direction, scene, res = walked
    model, cams, _, _, x_true, _ = scene
    want = 0.0 if direction > 0 else np.pi
    err = np.degrees((res.heading - want + np.pi) % (2 * np.pi) - np.pi)
    assert np.max(np.abs(err)) < 3.0
    assert abs((res.summary["heading_start_deg"] - np.degrees(want) + 180) % 360 - 180) < 3.0
    assert res.summary["cameras_per_frame"] == [4] * F
    assert res.summary["frames_not_seen"] == {}
    assert res.summary["frames_seeing_the_head"] == {c.name: F for c in cams}
    assert res.summary["phase_camera"] in ("cam0", "cam1")  # a side view
    assert res.height_m == HEIGHT and res.summary["body_height_m"]["source"] == "trial.toml"
    np.testing.assert_allclose(res.lengths, lengths_from_height(model, HEIGHT))
    # the starting states: on the track, and the legs near the true ones
    assert res.x.shape == x_true.shape
    np.testing.assert_allclose(res.x[:, :2], res.track.path)
    np.testing.assert_allclose(res.track.path, x_true[:, :2], atol=0.05)
    joints = [model.dof_index(f"{j}_{s}") for j in ("hip_flex", "knee_flex") for s in "lr"]
    assert np.sqrt(np.mean((res.x[:, joints] - x_true[:, joints]) ** 2)) < np.radians(10.0)
    stride = res.summary["stride_length_start_m"]
    assert stride == pytest.approx(1.3 / (CADENCE / 120.0), rel=0.05)  # speed / stride frequency


def test_subject_lost_by_two_cameras_in_the_second_half():
    hide = (1, 3)
    scene = _scene(1, WALKS[1], hide)
    res = _run(scene)  # the height from the head track
    cams = scene[1]
    want = {cams[k].name: f"{F // 2}–{F - 1}" for k in hide}
    assert res.summary["frames_not_seen"] == want
    assert res.summary["cameras_per_frame"] == [4] * (F // 2) + [2] * (F - F // 2)
    assert res.summary["frames_seeing_the_head"] == {c.name: F // 2 if k in hide else F
                                                     for k, c in enumerate(cams)}  # fmt: skip
    assert not res.track.seen[F // 2 :, list(hide)].any() and res.track.seen[: F // 2].all()
    assert res.phase_camera == 0 and res.summary["phase_camera"] == "cam0"
    assert res.summary["body_height_m"]["source"] == "head track"
    assert res.height_m == pytest.approx(HEIGHT, abs=0.01)
    err = (res.theta - scene[5] + 0.5) % 1.0 - 0.5
    assert np.max(np.abs(err)) < 0.08
    assert res.summary["leading_leg"]["relative_margin"] > 0.2
    assert np.all(np.isfinite(res.x))


def test_the_given_gait_phase_is_kept_and_checked(runs, caplog):
    scene, auto = runs[1]
    truth = scene[5]
    res = _run(scene, height_m=HEIGHT, theta=truth)
    np.testing.assert_array_equal(res.theta, truth)
    assert res.summary["leading_leg"]["decided_by"] == "the given gait phase"
    assert res.summary["leading_leg"]["relative_margin"] > 0.2
    assert res.cadence_steps_per_min == pytest.approx(CADENCE, rel=1e-6)
    assert np.sqrt(np.mean((res.x - auto.x) ** 2)) < 0.05  # the same start as from the Gabor phase
    # the wrong leg given: kept, but the silhouettes say so
    with caplog.at_level("WARNING", logger="gaitfit.init.auto"):
        wrong = _run(scene, height_m=HEIGHT, theta=truth + 0.5)
    np.testing.assert_array_equal(wrong.theta, truth + 0.5)
    assert wrong.summary["leading_leg"]["relative_margin"] < -0.2
    assert "fits the silhouettes worse" in caplog.text
    with pytest.raises(ValueError, match="theta: expected 50 values"):
        _run(scene, height_m=HEIGHT, theta=truth[:-1])


def test_no_head_anywhere_is_a_measurement_error():
    cams = default_rig(np.array([[-1.5, 0.0], [1.5, 0.0]]), 2, width=320, height=240)
    empty = np.zeros((240, 320), bool)
    why = (r"head is seen by two cameras in 0 of 10 frames: no path of the subject "
           r"\(frames with a head per camera: cam0 0, cam1 0; is someone walking")  # fmt: skip
    with pytest.raises(MeasurementError, match=why):
        automatic_start(load_model("legs_cones"), cams, lambda f, k: empty, [[ABSENT, ABSENT]] * 10, FPS)


def test_frame_ranges():
    assert frame_ranges(np.array([3, 4, 5, 9])) == "3–5, 9"
    assert frame_ranges(np.array([3, 4, 5, 6, 7, 12])) == "3–7, 12"
    assert frame_ranges(np.array([0])) == "0"
    assert frame_ranges(np.array([1, 3, 5])) == "1, 3, 5"
    assert frame_ranges(np.array([], dtype=int)) == ""
