"""The LED calibration (app. G) against the synthetic truth: accuracy, σ̂ against Monte-Carlo scatter,
the one-frame-late camera, the refusals, timings.

Usage: python bench/bench_calibration.py [WORK_DIR] [--seeds 0 1 2] [--repetitions 100]

1. ``accuracy``: per seed, ``gaitfit synth-calibration`` (4 cameras, 640×480, 62 LED positions ×
   10 frames, no board) and ``gaitfit calibrate`` from the folder's rough starting cameras
   (±20 cm, ±5°, c ±5 %): per camera the position error (mm), the ω, φ, κ errors (deg), c and h
   errors (px), and the LED detections against the true projections (px); then the same folder
   with its board views (``led+board``) and without starting cameras (DLT start).
2. ``monte_carlo``: the true image points plus Gaussian noise of the measured detection σ, and the
   known coordinates plus noise of their stated σ (1 mm), adjusted ``repetitions`` times as
   ``calibrate`` does (Huber weights, then plain least squares, the image σ re-estimated); per
   parameter the ratio of the RMS of the reported σ̂ to the scatter of the estimates (1 = the σ̂
   are right).
3. ``delayed_camera``: the folder synthesised with ``--delay cam2``: the sign of F per camera.
4. ``refusals``: exit codes and messages for a camera that sees too few points, collinear points,
   and a camera that sees none (observations.csv folders derived from the truth).
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from gaitfit.calibration import PointObservations, bundle_adjust, read_points_csv
from gaitfit.camera import read_cameras


def gaitfit(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True)


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def camera_errors(got: dict, truth: dict) -> dict:
    out = {}
    for name, t in truth.items():
        g = got[name]
        dR = g.R_world_cam.T @ t.R_world_cam
        out[name] = {
            "position_mm": np.round(1000 * (g.position - t.position), 2).tolist(),
            "position_norm_mm": round(1000 * float(np.linalg.norm(g.position - t.position)), 2),
            "omega_phi_kappa_deg": np.round(_wrap_deg(np.degrees(g.rotation - t.rotation)), 4).tolist(),
            "rotation_angle_deg": round(float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))), 4),  # noqa: E501
            "c_px": round(g.c - t.c, 3),
            "h_px": np.round(g.h - t.h, 2).tolist(),
        }
    return out


def _truth_obs(folder: Path) -> dict:
    out = {}
    with open(folder / "ground_truth" / "observations.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            out[(r["point"], r["camera"])] = np.array([float(r["x_px"]), float(r["y_px"])])
    return out


def detection_errors(folder: Path, report: dict) -> dict:
    truth = _truth_obs(folder)
    # a detection within 4 px of the image edge has no true point (the synth lists those inside only)
    pairs = [(p["point"], cam, xy) for p in report["points"] for cam, xy in p["xy_px"].items()
             if (p["point"], cam) in truth]  # fmt: skip
    e = np.array([np.array(xy) - truth[(p, cam)] for p, cam, xy in pairs])
    return {"n": len(e), "mean_px": np.round(e.mean(axis=0), 4).tolist(),
            "sd_px": np.round(e.std(axis=0), 4).tolist(),
            "max_px": round(float(np.abs(e).max()), 3)}  # fmt: skip


def summary(errs: dict) -> dict:
    return {
        "max_position_mm": max(max(abs(v) for v in e["position_mm"]) for e in errs.values()),
        "max_angle_deg": max(max(abs(v) for v in e["omega_phi_kappa_deg"]) for e in errs.values()),
        "max_c_px": max(abs(e["c_px"]) for e in errs.values()),
    }


def calibrate(folder: Path, *extra: str) -> tuple[dict, float]:
    t0 = time.perf_counter()
    proc = gaitfit("calibrate", str(folder), "--force", *extra)
    if proc.returncode:
        raise SystemExit(f"calibrate {folder}: {proc.stderr}")
    return json.loads((folder / "calibration_report.json").read_text()), time.perf_counter() - t0


def bench_accuracy(work: Path, seed: int) -> dict:
    folder = work / f"led_seed{seed}"
    t0 = time.perf_counter()
    if not (folder / "points.csv").exists():
        proc = gaitfit("synth-calibration", str(folder), "--seed", str(seed), "--force")
        if proc.returncode:
            raise SystemExit(proc.stderr)
    t_synth = time.perf_counter() - t0
    truth = read_cameras(folder / "ground_truth" / "cameras.toml")
    out: dict = {"synth_s": round(t_synth, 1)}
    # LED only, from the rough starting cameras
    led = work / f"led_only_seed{seed}"
    shutil.rmtree(led, ignore_errors=True)
    led.mkdir()
    for name in ("led", "points.csv", "calibration.toml", "initial_cameras.toml", "ground_truth"):
        src = folder / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, led / name)
    doc, wall = calibrate(led)
    errs = camera_errors(read_cameras(led / "cameras.toml"), truth)
    out["led_from_rough"] = {
        "summary": summary(errs), "cameras": errs, "sigma0": doc["adjustment"]["sigma0"],
        "rms_px": doc["rms_px"], "redundancy": doc["adjustment"]["redundancy"],
        "detection": detection_errors(led, doc), "volume_error_mm": doc["volume"]["error_mm"],
        "timings_s": {k: round(v, 2) for k, v in doc["timings_s"].items()}, "wall_s": round(wall, 1),
        "sd": {c: {k: round(v["sd"], 5) for k, v in d["parameters"].items()
                   if k in ("position_y", "c", "omega")}
               for c, d in doc["cameras"].items()},
    }  # fmt: skip
    # the DLT start: no starting cameras
    (led / "initial_cameras.toml").unlink()
    doc, wall = calibrate(led)
    errs = camera_errors(read_cameras(led / "cameras.toml"), truth)
    out["led_from_control_points"] = {"summary": summary(errs), "wall_s": round(wall, 1)}
    # LED + board views in one adjustment
    doc, wall = calibrate(folder)
    errs = camera_errors(read_cameras(folder / "cameras.toml"), truth)
    out["led_plus_board"] = {"summary": summary(errs), "cameras": errs, "rms_px": doc["rms_px"],
                             "timings_s": {k: round(v, 2) for k, v in doc["timings_s"].items()},
                             "wall_s": round(wall, 1)}  # fmt: skip
    return out


def bench_monte_carlo(folder: Path, sigma_px: float, repetitions: int, seed: int = 11) -> dict:
    rng = np.random.default_rng(seed)
    truth = read_cameras(folder / "ground_truth" / "cameras.toml")
    start = read_cameras(folder / "initial_cameras.toml")
    names = list(truth)
    pts = read_points_csv(folder / "points.csv")
    with open(folder / "ground_truth" / "points.csv", newline="") as fh:
        xyz_true = {r["point"]: [float(r[f"{a}_m"]) for a in "xyz"] for r in csv.DictReader(fh)}
    X_true = np.array([xyz_true[n] for n in pts.names])
    obs_truth = _truth_obs(folder)
    ci, pi, xy = [], [], []
    for (p, cam), v in obs_truth.items():
        ci.append(names.index(cam))
        pi.append(pts.names.index(p))
        xy.append(v)
    ci, pi, xy = np.array(ci), np.array(pi), np.array(xy)
    known = pts.known_xyz
    values, sds = [], []
    t0 = time.perf_counter()
    for _ in range(repetitions):
        obs = PointObservations(ci, pi, xy + rng.normal(0, sigma_px, xy.shape))
        noisy_known = known + rng.normal(0, 0.001, known.shape)
        cams, sigma = [start[n] for n in names], 0.5
        # as calibrate: Huber weights with the image σ re-estimated, then plain least squares
        for robust in ("huber", "huber", "huber", None, None, None):
            res = bundle_adjust(cams, interior=("c", "h"), points=X_true, point_names=pts.names,
                                point_observations=obs, known_xyz=noisy_known, known_sigma_m=pts.sigma_m,
                                sigma_px=sigma, robust=robust)  # fmt: skip
            cams, sigma = res.cameras, sigma * res.adjustment.sigma0
        keys = list(res.parameters[0])
        values.append([[p[k][0] for k in keys] for p in res.parameters])
        sds.append([[np.nan if p[k][1] is None else p[k][1] for k in keys] for p in res.parameters])
    v = np.array(values)
    for i, k in enumerate(keys):
        if k in ("omega", "phi", "kappa"):
            v[..., i] = v[0:1, :, i] + _wrap_deg(v[..., i] - v[0:1, :, i])
    ratio = np.sqrt(np.mean(np.array(sds) ** 2, axis=0)) / np.std(v, axis=0, ddof=1)
    per = {k: np.round(ratio[:, i], 3).tolist() for i, k in enumerate(keys) if k != "s_y"}
    flat = np.concatenate([ratio[:, i] for i, k in enumerate(keys) if k != "s_y"])
    return {
        "repetitions": repetitions, "sigma_px": sigma_px, "ratio_sd_over_scatter": per,
        "ratio_min": round(float(flat.min()), 3), "ratio_max": round(float(flat.max()), 3),
        "ratio_median": round(float(np.median(flat)), 3),
        "within_20_percent": int(np.sum(np.abs(flat - 1) <= 0.2)), "n_ratios": int(flat.size),
        "seconds": round(time.perf_counter() - t0, 1),
    }  # fmt: skip


def bench_delay(work: Path) -> dict:
    folder = work / "led_delay_cam2"
    if not (folder / "points.csv").exists():
        proc = gaitfit("synth-calibration", str(folder), "--delay", "cam2", "--board", "none", "--force")
        if proc.returncode:
            raise SystemExit(proc.stderr)
    proc = gaitfit("calibrate", str(folder), "--force")
    doc = json.loads((folder / "calibration_report.json").read_text())
    truth = read_cameras(folder / "ground_truth" / "cameras.toml")
    errs = camera_errors(read_cameras(folder / "cameras.toml"), truth)
    return {"exit": proc.returncode,
            "sync_sign": {c: d["sync_sign"] for c, d in doc["cameras"].items()},
            "delayed": [c for c, d in doc["cameras"].items() if d["delayed"]],
            "warning_on_stderr": [ln.strip() for ln in proc.stderr.splitlines() if "frame late" in ln][:1],
            "calibration_still_correct": summary(errs)}  # fmt: skip


def bench_refusals(work: Path, source: Path) -> dict:
    truth_obs = _truth_obs(source)
    pts = read_points_csv(source / "points.csv")
    cases = {
        "too_few_points": lambda p, c: c != "cam1" or p in pts.names[:4],
        "collinear": lambda p, c: c != "cam3" or (p.startswith("grid_") and p.endswith("_1")),
        "camera_sees_none": lambda p, c: c != "cam2",
    }
    out = {}
    for name, keep in cases.items():
        folder = work / f"refuse_{name}"
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir()
        for f in ("points.csv", "calibration.toml", "initial_cameras.toml"):
            shutil.copy(source / f, folder / f)
        with open(folder / "observations.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["point", "camera", "x_px", "y_px"])
            for (p, c), v in truth_obs.items():
                if keep(p, c):
                    w.writerow([p, c, v[0], v[1]])
        proc = gaitfit("calibrate", str(folder))
        out[name] = {"exit": proc.returncode, "message": proc.stderr.strip().splitlines()[-1],
                     "cameras_toml_written": (folder / "cameras.toml").exists()}  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("work", nargs="?", default="bench-calibration")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--repetitions", type=int, default=100)
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    out: dict = {"machine": {"python": platform.python_version(), "cpus": __import__("os").cpu_count()}}
    out["accuracy"] = {f"seed{s}": bench_accuracy(work, s) for s in args.seeds}
    first = work / f"led_seed{args.seeds[0]}"
    sd = float(np.mean(out["accuracy"][f"seed{args.seeds[0]}"]["led_from_rough"]["detection"]["sd_px"]))
    out["monte_carlo"] = bench_monte_carlo(first, sd, args.repetitions)
    out["delayed_camera"] = bench_delay(work)
    out["refusals"] = bench_refusals(work, first)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
