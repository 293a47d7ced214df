"""The contour model's own error floor: values per DOF, units of the states."""

from __future__ import annotations

import numpy as np

from gaitfit.body import load_model
from gaitfit.fit.model_error import MODEL_ERROR_SD, length_model_error_sd, model_error_sd


def test_floor_per_dof_in_the_states_units():
    legs = load_model("legs")
    sd = model_error_sd(legs)
    assert sd.shape == (len(legs.dofs),)
    by_name = dict(zip(legs.dof_names, sd, strict=True))
    for side in "lr":
        for joint in ("hip_flex", "hip_add", "knee_flex", "ankle_flex"):
            assert by_name[f"{joint}_{side}"] == np.radians(MODEL_ERROR_SD[joint])
    assert by_name["pelvis_rz"] == np.radians(0.5)
    assert by_name["pelvis_tx"] == 0.003  # m
    # the height: the part of the segment lengths' error the camera jackknife does not hold
    assert by_name["pelvis_tz"] == 0.006  # m
    assert by_name["pelvis_ty"] == 0.0  # the side-to-side position gets none


def test_length_floor_only_for_the_lengths_the_contours_estimate():
    legs = load_model("legs")
    sd = dict(zip(legs.length_names, length_model_error_sd(legs), strict=True))
    assert sd["hip_half_width"] == 0.002 and sd["thigh"] == 0.014 and sd["shank"] == 0.018  # m
    assert sd["foot"] == 0.0 and sd["ankle_height"] == 0.0  # from body height


def test_the_fitting_model_has_the_same_floor():
    # analyze fits legs_cones; its DOFs are the legs model's
    cones, legs = load_model("legs_cones"), load_model("legs")
    np.testing.assert_array_equal(model_error_sd(cones), model_error_sd(legs))
