"""The results folder's readers and writers (gaitfit.io.results): one of each per file."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.body import load_model
from gaitfit.errors import InputError
from gaitfit.gait.cycles import Cycles
from gaitfit.io.results import (
    read_angles_columns,
    read_angles_csv,
    read_cycles_csv,
    read_joints_csv,
    read_results_json,
    read_scores_json,
    write_angles_csv,
    write_cycles_csv,
    write_joints_csv,
    write_json,
)

LEGS = load_model("legs")


def test_angles_round_trip_in_si_and_file_units(tmp_path):
    rng = np.random.default_rng(3)
    x = rng.normal(size=(4, len(LEGS.dofs)))
    x[2] = np.nan
    write_angles_csv(tmp_path / "angles.csv", LEGS, [5, 6, 7, 8], 50.0, x, 0.1 * np.abs(x))
    back = read_angles_csv(tmp_path / "angles.csv", LEGS)
    np.testing.assert_allclose(back["x"], x, rtol=1e-15)
    assert back["frame"].tolist() == [5, 6, 7, 8] and np.isnan(back["phase"]).all()
    cols = read_angles_columns(tmp_path / "angles.csv", LEGS.dof_names)
    np.testing.assert_allclose(cols["knee_flex_l"], np.degrees(x[:, LEGS.dof_index("knee_flex_l")]))
    np.testing.assert_array_equal(cols["pelvis_tx"], x[:, 0])


def test_angles_reader_names_the_bad_row(tmp_path):
    write_angles_csv(tmp_path / "angles.csv", LEGS, [0, 1], 50.0, np.zeros((2, len(LEGS.dofs))))
    text = (tmp_path / "angles.csv").read_text().replace("\n1,", "\n1.5,", 1)
    (tmp_path / "angles.csv").write_text(text)
    with pytest.raises(InputError, match=r"angles\.csv: row 3: frame 1\.5 is not a frame number"):
        read_angles_csv(tmp_path / "angles.csv", LEGS)


def test_joints_by_name_or_every_joint(tmp_path):
    j = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    write_joints_csv(tmp_path / "joints.csv", [0, 1], 25.0, j, ("a", "b", "c"))
    every = read_joints_csv(tmp_path / "joints.csv", names=None)
    assert every["names"] == ("a", "b", "c")
    np.testing.assert_array_equal(every["joints"], j)
    np.testing.assert_array_equal(read_joints_csv(tmp_path / "joints.csv", ("c",))["joints"][:, 0], j[:, 2])
    with pytest.raises(InputError, match="missing column 'hip_l_x'"):
        read_joints_csv(tmp_path / "joints.csv")


def test_cycles_round_trip(tmp_path):
    p = np.linspace(0.0, 100.0, 5)
    mean = np.stack([p, -p], axis=1)
    sd = np.full_like(mean, 0.5)
    meas = np.full_like(mean, np.nan)
    cyc = {
        s: Cycles(s, p, [(0, 10)] * n, mean[None] * n, mean * n, sd, meas) for s, n in (("l", 2), ("r", 3))
    }
    write_cycles_csv(tmp_path / "cycles.csv", cyc, ["a", "b"])
    back = read_cycles_csv(tmp_path / "cycles.csv")
    assert back["l"].n_strides == 2 and back["r"].n_strides == 3
    np.testing.assert_array_equal(back["r"].mean["b"], -3 * p)
    assert np.isnan(back["l"].meas_sd["a"]).all()


def test_json_readers(tmp_path):
    write_json(
        tmp_path / "scores.json", {"gps_deg": {"l": np.float64(1.5), "r": np.nan}, "speed_class": "Free"}
    )
    assert read_scores_json(tmp_path / "scores.json")["gps_deg"] == {"l": 1.5, "r": None}
    (tmp_path / "fit.json").write_text("[1]")
    with pytest.raises(InputError, match=r"fit\.json: expected a JSON object, got list"):
        read_results_json(tmp_path / "fit.json")
    (tmp_path / "fit.json").write_text('{"a": NaN}')
    assert read_results_json(tmp_path / "fit.json", nonfinite_as_none=True) == {"a": None}
    (tmp_path / "scores.json").write_text('{"gvs_deg": {"knee_flex_l": "x"}}')
    with pytest.raises(InputError, match="gvs_deg.knee_flex_l must be a number"):
        read_scores_json(tmp_path / "scores.json")
