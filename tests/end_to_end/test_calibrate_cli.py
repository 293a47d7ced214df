"""``gaitfit synth-calibration`` → ``gaitfit calibrate`` end to end, on small synthetic folders (app. G).

Every command runs as a user runs it (``python -m gaitfit.cli``). The LED folders are 320×240 (the
default rig then stands about twice as far away as at 640×480, so the cameras' distance along
their optical axes is the weakest parameter: σ̂ ≈ 10–15 mm). The board folder is 640×480: at
320×240 the 7×5 ChArUco board's marker cells are ~1.3 px wide and the two side cameras never
detect it. observations.csv folders are covered by tests/calibration/test_run.py.

The bounds below were measured on this machine (2 cores) over repeated runs, with the videos
written at x264 crf 18 and at crf 12 (synth-calibration's default moved from 18 to 12); each
comment gives the measured figures (crf 18 / crf 12) and the margin. The figures scattered
between runs while x264 ran one thread per core and a half (its output depends on its thread
count); it now runs one thread, so a folder is the same bytes in every run for a given x264 build
(tests/synth/test_determinism.py), and the margins cover other builds.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from gaitfit.calibration.led import detect_led
from gaitfit.calibration.points import read_points_csv
from gaitfit.camera import Camera, read_cameras, write_cameras_toml
from gaitfit.image.camera_stream import open_stream
from gaitfit.synth.scene import default_rig

OUTPUTS = ("cameras.toml", "calibration_report.json", "calibration_report.html")
LED_320 = ("--board", "none", "--width", "320", "--height", "240", "--seed", "3")
LED_RADIUS_PX = 4.0  # synth-calibration draws the LED spot while its centre is within 4 px outside the image


def gaitfit(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True, timeout=600
    )


def _words(text: str) -> str:
    """Rich wraps log lines at 80 columns on a pipe: compare text with whitespace collapsed."""
    return " ".join(text.split())


@dataclass(frozen=True)
class Run:
    folder: Path
    proc: subprocess.CompletedProcess

    @property
    def report(self) -> dict:
        return json.loads((self.folder / "calibration_report.json").read_text())


def _synth(out: Path, *args: str) -> subprocess.CompletedProcess:
    proc = gaitfit("synth-calibration", str(out), *args)
    assert proc.returncode == 0, proc.stderr
    return proc


def _calibrate(folder: Path, *args: str) -> Run:
    return Run(folder, gaitfit("calibrate", str(folder), *args))


def _copy(src: Path, dst: Path, names: tuple[str, ...]) -> Path:
    dst.mkdir(parents=True)
    for name in names:
        (shutil.copytree if (src / name).is_dir() else shutil.copy2)(src / name, dst / name)
    return dst


# ------------------------------------------------------------------------------------- geometry
def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _pose_error(T_got: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Rotation angle (deg) and translation difference (mm) between two 4×4 poses."""
    dt = T_got[:3, 3] - T_true[:3, 3]
    return _angle_deg(T_got[:3, :3].T @ T_true[:3, :3]), 1000.0 * float(np.linalg.norm(dt))


def _relative(cams: dict[str, Camera], ref: str) -> dict[str, np.ndarray]:
    """T_ref⁻¹·T_cam: each camera in the frame of camera ``ref``."""
    inv = np.linalg.inv(cams[ref].T_world_cam)
    return {name: inv @ cam.T_world_cam for name, cam in cams.items()}


@dataclass(frozen=True)
class CameraErrors:
    position_mm: dict[str, np.ndarray]  # got − truth per coordinate
    position_sd_mm: dict[str, np.ndarray]  # the report's σ̂
    rotation_deg: dict[str, float]
    c_px: dict[str, float]
    h_px: dict[str, float]  # max over hx, hy

    @property
    def max_position_mm(self) -> float:
        return max(float(np.abs(e).max()) for e in self.position_mm.values())

    @property
    def max_position_sd(self) -> float:
        """The largest |error| / σ̂ over all position coordinates."""
        return max(float((np.abs(e) / self.position_sd_mm[c]).max()) for c, e in self.position_mm.items())


def _errors(run: Run) -> CameraErrors:
    got = read_cameras(run.folder / "cameras.toml")
    truth = read_cameras(run.folder / "ground_truth" / "cameras.toml")
    assert list(got) == list(truth)
    sd = run.report["cameras"]
    return CameraErrors(
        {n: 1000.0 * (got[n].position - t.position) for n, t in truth.items()},
        {n: 1000.0 * np.array([sd[n]["parameters"][f"position_{a}"]["sd"] for a in "xyz"]) for n in sd},
        {n: _angle_deg(got[n].R_world_cam.T @ t.R_world_cam) for n, t in truth.items()},
        {n: abs(got[n].c - t.c) for n, t in truth.items()},
        {n: float(np.abs(got[n].h - t.h).max()) for n, t in truth.items()},
    )


def _assert_led_accuracy(run: Run) -> CameraErrors:
    """The bounds of a 320×240 LED calibration of the default rig (seed 3, 62 positions).

    Measured (fpp 4 and 6, with and without --delay; 12 runs at crf 18, 6 at crf 12): σ̂ of the
    positions ≤ 14.4 / 10.8 mm (the distance along the optical axis; the other coordinates 1–5 mm);
    position errors ≤ 10.2 / 5.8 mm and ≤ 1.2 / 0.8 σ̂ without phantom detections, and at crf 18
    ≤ 27.3 mm and ≤ 2.0 σ̂ with one (the bug of test_a_position_out_of_view_is_too_weak); rotation
    ≤ 0.20 / 0.10°; c ≤ 2.25 / 0.46 px; h ≤ 1.99 / 1.25 px. Bounds: σ̂ ≤ 20 mm, each coordinate
    within 3 σ̂ + 1 mm and 35 mm, 0.3°, c and h 3 px. A calibration that stayed at the rough start is
    up to 20 cm, 5° and 5 % (40 px) off.
    """
    e = _errors(run)
    assert max(float(s.max()) for s in e.position_sd_mm.values()) <= 20.0, e.position_sd_mm
    for cam, d in e.position_mm.items():
        assert np.all(np.abs(d) <= 3.0 * e.position_sd_mm[cam] + 1.0), (cam, d, e.position_sd_mm[cam])
    assert e.max_position_mm <= 35.0, e.position_mm
    assert max(e.rotation_deg.values()) <= 0.3, e.rotation_deg
    assert max(e.c_px.values()) <= 3.0 and max(e.h_px.values()) <= 3.0, (e.c_px, e.h_px)
    return e


# --------------------------------------------------------------------------------- ground truth
def _truth_observations(folder: Path) -> dict[tuple[str, str], np.ndarray]:
    with open(folder / "ground_truth" / "observations.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {(r["point"], r["camera"]): np.array([float(r["x_px"]), float(r["y_px"])]) for r in rows}


def _truth_points(folder: Path) -> dict[str, np.ndarray]:
    with open(folder / "ground_truth" / "points.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {r["point"]: np.array([float(r[k]) for k in ("x_m", "y_m", "z_m")]) for r in rows}


def _drawn(folder: Path) -> dict[tuple[str, str], np.ndarray]:
    """(point, camera) → true image point, for every LED position whose spot is in the camera's video."""
    out = {}
    for name, cam in read_cameras(folder / "ground_truth" / "cameras.toml").items():
        for point, xyz in _truth_points(folder).items():
            p, r = cam.project(xyz[None])[0], LED_RADIUS_PX
            inside = -r <= p[0] <= cam.width - 1 + r and -r <= p[1] <= cam.height - 1 + r
            if inside and cam.in_front(xyz[None])[0]:
                out[(point, name)] = p
    return out


@dataclass(frozen=True)
class Detections:
    inside: dict[tuple[str, str], float]  # error (px) of the points of observations.csv
    clipped: dict[tuple[str, str], float]  # error of the spots cut by the border (within 3 px of the truth)
    phantoms: dict[tuple[str, str], float]  # detections more than 3 px from the truth, or of no spot at all
    missed: list[tuple[str, str]]  # points of observations.csv not detected


def _classify(folder: Path, doc: dict) -> Detections:
    truth, drawn = _truth_observations(folder), _drawn(folder)
    got = {(p["point"], cam): np.array(xy) for p in doc["points"] for cam, xy in p["xy_px"].items()}
    inside, clipped, phantoms = {}, {}, {}
    for key, xy in got.items():
        e = float(np.linalg.norm(xy - drawn[key])) if key in drawn else math.inf
        (phantoms if e > 3.0 else inside if key in truth else clipped)[key] = e
    return Detections(inside, clipped, phantoms, sorted(set(truth) - set(got)))


def _known_rows(folder: Path) -> int:
    per_kind = {"control": 3, "planimetric": 2, "height": 1, "tie": 0}
    with open(folder / "points.csv", newline="") as fh:
        return sum(per_kind[r["kind"]] for r in csv.DictReader(fh))


def _n_points(folder: Path) -> int:
    with open(folder / "points.csv", newline="") as fh:
        return sum(1 for _ in csv.DictReader(fh))


# ------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def led(tmp_path_factory) -> Run:
    """A 320×240 LED folder (no board), calibrated from its rough initial_cameras.toml."""
    folder = tmp_path_factory.mktemp("cal") / "led"
    _synth(folder, *LED_320, "--frames-per-point", "6")
    return _calibrate(folder)


# ----------------------------------------------------------------------------------------- LED
def test_led_videos_end_to_end(led):
    folder = led.folder
    assert led.proc.returncode == 0, led.proc.stderr
    out = led.proc.stdout
    assert f"cameras: {(folder / 'cameras.toml').resolve()}" in out
    assert f"report: {(folder / 'calibration_report.html').resolve()}" in out
    assert all((folder / name).is_file() for name in OUTPUTS)
    doc = led.report
    assert doc["kind"] == "led" and doc["output"] == str((folder / "cameras.toml").resolve())
    adj = doc["adjustment"]
    assert adj["status"] == "converged" and adj["rank_defect"] == 0
    # (G.1): r = n − u, with n = 2 per image point + the known coordinates and u = 4 × (6 + c hx hy)
    # + 3 per LED position
    n_image = sum(c["n_points"] for c in doc["cameras"].values())
    assert adj["n_observations"] == 2 * n_image + _known_rows(folder)
    assert adj["n_unknowns"] == 4 * 9 + 3 * _n_points(folder)
    assert adj["redundancy"] == adj["n_observations"] - adj["n_unknowns"] > 0
    assert f"redundancy {adj['redundancy']} (n {adj['n_observations']} − u {adj['n_unknowns']})" in out

    start = read_cameras(folder / "initial_cameras.toml")
    truth = read_cameras(folder / "ground_truth" / "cameras.toml")
    # the start really is rough (±20 cm, ±5°): the worst camera is well over 5 cm off
    assert max(np.abs(start[n].position - t.position).max() for n, t in truth.items()) > 0.05
    _assert_led_accuracy(led)

    # the detections against the true image points (ground_truth/observations.csv: the points 4 px or
    # more inside the image): all found; measured 0.097–0.112 / 0.052 px RMS, max ≤ 0.35 / 0.13 px
    det = _classify(folder, doc)
    assert not det.missed, det.missed
    err = np.array(list(det.inside.values()))
    assert np.sqrt(np.mean(err**2)) < 0.2 and err.max() < 0.6, (np.sqrt(np.mean(err**2)), err.max())
    # a spot cut by the image border (centre less than 4 px inside) is biased inwards: ≤ 1.13 / 0.06 px
    assert all(e < 1.5 for e in det.clipped.values()), det.clipped

    # per-point residual RMS over the real detections (phantoms left out, see
    # test_a_position_out_of_view_is_too_weak): measured median 0.06–0.08 / 0.03 px, max ≤ 0.50 /
    # 0.07 px (a point with a clipped spot) → 0.15 and 0.8 px
    real = det.inside.keys() | det.clipped.keys()
    rms = []
    for p in doc["points"]:
        r = np.array([v for cam, v in p["residuals_px"].items() if (p["point"], cam) in real])
        rms.append(float(np.sqrt(np.mean(np.sum(r**2, axis=1)))))
    assert np.median(rms) < 0.15 and max(rms) < 0.8, (np.median(rms), max(rms))


def test_a_position_out_of_view_is_too_weak(led):
    """A position whose spot is nowhere in a camera's video is not seen, and its peak is noise (< 8×)."""
    doc = led.report
    drawn = _drawn(led.folder)
    assert not _classify(led.folder, doc).phantoms
    for p in doc["points"]:
        for cam in doc["cameras"]:
            if (p["point"], cam) not in drawn:
                assert p["not_seen_by"][cam].startswith("too weak"), (p["point"], cam, p["not_seen_by"][cam])


def test_without_initial_cameras_the_start_comes_from_the_control_points(led, tmp_path):
    folder = _copy(led.folder, tmp_path / "dlt", ("led", "points.csv", "calibration.toml", "ground_truth"))
    run = _calibrate(folder)
    phantoms = _classify(led.folder, led.report).phantoms  # the same videos, so the same detections
    if run.proc.returncode and phantoms:
        # crf 18, 1 of 4 runs: a phantom at a control point (the bug of
        # test_a_position_out_of_view_is_too_weak) throws the DLT start of that camera off (no outlier
        # rejection), and the tie points triangulated from it (the bug of
        # test_a_tie_point_from_a_rough_start) end anywhere: "the calibration is undetermined (rank
        # defect 5): height_1: x y; tie_05: x y z; …"
        pytest.xfail(f"phantom detections {sorted(phantoms)}: {run.proc.stderr.strip().splitlines()[-1]}")
    assert run.proc.returncode == 0, run.proc.stderr
    _assert_led_accuracy(run)
    # the same detections from another start end in the same minimum: measured ≤ 2e-5 mm and ≤ 2e-6 px
    # between the two → 0.01 mm, 0.001 px
    a, b = read_cameras(led.folder / "cameras.toml"), read_cameras(folder / "cameras.toml")
    for name in a:
        assert np.abs(a[name].position - b[name].position).max() < 1e-5, name
        assert abs(a[name].c - b[name].c) < 1e-3 and np.abs(a[name].h - b[name].h).max() < 1e-3, name


def test_rough_cameras_below_their_floor_are_refused(led, tmp_path):
    """--initial poses in a checkerboard's frame (z into the floor): refused before any work."""
    from gaitfit.camera import write_cameras_toml
    from gaitfit.camera.checks import TURN_Z_DOWN_TO_UP, rotate_world

    folder = _copy(led.folder, tmp_path / "down", ("led", "points.csv", "calibration.toml"))
    rough = read_cameras(led.folder / "initial_cameras.toml")
    down = rotate_world(list(rough.values()), TURN_Z_DOWN_TO_UP)
    write_cameras_toml(tmp_path / "down.toml", {c.name: c for c in down})
    run = _calibrate(folder, "--initial", str(tmp_path / "down.toml"))
    assert run.proc.returncode == 2, run.proc.stderr
    line = run.proc.stderr.strip().splitlines()[-1]
    assert f"{tmp_path / 'down.toml'}: every camera sits below the floor" in line and "turn the world" in line
    assert not (folder / "cameras.toml").exists()


def test_a_camera_one_frame_late(tmp_path):
    folder = tmp_path / "delay"
    _synth(folder, *LED_320, "--frames-per-point", "4", "--delay", "cam2")
    run = _calibrate(folder)
    assert run.proc.returncode == 0, run.proc.stderr
    cams = run.report["cameras"]
    assert cams["cam2"]["delayed"] is True and cams["cam2"]["sync_sign"] == -1
    for name in ("cam0", "cam1", "cam3"):
        assert cams[name]["delayed"] is False and cams[name]["sync_sign"] == 1, name
    assert any(w.startswith("cam2:") and "runs one frame late" in w for w in run.report["warnings"])
    assert "cam2: the LED's band-pass response has the other sign" in _words(run.proc.stderr)
    assert "this camera runs one frame late (or early)" in _words(run.proc.stderr)
    late = [ln.strip() for ln in run.proc.stdout.splitlines() if "runs one frame late" in ln]
    assert len(late) == 1 and late[0].startswith("cam2:"), run.proc.stdout
    # the LED stands still, so the late camera is calibrated as well as the others (same bounds)
    _assert_led_accuracy(run)


def test_a_camera_that_sees_no_led_position(tmp_path):
    path = np.c_[np.linspace(-1.5, 1.5, 31), np.zeros(31)]
    rig = {c.name: c for c in default_rig(path, 4, width=320, height=240)}
    c2 = rig["cam2"]
    aim = np.r_[2 * c2.position[:2], 0.9]  # the walkway centre (0, 0, 0.9) turned by 180° about z
    rig["cam2"] = Camera.looking_at("cam2", c2.position, aim, -c2.c, c2.width, c2.height)
    write_cameras_toml(tmp_path / "rig.toml", rig)
    folder = tmp_path / "away"
    # 6 frames per position: with 4 at crf 18 the turned-away camera had phantoms in 4 of 4 runs
    synth = _synth(folder, "--rig", str(tmp_path / "rig.toml"), "--board", "none", "--frames-per-point", "6",
                   "--seed", "3")  # fmt: skip
    n = _n_points(folder)
    assert f"cam2 sees only 0 of the {n} LED positions" in _words(synth.stderr)
    run = _calibrate(folder)
    assert run.proc.returncode == 1, run.proc.stdout
    assert "Traceback" not in run.proc.stderr
    errors = [ln for ln in run.proc.stderr.splitlines() if ln.startswith("gaitfit: error:")]
    assert len(errors) == 1 and errors[0] == run.proc.stderr.strip().splitlines()[-1]
    for name in OUTPUTS:
        assert not (folder / name).exists(), name
    # the detector on cam2's video alone: a phantom detection (the bug of
    # test_a_position_out_of_view_is_too_weak; crf 18: 1 of 6 runs) makes cam2 "see" a position, and its
    # triangulation from the rough cameras then ends anywhere (one run: "cam0: its 62 points lie on
    # a line (396871179.69 m long …)", another: "cam2 sees only 1 of the 62 LED positions")
    points = read_points_csv(folder / "points.csv")
    stream = open_stream("cam2", folder / "led" / "cam2.mp4")
    seen = detect_led("cam2", stream.iter_frames(0, stream.n_frames), points.positions()).seen
    if seen.any():
        pytest.xfail(f"phantom LED detections in the turned-away camera ({int(seen.sum())}): {errors[0]}")
    assert errors[0].startswith(f"gaitfit: error: cam2 sees none of the {n} LED positions"), errors[0]


def test_existing_calibration_needs_force(led, tmp_path):
    folder = tmp_path / "again"
    shutil.copytree(led.folder, folder)
    before = {name: (folder / name).read_bytes() for name in OUTPUTS}
    mtimes = {name: (folder / name).stat().st_mtime_ns for name in OUTPUTS}
    run = _calibrate(folder)
    assert run.proc.returncode == 2
    assert "cameras.toml: exists; use --force to replace it" in run.proc.stderr
    assert {name: (folder / name).read_bytes() for name in OUTPUTS} == before
    run = _calibrate(folder, "--force")
    assert run.proc.returncode == 0, run.proc.stderr
    assert all((folder / name).stat().st_mtime_ns > mtimes[name] for name in OUTPUTS)
    new = json.loads((folder / "calibration_report.json").read_text())
    assert new["timings_s"] != json.loads(before["calibration_report.json"])["timings_s"]
    assert new["input"] == str(folder.resolve())
    # the same videos give the same cameras
    a, b = read_cameras(led.folder / "cameras.toml"), read_cameras(folder / "cameras.toml")
    assert all(np.abs(a[n].position - b[n].position).max() < 1e-6 for n in a)


def test_a_tie_point_from_a_rough_start(tmp_path):
    """Seed 0 at 320×240: tie_05 triangulated with the rough cameras starts behind two of them.

    The tie points now start from the cameras adjusted to the control points first. Only 2 frames
    per position here, so the bounds are σ̂-relative (measured: rotation ≤ 0.45°, positions within
    1.5 σ̂); what matters is a clean solution: no rank defect, no point 100 m away, no 250 px
    residuals.
    """
    folder = tmp_path / "seed0"
    _synth(folder, "--board", "none", "--width", "320", "--height", "240", "--seed", "0",
           "--frames-per-point", "2")  # fmt: skip
    run = _calibrate(folder)
    assert run.proc.returncode == 0, run.proc.stderr
    e = _errors(run)
    for cam, d in e.position_mm.items():
        assert np.all(np.abs(d) <= 3.0 * e.position_sd_mm[cam] + 1.0), (cam, d, e.position_sd_mm[cam])
    assert max(e.rotation_deg.values()) <= 0.8, e.rotation_deg
    tie = next(p for p in run.report["points"] if p["point"] == "tie_05")
    assert tie["used"] and tie["rms_px"] < 1.0 and abs(tie["xyz_m"][1]) < 2.0, tie
