"""The contour rows of a frame (6.10): one block with the camera as each row's group."""

from __future__ import annotations

import numpy as np

from gaitfit.body import lengths_from_height, load_model
from gaitfit.estimation import contour_rows
from gaitfit.fit.contour_model import FittingModel, contours_in_cameras
from gaitfit.fit.contour_rows import contour_blocks
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.fit.correspondences import ContourObservations, correspondences
from gaitfit.render.labels import shape_label_image
from gaitfit.shape import cones_from_model, templates_from_model
from gaitfit.shape.fitting_mesh import shape_meshes
from gaitfit.synth import default_rig, mean_gait


def test_one_block_holds_every_cameras_rows_in_order() -> None:
    model = load_model("legs_cones")
    lengths = lengths_from_height(model, 1.75)
    cams = default_rig(np.array([[-1.5, 0.0], [1.5, 0.0]]), 4, width=320, height=240)
    x = mean_gait(25, 25.0).x[7].copy()
    x[model.dof_index("pelvis_tx")] = 0.0
    cones, templates = cones_from_model(model, lengths, 1.75), templates_from_model(model, 1.75)
    fitting = FittingModel(model, cones, templates, lengths)
    masks = [shape_label_image(cam, shape_meshes(model, cones, x, lengths * 1.03, templates=templates)) >= 0
             for cam in cams]  # fmt: skip
    settings = ContourFitSettings()
    obs = correspondences(fitting, cams, masks, x, settings)
    obs[2] = ContourObservations(obs[2].index[:0], obs[2].targets[:0], obs[2].normals[:0], obs[2].n_points, 0)
    _, projected = contours_in_cameras(fitting, cams, x, settings)
    cols = np.arange(len(model.dofs))
    (block,) = contour_blocks(projected, obs, settings.sigma_px, cols)
    assert block.kind == "contour" and set(np.unique(block.group)) == {0, 1, 3}
    for k in (0, 1, 3):  # the rows of each camera, as that camera's own block
        cp, o = projected[k], obs[k]
        own = contour_rows(cp.p[o.index], cp.dp_dx[o.index], o.targets, o.normals, settings.sigma_px, cols)
        rows = block.group == k
        assert rows.sum() == own.n_rows > 0
        np.testing.assert_array_equal(block.r[rows], own.r)
        np.testing.assert_array_equal(block.J[rows], own.J)
    assert np.all(np.diff(block.group) >= 0)
    none = [ContourObservations(o.index[:0], o.targets[:0], o.normals[:0], o.n_points, 0) for o in obs]
    assert contour_blocks(projected, none, settings.sigma_px, cols) == []
