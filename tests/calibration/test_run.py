"""``gaitfit calibrate`` on LED folders with measured image points: results, report, and every refusal."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaitfit.calibration import CalibrateOptions, run_calibrate
from gaitfit.camera import Camera, read_cameras, write_cameras_toml
from gaitfit.errors import InputError, MeasurementError


def _rig() -> list[Camera]:
    target = np.array([0.0, 0.0, 0.9])
    spots = [(0.0, -5.0), (0.0, 5.0), (4.0, 3.0), (-4.0, -3.0)]
    return [
        Camera.looking_at(f"cam{k}", [x, y, 1.0], target, 800.0, 640, 480) for k, (x, y) in enumerate(spots)
    ]


def _make_folder(root: Path, seed: int = 0, keep=None, rough: bool = True) -> tuple[list[Camera], np.ndarray]:
    """An LED calibration folder with observations.csv; ``keep(camera, point_index, xyz)`` filters."""
    rng = np.random.default_rng(seed)
    cams = _rig()
    gx, gy = np.meshgrid(np.arange(-1.5, 1.51, 0.5), [-1.5, -0.75, 0.0, 0.75, 1.5])
    floor = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    high = np.array([[x, 0.0, z] for x in (-1.0, 0.0, 1.0) for z in (0.5, 1.0, 1.5)])
    tie = np.c_[rng.uniform(-1.5, 1.5, 12), rng.uniform(-1.5, 1.5, 12), rng.uniform(0.1, 1.9, 12)]
    X = np.vstack([floor, high, tie])
    kinds = ["control"] * (len(floor) + len(high)) + ["tie"] * len(tie)
    root.mkdir(parents=True, exist_ok=True)
    with (root / "points.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["point", "kind", "x_m", "y_m", "z_m"])
        for j, (x, k) in enumerate(zip(X, kinds, strict=True)):
            w.writerow([f"P{j:02d}", k] + ([f"{v:.4f}" for v in x] if k == "control" else ["", "", ""]))
    with (root / "observations.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["point", "camera", "x_px", "y_px"])
        for c in cams:
            p = c.project(X)
            ok = c.in_front(X) & (p[:, 0] >= 0) & (p[:, 0] <= 639) & (p[:, 1] >= 0) & (p[:, 1] <= 479)
            for j in np.flatnonzero(ok):
                if keep is None or keep(c.name, j, X[j]):
                    q = p[j] + rng.normal(0, 0.1, 2)
                    w.writerow([f"P{j:02d}", c.name, f"{q[0]:.4f}", f"{q[1]:.4f}"])
    (root / "calibration.toml").write_text('[calibration]\ncameras = ["cam0", "cam1", "cam2", "cam3"]\n'
                                           "sigma_px = 0.1\n")  # fmt: skip
    if rough:
        start = {
            c.name: c.replace(position=c.position + rng.uniform(-0.2, 0.2, 3),
                              rotation=c.rotation + np.radians(rng.uniform(-5, 5, 3)))
            for c in cams
        }  # fmt: skip
        write_cameras_toml(root / "initial_cameras.toml", start)
    return cams, X


def test_led_calibration_writes_cameras_and_reports(tmp_path):
    cams, X = _make_folder(tmp_path / "calib")
    doc = run_calibrate(tmp_path / "calib")
    got = read_cameras(tmp_path / "calib" / "cameras.toml")
    for truth in cams:
        assert np.abs(got[truth.name].position - truth.position).max() < 0.005
        assert abs(got[truth.name].c - truth.c) < 1.0
    on_disk = json.loads((tmp_path / "calib" / "calibration_report.json").read_text())
    assert on_disk["kind"] == "led"
    adj = on_disk["adjustment"]
    assert adj["redundancy"] == adj["n_observations"] - adj["n_unknowns"]  # (G.1)
    # 44 control points × 3 known coordinates + 2 rows per image point; 4 × (6 + 3) + 56 × 3 unknowns
    n_image = sum(c["n_points"] for c in on_disk["cameras"].values())
    assert adj["n_observations"] == 2 * n_image + 44 * 3 and adj["n_unknowns"] == 4 * 9 + 56 * 3
    for cam in on_disk["cameras"].values():
        assert 0.05 < cam["rms_px"] < 0.2
        assert cam["parameters"]["c"]["sd"] > 0
    assert 0 < on_disk["volume"]["error_mm"]["median"] < on_disk["volume"]["error_mm"]["max"] < 10
    html = (tmp_path / "calib" / "calibration_report.html").read_text()
    assert "cam3" in html
    assert doc["rms_px"] == pytest.approx(on_disk["rms_px"])


def test_existing_calibration_needs_force(tmp_path):
    _make_folder(tmp_path / "c")
    run_calibrate(tmp_path / "c")
    before = (tmp_path / "c" / "cameras.toml").read_bytes()
    proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", "calibrate", str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 2
    assert "cameras.toml: exists; use --force" in proc.stderr
    assert (tmp_path / "c" / "cameras.toml").read_bytes() == before
    run_calibrate(tmp_path / "c", options=CalibrateOptions(force=True))


def test_a_forced_calibration_that_fails_while_writing_leaves_the_old_three_files(tmp_path, monkeypatch):
    """cameras.toml and its two reports are swapped in as one unit: never a new report beside old cameras."""
    import gaitfit.calibration.run as run

    _make_folder(tmp_path / "c")
    run_calibrate(tmp_path / "c")
    names = ("cameras.toml", "calibration_report.json", "calibration_report.html")
    before = {n: (tmp_path / "c" / n).read_bytes() for n in names}

    def broken(path, cameras):  # noqa: ANN001 - the disk fills up while the last file is written
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(run, "write_cameras_toml", broken)
    with pytest.raises(OSError, match="No space left"):
        run_calibrate(tmp_path / "c", options=CalibrateOptions(force=True, sigma_px=0.2))
    assert {n: (tmp_path / "c" / n).read_bytes() for n in names} == before
    assert not [p.name for p in (tmp_path / "c").iterdir() if p.name.startswith(".gaitfit-")]


def _refused(folder: Path, match: str) -> None:
    with pytest.raises(MeasurementError, match=match):
        run_calibrate(folder)
    for name in ("cameras.toml", "calibration_report.json", "calibration_report.html"):
        assert not (folder / name).exists()


def test_a_camera_that_sees_no_point(tmp_path):
    _make_folder(tmp_path / "c", keep=lambda cam, j, x: cam != "cam2")
    _refused(tmp_path / "c", "cam2 sees none of the 56 LED positions")


def test_a_camera_that_sees_too_few_points(tmp_path):
    _make_folder(tmp_path / "c", keep=lambda cam, j, x: cam != "cam1" or j < 4)
    _refused(tmp_path / "c", "cam1 sees only 4 of the 56 LED positions; its 9 unknowns need at least 6")


def test_a_camera_whose_points_are_collinear(tmp_path):
    _make_folder(tmp_path / "c", keep=lambda cam, j, x: cam != "cam3" or (abs(x[1]) < 1e-9 and x[2] == 0))
    _refused(tmp_path / "c", "cam3: its 7 points lie on a line")


def test_collinear_points_via_the_cli_is_exit_1(tmp_path):
    _make_folder(tmp_path / "c", keep=lambda cam, j, x: cam != "cam3" or (abs(x[1]) < 1e-9 and x[2] == 0))
    proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", "calibrate", str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1].startswith("gaitfit: error: cam3: its 7 points lie on a line")
    assert not (tmp_path / "c" / "cameras.toml").exists()


def test_without_control_points_the_world_frame_is_not_fixed(tmp_path):
    _make_folder(tmp_path / "c")
    rows = (tmp_path / "c" / "points.csv").read_text().splitlines()
    out = [rows[0]] + [",".join([r.split(",")[0], "tie", "", "", ""]) for r in rows[1:4]]
    out += [",".join([r.split(",")[0], "tie", "", "", ""]) for r in rows[4:]]
    (tmp_path / "c" / "points.csv").write_text("\n".join(out) + "\n")
    _refused(tmp_path / "c", "the world frame is not fixed")


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ("P99,fixed,0,0,0", "row 58: kind must be one of control, planimetric, height, tie, got 'fixed'"),
        ("P99,control,0,0,", "row 58: a control point needs z_m"),
        ("P99,tie,1,,", "row 58: a tie point has no known x_m; leave it empty"),
        ("P00,tie,,,", "row 58: point 'P00' appears twice"),
        ("P99,height,,,high", "row 58: z_m must be a number, got 'high'"),
    ],
)
def test_bad_points_file_names_the_row(tmp_path, row, message):
    _make_folder(tmp_path / "c")
    with (tmp_path / "c" / "points.csv").open("a") as f:
        f.write(row + "\n")
    with pytest.raises(InputError, match=message):
        run_calibrate(tmp_path / "c")
    assert not (tmp_path / "c" / "cameras.toml").exists()


def test_an_empty_folder_says_what_is_missing(tmp_path):
    with pytest.raises(InputError, match="nothing to calibrate from"):
        run_calibrate(tmp_path)


def test_a_tie_point_seen_by_one_camera_is_left_out_not_a_rank_defect(tmp_path):
    cams, X = _make_folder(tmp_path / "c", keep=lambda cam, j, x: j != 50 or cam == "cam0")
    doc = run_calibrate(tmp_path / "c")
    p50 = next(p for p in doc["points"] if p["point"] == "P50")
    assert not p50["used"] and p50["xyz_m"] is None
    got = read_cameras(tmp_path / "c" / "cameras.toml")
    assert all(np.abs(got[c.name].position - c.position).max() < 0.005 for c in cams)


def test_a_false_detection_is_left_out_and_reported(tmp_path):
    cams, X = _make_folder(tmp_path / "c")
    path = tmp_path / "c" / "observations.csv"
    rows = path.read_text().splitlines()
    i = next(k for k, r in enumerate(rows) if r.startswith("P10,cam1,"))
    rows[i] = "P10,cam1,100.0,100.0"  # a reflection far from the LED
    path.write_text("\n".join(rows) + "\n")
    doc = run_calibrate(tmp_path / "c")
    assert any(w.startswith("cam1: the LED at P10 is left out") for w in doc["warnings"])
    assert any(w.startswith("cam1: the LED at P10") for w in doc["cameras"]["cam1"]["warnings"])
    assert "cam1" not in next(p for p in doc["points"] if p["point"] == "P10")["residuals_px"]
    got = read_cameras(tmp_path / "c" / "cameras.toml")
    assert np.abs(got["cam1"].position - cams[1].position).max() < 0.005
    assert 0.7 < doc["adjustment"]["sigma0"] < 1.3  # plain least squares after the outlier went


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[calibration]\nsigma_px = "x"\n', "sigma_px must be a number > 0, got 'x'"),
        ("[calibration]\nsigma_px = -1\n", "sigma_px must be a number > 0, got -1"),
        ('[calibration]\ncameras = "cam0"\n', "cameras must be a list of camera names"),
        ("[calibration]\ninterior = 5\n", "interior must be a list of parameter names"),
        ('[calibration]\ninterior = ["c", "f"]\n', "unknown interior parameter 'f'"),
        ("[calibraton]\nsigma_px = 0.1\n", "unknown table or key 'calibraton'"),
        ("[calibration]\norigin_frame = -2\n", "origin_frame must be a frame number"),
    ],
)
def test_bad_calibration_toml_is_exit_2_naming_the_file(tmp_path, text, message):
    _make_folder(tmp_path / "c")
    (tmp_path / "c" / "calibration.toml").write_text(text)
    with pytest.raises(InputError, match=message) as info:
        run_calibrate(tmp_path / "c")
    assert str(tmp_path / "c" / "calibration.toml") in str(info.value)
    assert not (tmp_path / "c" / "cameras.toml").exists()


def test_bad_options_are_refused_before_any_work(tmp_path):
    _make_folder(tmp_path / "c")
    with pytest.raises(InputError, match="--interior: unknown interior parameter 'q'"):
        run_calibrate(tmp_path / "c", options=CalibrateOptions(interior=("c", "q")))
    with pytest.raises(InputError, match="--sigma-px must be > 0"):
        run_calibrate(tmp_path / "c", options=CalibrateOptions(sigma_px=0.0))
    with pytest.raises(InputError, match="--origin-frame applies to board calibrations only"):
        run_calibrate(tmp_path / "c", options=CalibrateOptions(origin_frame=3))
    with pytest.raises(InputError, match="the folder for --out does not exist"):
        run_calibrate(tmp_path / "c", tmp_path / "missing" / "cameras.toml")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda rows: rows + [rows[1]], "appears twice"),
        (lambda rows: [rows[0] + ",extra"] + [r + ",1" for r in rows[1:]], "unknown column 'extra'"),
        (lambda rows: rows[:1], "no measurements"),
    ],
)
def test_bad_observations_file(tmp_path, edit, message):
    _make_folder(tmp_path / "c")
    path = tmp_path / "c" / "observations.csv"
    path.write_text("\n".join(edit(path.read_text().splitlines())) + "\n")
    with pytest.raises(InputError, match=message):
        run_calibrate(tmp_path / "c")


@pytest.mark.parametrize(
    ("cell", "why"),
    [
        ("9" * 23, f"last_frame '{'9' * 23}' is out of range for a frame number"),
        ("5.5", "last_frame must be an integer, got '5.5'"),
        ("-3", "frames 0–-3: need 0 ≤ first_frame < last_frame"),
    ],
)
def test_bad_frame_numbers_in_points_csv(tmp_path, cell, why):
    from gaitfit.calibration.points import read_points_csv

    p = tmp_path / "points.csv"
    p.write_text("point,kind,first_frame,last_frame,x_m,y_m,z_m\n"
                 f"a,control,0,{cell},0,0,0\nb,control,6,11,1,0,0\n")  # fmt: skip
    with pytest.raises(InputError) as exc:
        read_points_csv(p)
    assert str(exc.value) == f"{p}: row 2: {why}"
