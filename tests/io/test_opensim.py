"""OpenSim exports: .mot (Storage format) and joint-centre .trc, read back by us and by OpenSim."""

from __future__ import annotations

import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.io.mocap import read_trc_joints
from gaitfit.io.opensim import read_mot, write_joints_trc, write_mot
from gaitfit.io.results import JOINT_NAMES
from gaitfit.io.trc import read_trc, trc_to_z_up

try:
    import opensim
except ImportError:  # the OpenSim Python package is optional (pip install opensim)
    opensim = None
else:
    opensim.Logger.removeFileSink()  # OpenSim would otherwise write opensim.log into the cwd
    opensim.Logger.setLevelString("warn")

needs_opensim = pytest.mark.skipif(
    opensim is None, reason="the 'opensim' Python package is not installed (pip install opensim)"
)

FPS = 50.0


def _columns(rng, n):
    cols = {
        "pelvis_tx": np.linspace(0, 1.3, n),
        "pelvis_tz": rng.uniform(0.9, 1.0, n),
        "hip_flex_l": rng.uniform(-20, 40, n),
        "knee_flex_l": rng.uniform(0, 70, n),
    }
    cols["knee_flex_l"][2] = np.nan
    return cols


def _joints(rng, n):
    j = rng.uniform(-2, 2, (n, len(JOINT_NAMES), 3))
    j[3, 1] = np.nan
    return j


def test_mot_roundtrip(tmp_path):
    cols = _columns(np.random.default_rng(0), 9)
    t = np.arange(9) / FPS
    path = write_mot(tmp_path / "trial.mot", t, cols)
    text = path.read_text()
    assert text.startswith("gaitfit\nversion=1\nnRows=9\nnColumns=5\ninDegrees=yes\nendheader\n")
    assert text.splitlines()[6] == "time\tpelvis_tx\tpelvis_tz\thip_flex_l\tknee_flex_l"
    m = read_mot(path)
    assert m.name == "gaitfit" and m.in_degrees and m.header["nRows"] == "9"
    assert list(m.columns) == list(cols)
    np.testing.assert_allclose(m.time_s, t, atol=1e-9)
    for k, v in cols.items():
        np.testing.assert_allclose(m.columns[k], v, rtol=1e-11, atol=1e-12, equal_nan=True)
    assert np.isnan(m.columns["knee_flex_l"][2])
    m2 = read_mot(write_mot(tmp_path / "rad.mot", t, cols, in_degrees=False, name="walk"))
    assert m2.name == "walk" and not m2.in_degrees


def test_read_mot_opensim_variants(tmp_path):
    p = tmp_path / "ik.mot"
    p.write_text(
        "Coordinates\nversion=1\nnRows=2\nnColumns=3\ninDegrees=no\n\nUnits are S.I. units\n"
        "DataType=double\nOpenSimVersion=4.5\nendheader\n"
        "time      knee_angle_r   ankle_angle_r\n 0.00 0.1 -0.2\n 0.01 NaN 0.3\n"
    )
    m = read_mot(p)
    assert m.name == "Coordinates" and not m.in_degrees and m.header["OpenSimVersion"] == "4.5"
    np.testing.assert_allclose(m.columns["knee_angle_r"], [0.1, np.nan], equal_nan=True)
    np.testing.assert_allclose(m.time_s, [0.0, 0.01])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name\nversion=1\ntime\ta\n0\t1\n", "no 'endheader'"),
        ("name\nendheader\nframe\ta\n0\t1\n", "first column must be 'time'"),
        ("name\nendheader\ntime\ta\n0\t1\t2\n", "line 4 has 3 values"),
        ("name\nendheader\ntime\ta\n0\tabc\n", "line 4: not a number"),
        ("name\nnRows=5\nendheader\ntime\ta\n0\t1\n", "5 rows"),
        ("name\nendheader\n", "no column labels"),
    ],
)
def test_read_mot_errors(tmp_path, text, match):
    p = tmp_path / "bad.mot"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as exc:
        read_mot(p)
    assert "bad.mot" in str(exc.value)


def test_read_mot_missing(tmp_path):
    with pytest.raises(InputError, match="nope.mot: cannot read"):
        read_mot(tmp_path / "nope.mot")


def test_write_mot_errors(tmp_path):
    t = np.arange(3) / FPS
    with pytest.raises(InputError, match="columns\\['a'\\]"):
        write_mot(tmp_path / "x.mot", t, {"a": np.zeros(4)})
    with pytest.raises(InputError, match="columns"):
        write_mot(tmp_path / "x.mot", t, {"a b": np.zeros(3)})
    with pytest.raises(InputError, match="columns"):
        write_mot(tmp_path / "x.mot", t, {"time": np.zeros(3)})
    with pytest.raises(InputError, match="time_s"):
        write_mot(tmp_path / "x.mot", t[::-1], {"a": np.zeros(3)})
    with pytest.raises(InputError, match="name"):
        write_mot(tmp_path / "x.mot", t, {"a": np.zeros(3)}, name="a=b")
    assert list(tmp_path.iterdir()) == []


def test_joints_trc_roundtrip(tmp_path):
    j = _joints(np.random.default_rng(1), 6)
    path = write_joints_trc(tmp_path / "trial.trc", j, JOINT_NAMES, FPS, first_frame=20)
    trc = read_trc(path)
    assert trc.markers == JOINT_NAMES and trc.units == "m" and trc.rate_hz == FPS
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(21, 27))  # 1-based
    np.testing.assert_allclose(trc.time_s, np.arange(20, 26) / FPS)  # time = frame / fps
    np.testing.assert_allclose(trc.points[0, 0], j[0, 0, [1, 2, 0]], atol=1e-6)  # Y up: (y, z, x)
    np.testing.assert_allclose(trc_to_z_up(trc.points), j, atol=1e-6, equal_nan=True)
    # our motion-capture reader finds the joints by name (hip_l → left hip …)
    jt = read_trc_joints(path)
    np.testing.assert_allclose(jt.points, trc.points, equal_nan=True)
    with pytest.raises(InputError, match="joints"):
        write_joints_trc(tmp_path / "x.trc", j[0], JOINT_NAMES, FPS)
    with pytest.raises(InputError, match="fps"):
        write_joints_trc(tmp_path / "x.trc", j, JOINT_NAMES, -1.0)


@needs_opensim
def test_opensim_reads_mot(tmp_path):
    cols = _columns(np.random.default_rng(2), 7)
    t = np.arange(7) / FPS
    path = write_mot(tmp_path / "trial.mot", t, cols)
    table = opensim.TimeSeriesTable(str(path))
    assert list(table.getColumnLabels()) == list(cols)
    assert table.getNumRows() == 7
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    np.testing.assert_allclose(list(table.getIndependentColumn()), t, atol=1e-9)
    for k, v in cols.items():
        np.testing.assert_allclose(table.getDependentColumn(k).to_numpy(), v, rtol=1e-11, equal_nan=True)
    # the legacy Storage class (the GUI's Load Motion) reads a file without NaN completely …
    full = {k: np.nan_to_num(v) for k, v in cols.items()}
    storage = opensim.Storage(str(write_mot(tmp_path / "full.mot", t, full)))
    assert storage.getSize() == 7 and storage.isInDegrees()
    values = opensim.ArrayDouble()
    storage.getDataColumn("hip_flex_l", values)
    got = [values.get(i) for i in range(values.getSize())]
    np.testing.assert_allclose(got, full["hip_flex_l"], rtol=1e-11)
    # … but stops at the first NaN: the reason write_exports leaves such rows out of trial.mot
    assert opensim.Storage(str(path)).getSize() < 7


@needs_opensim
def test_opensim_reads_trc(tmp_path):
    j = _joints(np.random.default_rng(3), 5)
    path = write_joints_trc(tmp_path / "trial.trc", j, JOINT_NAMES, FPS, first_frame=0)
    table = opensim.TimeSeriesTableVec3(str(path))  # read through OpenSim's TRCFileAdapter
    assert list(table.getColumnLabels()) == list(JOINT_NAMES)
    assert table.getTableMetaDataAsString("Units") == "m"
    assert table.getTableMetaDataAsString("DataRate") == "50"
    np.testing.assert_allclose(list(table.getIndependentColumn()), np.arange(5) / FPS, atol=1e-12)
    flat = table.flatten()  # keep a reference: a temporary SWIG table would be freed under us
    xyz = flat.getMatrix().to_numpy().reshape(5, len(JOINT_NAMES), 3)
    np.testing.assert_allclose(trc_to_z_up(xyz), j, atol=1e-6, equal_nan=True)
