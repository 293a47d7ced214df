"""Head tracking, path and heading of the automatic initialisation against the synthetic truth.

Usage: python bench/bench_init.py [WORK_DIR]

Synthesises (unless already there) 4-camera 640×480 trials: mean gait towards +x and −x at 25 Hz
(75 frames), ``mocap/test_small.c3d`` at 50 Hz (100 frames) and ``mocap/treadmill_events.c3d`` at
25 Hz (100 frames). Each camera image is segmented against its background image (whole image, no
region of interest: nothing is known of the subject yet), the head is found in every mask and the
track is built. Prints per trial: person presence (fraction of camera-frames with a head found;
every synthetic frame shows the subject), the median distance (px) per camera between the head
found and the projected true head centre (``ground_truth/head.csv``), the heading error against
the walking direction (the circular mean of the true pelvis heading; median and 95th percentile,
deg), the body height from the top of the head against the true top, the master camera and the
stage timings.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tomllib
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_analyze import SHARED, gaitfit  # noqa: E402

from gaitfit.body import load_model  # noqa: E402
from gaitfit.camera import read_cameras  # noqa: E402
from gaitfit.image import BackgroundModel, ColourSegmenter, open_trial_streams  # noqa: E402
from gaitfit.init import find_head, track_head  # noqa: E402
from gaitfit.init.phase import best_leg_view, gabor_phase, leg_spread  # noqa: E402
from gaitfit.io.results import read_angles_csv, read_events_csv, read_joints_csv  # noqa: E402


def evaluate(trial: Path) -> dict:
    cams = read_cameras(trial / "cameras.toml")
    streams = open_trial_streams(trial)
    names = streams.cameras
    fps = float(tomllib.loads((trial / "trial.toml").read_text())["trial"]["fps"])
    bgs = {}
    for c in names:
        img = cv2.cvtColor(cv2.imread(str(trial / "background" / f"{c}.png")), cv2.COLOR_BGR2RGB)
        bgs[c] = BackgroundModel.from_images([img])
    seg = ColourSegmenter()
    heads, masks, t_seg, t_head = [], {c: [] for c in names}, 0.0, 0.0
    for _, images in streams.frames():
        row = []
        for c in names:
            t0 = time.perf_counter()
            mask = seg.segment(images[c], bgs[c]).mask_
            t1 = time.perf_counter()
            masks[c].append(np.packbits(mask))
            row.append(find_head(mask))
            t_head += time.perf_counter() - t1
            t_seg += t1 - t0
        heads.append(row)
    t0 = time.perf_counter()
    track = track_head([cams[c] for c in names], heads, fps)
    t_track = time.perf_counter() - t0
    def unpack(c: str) -> list:
        shape = (cams[c].height, cams[c].width)
        return [np.unpackbits(b)[: shape[0] * shape[1]].reshape(shape).astype(bool) for b in masks[c]]

    t0 = time.perf_counter()
    spreads = {c: leg_spread(unpack(c), cams[c], track.path) for c in names}
    legs_view = names[best_leg_view(list(spreads.values()))]
    master = names[track.master] if track.master >= 0 else legs_view
    spread = spreads[master]
    phase, f0 = gabor_phase(spread, fps)
    t_phase = time.perf_counter() - t0
    frames = np.arange(len(heads))
    inner = slice(int(fps * 0.4), len(heads) - int(fps * 0.4))  # away from the filter's edges
    slope = np.polyfit(frames[inner] / fps, phase[inner] / (2 * np.pi), 1)[0]  # steps per s
    hs = np.array([e[2] for e in read_events_csv(trial / "ground_truth" / "events.csv")
                   if e[1] == "heel_strike"])  # fmt: skip
    step_truth = 60.0 * (len(hs) - 1) / ((hs[-1] - hs[0]) / fps) if hs.size > 1 else float("nan")
    # truth θ mod 0.5: 0 at every heel strike (either leg), linear between
    inside = (frames >= hs[0]) & (frames <= hs[-1])
    th_truth = np.interp(frames[inside], np.sort(hs), 0.5 * np.arange(hs.size))
    dth = (phase[inside] / (4 * np.pi) - th_truth + 0.25) % 0.5 - 0.25
    offset = float(np.angle(np.mean(np.exp(4j * np.pi * dth))) / (4 * np.pi))
    dth0 = (dth - offset + 0.25) % 0.5 - 0.25
    truth = read_joints_csv(trial / "ground_truth" / "head.csv", ("head", "head_top"))["joints"]
    legs = load_model("legs")
    rz = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"][:, legs.dof_index("pelvis_rz")]
    walk = float(np.angle(np.mean(np.exp(1j * rz))))
    err = np.abs(np.degrees((track.heading - walk + np.pi) % (2 * np.pi) - np.pi))
    px = {}
    for k, c in enumerate(names):
        d = [np.linalg.norm(h[k].xy - cams[c].project(truth[f, 0]))
             for f, h in enumerate(heads) if h[k].present]  # fmt: skip
        px[c] = round(float(np.median(d)), 2) if d else None
    n = len(heads) * len(names)
    return {
        "frames": len(heads),
        "presence": round(sum(o.present for h in heads for o in h) / n, 4),
        "head_px_median": px,
        "heading_error_deg": None if track.treadmill else {  # the head cannot tell it on a treadmill
            "median": round(float(np.median(err)), 2),
            "p95": round(float(np.quantile(err, 0.95)), 2),
        },
        "height_m": {
            "track": round(track.height_m, 4),
            "truth_top": round(float(np.median(truth[:, 1, 2])), 4),
        },
        "treadmill": track.treadmill,
        "master": master,
        "widest_leg_view": legs_view,
        "side_view": [round(float(v), 3) for v in track.side_view],
        "reprojection_px_median": round(float(np.nanmedian(track.reprojection_px)), 3),
        "gait_phase": {
            "gabor_f0_hz": round(f0, 3),
            "cadence_gabor": round(60.0 * slope, 2),
            "cadence_truth": round(step_truth, 2),
            "cadence_error_pct": round(100.0 * (60.0 * slope / step_truth - 1.0), 2),
            "theta_mod_half_offset_cycles": round(offset, 4),
            "theta_mod_half_max_abs_error_cycles": round(float(np.max(np.abs(dth))), 4),
            "theta_mod_half_max_abs_error_after_offset_cycles": round(float(np.max(np.abs(dth0))), 4),
        },
        "timings_s": {"segmentation": round(t_seg, 2), "head": round(t_head, 3), "track": round(t_track, 3),
                      "phase": round(t_phase, 3)},  # fmt: skip
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="?", type=Path, default=Path("bench-init"))
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    c3d, tread = SHARED / "mocap" / "test_small.c3d", SHARED / "mocap" / "treadmill_events.c3d"
    trials = {
        "mean_plus_x": ["--frames", "75", "--fps", "25"],
        "mean_minus_x": ["--frames", "75", "--fps", "25", "--direction=-x"],
    }
    if c3d.exists():
        trials["c3d_50hz"] = ["--frames", "100", "--fps", "50", "--motion", str(c3d)]
    if tread.exists():
        trials["treadmill"] = ["--frames", "100", "--fps", "25", "--motion", str(tread)]
    out: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count()}, "trials": {}}
    for name, extra in trials.items():
        trial = args.work / name
        if not (trial / "ground_truth" / "head.csv").exists():
            gaitfit("synth", str(trial), "--seed", "5", "--force", *extra)
        out["trials"][name] = evaluate(trial)
        print(json.dumps({name: out["trials"][name]}), file=sys.stderr)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
