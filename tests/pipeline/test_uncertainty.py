"""fit.json's segment lengths: the contour model's own length error in the σ̂ it reports."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import lengths_from_height, load_model
from gaitfit.fit.model_error import length_model_error_sd
from gaitfit.pipeline.uncertainty import reported_lengths


def test_only_lengths_the_contours_estimate_get_the_model_error():
    legs = load_model("legs")
    lengths = lengths_from_height(legs, 1.75)
    sd = np.full(len(lengths), 0.003)
    source = {nm: "body height" for nm in legs.length_names}
    source.update(thigh="shape fit", shank="sequence adjustment", hip_half_width="keypoint fit")
    out = reported_lengths(legs, lengths, sd, source)
    floor = dict(zip(legs.length_names, length_model_error_sd(legs), strict=True))
    assert out["thigh"]["sd"] == pytest.approx(np.hypot(0.003, floor["thigh"]), abs=1e-12)
    assert out["shank"]["sd"] == pytest.approx(np.hypot(0.003, floor["shank"]), abs=1e-12)
    assert out["thigh"]["model_error_sd"] == floor["thigh"] > 0.01
    # the keypoint fit has its own error model; body-height lengths carry what they were given
    assert out["hip_half_width"] == {"value": lengths[legs.length_index("hip_half_width")], "sd": 0.003,
                                     "estimated_in": "keypoint fit"}  # fmt: skip
    assert out["foot"]["sd"] == 0.003 and "model_error_sd" not in out["foot"]
    assert all(out[nm]["value"] == lengths[i] for i, nm in enumerate(legs.length_names))
