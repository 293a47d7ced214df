"""Options of the segment lengths estimated in the motion model's sequence adjustment."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import lengths_from_height, load_model
from gaitfit.errors import InputError
from gaitfit.fit.contour_model import FittingModel
from gaitfit.pipeline.motion_fit import MotionModelOptions, initial_motion
from gaitfit.pipeline.motion_stage import run_motion_model
from gaitfit.synth import mean_gait


def test_length_options_are_checked():
    assert MotionModelOptions(estimate_lengths=["thigh", "shank"]).estimate_lengths == ("thigh", "shank")
    with pytest.raises(InputError, match="estimate-lengths"):
        MotionModelOptions(estimate_lengths=("thigh", "thigh"))
    with pytest.raises(InputError, match="length prior"):
        MotionModelOptions(length_prior_sd_rel=0.0)
    model = load_model("legs_cones")
    lengths = lengths_from_height(model, 1.75)
    x = np.zeros((40, len(model.dofs)))
    with pytest.raises(InputError, match="no length 'arm'"):
        options = MotionModelOptions(estimate_lengths=("arm",))
        run_motion_model(None, FittingModel(model, [], [], lengths), x, 25.0, options, 1.0)


def test_initial_motion_with_lengths():
    model = load_model("legs_cones")
    x = mean_gait(60, 25.0).x
    opts = MotionModelOptions(harmonics=3)
    layout, v0, _ = initial_motion(x, 25.0, model.dof_names, opts, [("thigh", 0.43), ("shank", 0.42)])
    assert layout.shared == ("thigh", "shank")
    np.testing.assert_array_equal(layout.shared_values(v0), [0.43, 0.42])
    plain, w0, _ = initial_motion(x, 25.0, model.dof_names, opts)
    np.testing.assert_allclose(layout.states(v0), plain.states(w0))
    Z = layout.frame_states(v0)
    assert Z.shape == (60, len(model.dofs) + 2)
