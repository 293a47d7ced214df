"""Length columns of a frame's rows (the motion model with segment lengths as unknowns)."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.estimation.numdiff import check_jacobian
from gaitfit.fit.contour_model import FittingModel
from gaitfit.fit.contour_rows import frame_rows
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.correspondences import correspondences
from gaitfit.fit.keypoints import FIT_JOINTS
from gaitfit.render.labels import shape_label_image
from gaitfit.shape import cones_from_model, templates_from_model
from gaitfit.shape.fitting_mesh import shape_meshes
from gaitfit.synth import default_rig, mean_gait

HEIGHT = 1.75
NAMES = ("hip_half_width", "thigh", "shank", "ankle_height")


@pytest.fixture(scope="module")
def scene():  # noqa: ANN201
    model = load_model("legs_cones")
    lengths = lengths_from_height(model, HEIGHT)
    cams = default_rig(np.array([[-1.5, 0.0], [1.5, 0.0]]), 4, width=320, height=240)
    x = mean_gait(25, 25.0).x[5].copy()  # one sole point clearly lowest: the floor row does not switch
    x[model.dof_index("pelvis_tx")] = 0.0
    cones = cones_from_model(model, lengths, HEIGHT)
    templates = templates_from_model(model, HEIGHT)
    # masks of a subject with other lengths, so that the rows' residuals are not zero
    true_lengths = lengths.copy()
    true_lengths[model.length_index("thigh")] += 0.02
    true_lengths[model.length_index("shank")] -= 0.015
    meshes = shape_meshes(model, cones, x, true_lengths, templates=templates)
    masks = [shape_label_image(cam, meshes) >= 0 for cam in cams]
    settings = ContourFitSettings(floor_sd_m=0.003)
    obs = correspondences(FittingModel(model, cones, templates, lengths), cams, masks, x, settings)
    # keypoints: the landmarks of the true subject, projected
    w = landmark_positions(model, x, true_lengths, FIT_JOINTS)
    xy = np.stack([cam.project(w) for cam in cams])
    kp = (xy, np.full(xy.shape[:2], 0.9))
    return model, lengths, cams, x, cones, templates, obs, settings, kp


def _dense(blocks, u):  # noqa: ANN001, ANN202
    r = np.concatenate([b.r for b in blocks])
    J = np.zeros((r.size, u))
    i = 0
    for b in blocks:
        J[i : i + b.r.size][:, b.cols] = b.J
        i += b.r.size
    return r, J


@pytest.mark.parametrize("names", [NAMES, ("thigh", "shank")])
def test_length_columns_against_central_differences(scene, names) -> None:  # noqa: ANN001
    model, lengths, cams, x, cones, templates, obs, settings, kp = scene
    n = len(model.dofs)
    li = [model.length_index(nm) for nm in names]
    u = n + len(names)

    def rows(z: np.ndarray) -> list:
        L = lengths.copy()
        L[li] = z[n:]
        fitting = FittingModel(model, cones, templates, L)
        return frame_rows(fitting, cams, z[:n], obs, settings, kp, length_names=names)

    z = np.concatenate([x, lengths[li]])
    blocks = rows(z)
    kinds = {b.kind for b in blocks}
    assert {"contour", "point2d", "floor"} <= kinds
    r, J = _dense(blocks, u)
    assert np.abs(r).max() > 0.5  # the lengths are wrong: residuals of pixels
    # r = observed − model, so ∂r/∂z = −J
    err = check_jacobian(lambda v: -_dense(rows(v), u)[0], lambda v: _dense(rows(v), u)[1], z)
    assert err < 1e-6
    assert np.abs(J[:, n:]).max(axis=0).min() > 0.1  # every length moves the rows
    # the DOF columns are the rows without lengths
    plain = frame_rows(FittingModel(model, cones, templates, lengths), cams, x, obs, settings, kp)
    r0, J0 = _dense(plain, n)
    np.testing.assert_allclose(r0, r)
    np.testing.assert_allclose(J0, J[:, :n], atol=1e-12)


def test_unknown_length_name(scene) -> None:  # noqa: ANN001
    model, lengths, cams, x, cones, templates, obs, settings, kp = scene
    with pytest.raises(ValueError, match="unknown length 'arm'"):
        fitting = FittingModel(model, cones, templates, lengths)
        frame_rows(fitting, cams, x, obs, settings, length_names=("arm",))
