"""Accuracy and honest σ̂ over rigs a lab can have: the default rig, the UU rig, generated rigs.

Usage: python bench/bench_rigs.py [WORK_DIR] [--rigs default uu uu_real gen] [--generated N]
                                  [--motions mean c3d] [--frames F] [--fps R] [--keep]

Per rig × motion: ``gaitfit synth`` renders the trial (H.264, as a lab's videos are), ``gaitfit
analyze`` measures it fully automatically (``--init auto``, motion model, no keypoints, no
truth), and the results are compared with the synthetic truth:

- per DOF: RMSE, mean bias (deg, mm), ±3σ̂ coverage (share of frames whose |error| ≤ 3σ̂) and
  RMS(σ̂)/RMSE (≈ 1 when the bands are as wide as the errors; ≫ 1 too wide, ≪ 1 too narrow);
- the gait events: matched within 10 frames, the largest |Δframe|, the unmatched;
- σ̂0, the frames fitted, the warnings fit.json carries, the wall time.

Rigs:

- ``default``: the synthetic default (4 cameras 640×480, 1 m high, 3.5–4.5 m away);
- ``uu``: ``multicam/uu_4cam`` of the shared data (4 cameras 644×486 in the corners of a room,
  4–5 m away, 1.7–2.1 m high, wide-angle lenses), its world turned 180° about x so that z is up
  (its calibration's z axis points into the floor), in the synthetic room;
- ``uu_real``: the same, the walker composited onto the rig's own empty-scene videos
  (``--backgrounds .../{cam}/background.avi``);
- ``uu_two``, ``uu_two_real``: two of the UU rig's cameras only (a rig that cannot reach the
  bounds: its σ̂ must say so, and fit.json warn, naming the cause);
- ``gen-KK``: generated rigs spanning real labs (:func:`generated_rig`): 4–8 cameras 0.8–3 m high,
  3–7 m from the walkway, looking down up to 30°, 640×480 to 1920×1080, wide lenses with barrel
  distortion, and in some rigs a camera that loses the feet or sees only half the walkway.

Motions: ``mean`` (the normative mean gait), ``c3d`` (``mocap/test_small.c3d``, 50 Hz),
``cmu`` (``mocap/cmu_02_01``). Output: JSON on stdout, one entry per rig × motion, and a summary
(how many runs meet the targets of issue 17: hip/knee flexion and hip adduction ≤ 2.5°, ankle ≤ 3°,
pelvis ≤ 20 mm, ±3σ̂ coverage ≥ 0.90 on every DOF, events ≤ 1 frame).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("GAITFIT_SHARED_DATA", REPO.parent / "shared" / "data"))
UU = SHARED / "multicam" / "uu_4cam"
RESOLUTIONS = ((640, 480), (800, 600), (1280, 720), (1920, 1080))
TWO = ("cam1", "cam2")  # the UU rig's cameras of ``uu_two``: two neighbouring corners


def _two_x(cam):  # noqa: ANN001, ANN202 - a Camera
    return cam.replace(width=2 * cam.width, height=2 * cam.height, c=2 * cam.c, h=2 * np.asarray(cam.h))


def _at_1m(cam):  # noqa: ANN001, ANN202
    from gaitfit.camera import Camera

    axis = cam.R_world_cam @ np.array([0.0, 0.0, 1.0])
    pos = np.array([cam.position[0], cam.position[1], 1.0])
    target = pos + 4.0 * np.array([axis[0], axis[1], 0.0]) / np.hypot(axis[0], axis[1]) + [0, 0, -0.1]
    return Camera.looking_at(cam.name, pos, target, -cam.c, cam.width, cam.height, distortion=cam.distortion)


#: The UU rig with one factor replaced by its ideal (the error budget, in the synthetic room).
BUDGET = {
    "uu_nodist": ("no lens distortion", lambda c: c.replace(distortion=None)),
    "uu_1m": ("the cameras at 1 m height, looking level", _at_1m),
    "uu_2x": ("twice the pixels (1288×972, the same lenses)", _two_x),
}


def generated_rig(seed: int) -> tuple[list, dict]:
    """A rig a lab could have, drawn from ``seed``; the cameras and what was drawn.

    Cameras stand around a walkway along x (the pelvis path runs x −1.3…1.3 m at y = 0): on both
    sides and at the ends, 3–7 m from the walkway's centre, 0.8–3 m high, each aimed at a point of
    the walkway so that it looks down 0–30°; one resolution for the rig; a horizontal field of view
    of 55–95° (wide lenses) with barrel distortion k1 = −0.05…−0.3 (normalised coordinates). With
    probability 1/3 one camera is aimed high enough to lose the feet, with probability 1/3 one sees
    only one end of the walkway.
    """
    from gaitfit.camera import Camera

    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 9))
    width, height = RESOLUTIONS[int(rng.integers(0, len(RESOLUTIONS)))]
    base = rng.uniform(0, 2 * np.pi)
    azimuths = base + np.arange(n) * 2 * np.pi / n + rng.uniform(-0.3, 0.3, n)  # spread around
    cams, drawn = [], []
    lose_feet = int(rng.integers(0, n)) if rng.uniform() < 1 / 3 else -1
    half_view = int(rng.integers(0, n)) if rng.uniform() < 1 / 3 else -1
    for k, az in enumerate(azimuths):
        dist = rng.uniform(3.0, 7.0)
        z = rng.uniform(0.8, 3.0)
        pos = np.array([dist * np.cos(az), dist * np.sin(az), z])
        if abs(pos[1]) < 1.0 and abs(pos[0]) < 2.5:  # not on the walkway: move it to its end
            pos[0] = np.sign(pos[0] or 1.0) * 3.0
        aim_x = 0.0 if k != half_view else np.sign(rng.uniform(-1, 1)) * 1.3
        ground = np.hypot(pos[0] - aim_x, pos[1])
        down = np.radians(rng.uniform(0.0, 30.0))
        aim_z = max(z - ground * np.tan(down), 0.2)
        if k == lose_feet:
            aim_z = z + 0.1  # looking level or up: the feet leave the bottom of the image near by
        fov = np.radians(rng.uniform(55.0, 95.0))
        focal = (width / 2) / np.tan(fov / 2)
        k1 = rng.uniform(-0.3, -0.05)
        cam = Camera.looking_at(f"cam{k}", pos, [aim_x, 0.0, aim_z], focal, width, height,
                                distortion=[k1, 0.3 * k1 ** 2, 0.0, 0.0, 0.0])  # fmt: skip
        cams.append(cam)
        drawn.append({"name": cam.name, "position_m": np.round(pos, 2).tolist(),
                      "aim_m": [round(aim_x, 2), 0.0, round(aim_z, 2)], "focal_px": round(focal, 1),
                      "k1": round(k1, 3)})  # fmt: skip
    info = {"seed": seed, "cameras": n, "size": [width, height], "lose_feet": lose_feet,
            "half_view": half_view, "each": drawn}  # fmt: skip
    return cams, info


def _uu_up(work: Path) -> Path:
    from gaitfit.camera import read_cameras, write_cameras_toml
    from gaitfit.camera.checks import TURN_Z_DOWN_TO_UP, rotate_world

    path = work / "uu_z_up.toml"
    if not path.exists():
        cams = rotate_world(list(read_cameras(UU).values()), TURN_Z_DOWN_TO_UP)
        write_cameras_toml(path, {c.name: c for c in cams})
    return path


def rig_args(rig: str, work: Path) -> tuple[list[str], dict]:
    """The synth arguments of a rig, and what describes it."""
    if rig == "default":
        return [], {"rig": "default"}
    if rig in ("uu", "uu_real"):
        args = ["--rig", str(_uu_up(work))]
        if rig == "uu_real":
            args += ["--backgrounds", str(UU / "{cam}" / "background.avi")]
        return args, {"rig": rig, "source": str(UU)}
    if rig in ("uu_two", "uu_two_real"):  # two of its cameras: what a rig too small to reach the bounds gives
        from gaitfit.camera import read_cameras, write_cameras_toml

        cams = [c for c in read_cameras(_uu_up(work)).values() if c.name in TWO]
        path = work / "uu_two.toml"
        write_cameras_toml(path, {c.name: c for c in cams})
        args = ["--rig", str(path)]
        if rig == "uu_two_real":
            args += ["--backgrounds", str(UU / "{cam}" / "background.avi")]
        return args, {"rig": rig, "cameras": list(TWO)}
    if rig in BUDGET:
        from gaitfit.camera import read_cameras, write_cameras_toml

        cams = [BUDGET[rig][1](c) for c in read_cameras(_uu_up(work)).values()]
        path = work / f"{rig}.toml"
        write_cameras_toml(path, {c.name: c for c in cams})
        return ["--rig", str(path)], {"rig": rig, "ideal": BUDGET[rig][0]}
    seed = int(rig.split("-")[1])
    from gaitfit.camera import write_cameras_toml

    cams, info = generated_rig(seed)
    path = work / f"{rig}.toml"
    write_cameras_toml(path, {c.name: c for c in cams})
    return ["--rig", str(path)], {"rig": rig, **info}


def motion_args(motion: str) -> list[str]:
    if motion == "mean":
        return []
    if motion == "c3d":
        return ["--motion", str(SHARED / "mocap" / "test_small.c3d")]
    if motion == "cmu":
        return ["--motion", str(SHARED / "mocap" / "cmu_02_01" / "02_01.amc")]
    raise SystemExit(f"unknown motion {motion!r}")


def _run(args: list[str]) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True)
    last = (proc.stderr.strip().splitlines() or [""])[-1]
    return proc.returncode, last, time.perf_counter() - t0


def evaluate(trial: Path, results: Path) -> dict:
    """RMSE, bias, ±3σ̂ coverage, RMS(σ̂)/RMSE per DOF; events; σ̂0, frames, warnings."""
    from gaitfit.body import load_model
    from gaitfit.gait.events import compare_events
    from gaitfit.io.results import read_angles_csv, read_events_csv
    from gaitfit.pipeline.views import ACCURACY_BOUNDS

    legs = load_model("legs")
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    got = read_angles_csv(results / "angles.csv", legs)
    dofs = {}
    for i, d in enumerate(legs.dofs):
        scale = np.degrees(1.0) if d.kind == "rotation" else 1000.0
        e, sd = (got["x"][:, i] - truth[:, i]) * scale, got["sd"][:, i] * scale
        ok = np.isfinite(e) & np.isfinite(sd)
        rmse = float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else float("nan")
        dofs[d.name] = {
            "rmse": round(rmse, 2),
            "bias": round(float(np.mean(e[ok])), 2) if ok.any() else None,
            "coverage_3sd": round(float(np.mean(np.abs(e[ok]) <= 3 * sd[ok])), 3) if ok.any() else None,
            "sd_over_rmse": round(float(np.sqrt(np.mean(sd[ok] ** 2)) / rmse), 2) if ok.any() and rmse
            else None,
        }
    cmp = compare_events(read_events_csv(trial / "ground_truth" / "events.csv"),
                         read_events_csv(results / "events.csv"), 10.0)  # fmt: skip
    fit = json.loads((results / "fit.json").read_text())
    over = {n: v["rmse"] for n, v in dofs.items() for k, lim in ACCURACY_BOUNDS.items()
            if n.startswith(k) and not v["rmse"] <= lim}  # fmt: skip
    low = {n: v["coverage_3sd"] for n, v in dofs.items() if not (v["coverage_3sd"] or 0) >= 0.9}
    events_ok = bool(cmp["pairs"]) and cmp["max_abs_diff"] <= 1.0 and not cmp["unmatched_truth"]
    return {
        "dofs": dofs,
        "events": {"matched": len(cmp["pairs"]), "unmatched_truth": len(cmp["unmatched_truth"]),
                   "unmatched_found": len(cmp["unmatched_recorded"]),
                   "max_abs_diff_frames": round(float(cmp["max_abs_diff"]), 2) if cmp["pairs"] else None},
        "sigma0": fit.get("sigma0"),
        "frames": [fit["frames"]["fitted"], fit["frames"]["total"]],
        "warnings": fit.get("warnings", []),
        "over_target": over,
        "coverage_below_0.9": low,
        "events_within_1_frame": events_ok,
        "meets_targets": not over and not low and events_ok,
    }  # fmt: skip


def run_one(rig: str, motion: str, work: Path, frames: int, fps: float, keep: bool) -> dict:
    trial, results = work / f"{rig}-{motion}", work / f"{rig}-{motion}-results"
    r_args, info = rig_args(rig, work)
    out: dict = {"rig": info, "motion": motion}
    if not (trial / "trial.toml").exists():
        code, last, secs = _run(["synth", str(trial), *r_args, *motion_args(motion), "--frames", str(frames),
                                 "--fps", str(fps), "--seed", "1", "--force"])  # fmt: skip
        out["synth_s"] = round(secs, 1)
        if code:
            return {**out, "synth_error": last, "exit": code}
    code, last, secs = _run(["analyze", str(trial), "--out", str(results), "--init", "auto", "--force"])
    out["analyze_s"] = round(secs, 1)
    if code:
        return {**out, "analyze_error": last, "exit": code}
    out.update(evaluate(trial, results))
    if not keep:
        import shutil

        shutil.rmtree(results / "overlays", ignore_errors=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path(tempfile.gettempdir()) / "gaitfit-bench-rigs")
    ap.add_argument("--rigs", nargs="*", default=["default", "uu", "uu_real", "gen"])
    ap.add_argument("--generated", type=int, default=10, help="how many generated rigs 'gen' stands for")
    ap.add_argument("--motions", nargs="*", default=["mean", "c3d"])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--fps", type=float, default=50.0)
    ap.add_argument("--keep", action="store_true", help="keep the overlays")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    rigs = [r for name in args.rigs for r in ([f"gen-{k:02d}" for k in range(args.generated)] if name == "gen"
                                                else [name])]  # fmt: skip
    runs = []
    for rig in rigs:
        for motion in args.motions:
            res = run_one(rig, motion, args.work, args.frames, args.fps, args.keep)
            runs.append(res)
            print(json.dumps({"rig": rig, "motion": motion, "meets_targets": res.get("meets_targets"),
                              "over_target": res.get("over_target"), "coverage_below_0.9":
                              res.get("coverage_below_0.9"), "error": res.get("synth_error") or
                              res.get("analyze_error")}), file=sys.stderr, flush=True)  # fmt: skip
    done = [r for r in runs if "dofs" in r]
    print(json.dumps({
        "bench": "rigs",
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "frames": args.frames, "fps": args.fps,
        "runs": runs,
        "summary": {"runs": len(runs), "analysed": len(done),
                    "meet_targets": sum(bool(r["meets_targets"]) for r in done),
                    "failed": [f"{r['rig']['rig']}-{r['motion']}" for r in runs if "dofs" not in r]},
    }, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
