"""The contour rows of a frame (6.10): one block with the camera as each row's group."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import lengths_from_height, load_model
from gaitfit.errors import InputError
from gaitfit.estimation import contour_rows
from gaitfit.fit.contour_model import ContourPoints, FittingModel, contours_in_cameras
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


def test_blocks_take_columns_skip_points_without_outline_and_reject_bad_normals() -> None:
    """The compiled rows against contour_rows on hand-made points: take, nan points, bad input."""
    rng = np.random.default_rng(5)
    M, n_par = 9, 7
    p, dp = rng.normal(100.0, 20.0, (M, 2)), rng.normal(0.0, 50.0, (M, 2, n_par))
    p[[1, 6]] = np.nan  # no outline at this state
    cp = ContourPoints(("a",), p, np.zeros((M, 2)), dp, np.zeros((M, 3)), np.zeros(M, int),
                       np.zeros(M, int), np.zeros(M), np.ones(M, bool))  # fmt: skip
    index = np.array([0, 1, 2, 5, 6, 8])
    targets, normals = p[index] + rng.normal(0.0, 2.0, (6, 2)), rng.normal(0.0, 3.0, (6, 2))
    targets[3] = np.nan  # no edge found (contour_rows skips the row)
    targets[0], normals[0], dp[:, :, 3] = p[0], [-0.6, -0.8], 0.0  # zero rows: +0 as the einsum's
    o = ContourObservations(index, targets, normals, M, 6)
    take, cols = np.array([0, 2, 3, 6]), np.array([10, 11, 12, 13])
    (block,) = contour_blocks([cp, cp], [o, o], 0.7, cols, take)
    ok = np.isfinite(p[index]).all(axis=1)
    own = contour_rows(p[index][ok], dp[index][ok][..., take], targets[ok], normals[ok], 0.7, cols)
    assert own.n_rows == 3
    for got, want in ((block.r, np.tile(own.r, 2)), (block.J, np.tile(own.J, (2, 1)))):
        assert got.tobytes() == want.tobytes()  # bit for bit, the signs of zeros too
    assert block.r[0] == 0.0 and not np.signbit(block.r[0])
    np.testing.assert_array_equal(block.group, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(block.sigma, 0.7)
    np.testing.assert_array_equal(block.cols, cols)
    (skipped,) = contour_blocks([cp], [o], np.inf, cols, take)
    assert skipped.n_rows == 0
    bad = ContourObservations(index, targets, np.where(np.arange(6)[:, None] == 2, 0.0, normals), M, 6)
    with pytest.raises(InputError, match="normals must be finite and non-zero"):
        contour_blocks([cp], [bad], 0.7, cols, take)
    with pytest.raises(InputError, match="sigma must be > 0"):
        contour_blocks([cp], [o], 0.0, cols, take)
    only_nan = ContourObservations(np.array([1, 6]), targets[:2], normals[:2], M, 2)
    assert contour_blocks([cp], [only_nan], 0.7, cols, take) == []
    assert contour_blocks([cp], [only_nan], 0.0, cols, take) == []  # no row, so no σ to check
    outside = ContourObservations(np.array([0, M]), targets[:2], normals[:2], M, 2)
    with pytest.raises(IndexError, match="camera 0: a correspondence index outside its 9"):
        contour_blocks([cp], [outside], 0.7, cols, take)
    with pytest.raises(ValueError, match="zip"):  # one set of correspondences per camera
        contour_blocks([cp, cp], [o], 0.7, cols, take)
