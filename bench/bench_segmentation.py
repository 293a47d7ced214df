"""Segmentation bench: IoU against the true masks (per camera, at the feet), illumination drift, UU overlays.

Usage: python bench/bench_segmentation.py [OUT_DIR] [--synth TRIAL_DIR ...] [--drift 1 1.3 0.7] [--uu UU_DIR]

``--synth`` takes any trial ``gaitfit synth`` made, e.g. one composited onto a real rig's footage
(``synth --rig … --backgrounds …``, as ``bench_rigs.py`` makes them).
Prints one JSON document; writes one overlay PNG per UU camera (mask outline in green) to OUT_DIR.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from gaitfit.image import BackgroundModel, ColourSegmenter, IlluminationTracker, iou
from gaitfit.io.video import read_frames

REPO = Path(__file__).resolve().parents[1]


def _read_avi(path: Path, max_frames: int | None = None) -> list[np.ndarray]:
    out = []
    for i, f in enumerate(read_frames(path)):
        if max_frames is not None and i >= max_frames:
            break
        out.append(f)
    return out


def bench_uu(uu: Path, out_dir: Path) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    res = {}
    for cam_dir in sorted(p for p in uu.iterdir() if p.is_dir()):
        bg = BackgroundModel.from_images(_read_avi(cam_dir / "background.avi", 50))
        frames = _read_avi(cam_dir / "video.avi")
        k = len(frames) // 2
        seg = ColourSegmenter()
        seg.segment(frames[k], bg)  # warm-up (numba, weight cache)
        t0 = time.perf_counter()
        for f in frames[k : k + 10]:
            seg.segment(f, bg)
        ms = 1000 * (time.perf_counter() - t0) / len(frames[k : k + 10])
        seg.segment(frames[k], bg)
        n_raw = cv2.connectedComponents(seg.raw_mask_.view(np.uint8), connectivity=8)[0] - 1
        vis = cv2.cvtColor(frames[k], cv2.COLOR_RGB2BGR)
        cnts, _ = cv2.findContours(seg.mask_.view(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(vis, cnts, -1, (0, 255, 0), 1)
        png = out_dir / f"{cam_dir.name}_frame{k:04d}.png"
        cv2.imwrite(str(png), vis)
        res[cam_dir.name] = {
            "frame": k,
            "background_images": bg.n_images,
            "foreground_fraction": round(float(seg.mask_.mean()), 4),
            "components_raw": int(n_raw),
            "components_after_opening_closing": int(seg.n_components_),
            "ms_per_image": round(ms, 2),
            "overlay": str(png),
        }
    return res


def _feet_band(truth: np.ndarray) -> tuple[int, int] | None:
    """Rows of the lowest 12 % of the true silhouette (the shoes and ankles)."""
    rows = np.flatnonzero(truth.any(axis=1))
    if rows.size == 0:
        return None
    y1 = int(rows[-1]) + 1
    return max(0, y1 - max(2, int(round(0.12 * (y1 - rows[0]))))), y1


def _drift(k: int, n: int, top: float) -> float:
    """Illumination gain of frame k: 1 → ``top`` linearly over the trial (auto exposure, daylight)."""
    return 1.0 + (top - 1.0) * k / max(1, n - 1)


def bench_synth(trial: Path, drift: float = 1.0) -> dict:
    """IoU against ``ground_truth/masks`` per camera, and missed / extra pixels at the feet.

    Every image is segmented whole against ``background/<cam>.png`` with the background model
    fixed and with the :class:`IlluminationTracker` (as ``gaitfit analyze`` does); with ``drift``
    ≠ 1 the frames' brightness is ramped from 1 to ``drift`` over the trial first. Feet: the
    lowest 12 % of the true silhouette's rows; missed = true pixels there not in the mask, extra
    = mask pixels there not in the truth, both as a share of the true pixels there.
    """
    from gaitfit.image import open_trial_streams

    streams = open_trial_streams(trial)
    n = streams.n_frames
    seg = ColourSegmenter()
    per_cam: dict = {}
    all_fixed, all_tracked, shadow_fp, ious_f, times = [], [], [], [], []
    bgs = {}
    for cam in streams.cameras:
        bgimg = cv2.cvtColor(cv2.imread(str(trial / "background" / f"{cam}.png")), cv2.COLOR_BGR2RGB)
        bgs[cam] = (bgimg, BackgroundModel.from_images(bgimg))
    trackers = {cam: IlluminationTracker(bgs[cam][1]) for cam in streams.cameras}
    stats = {
        cam: {"fixed": [], "tracked": [], "missed": [], "extra": [], "feet_px": 0} for cam in streams.cameras
    }
    frames_bf: dict = {cam: [] for cam in streams.cameras}
    for k, images in streams.frames():
        g = _drift(k, n, drift)
        for cam in streams.cameras:
            fr = (
                images[cam]
                if g == 1.0
                else np.clip(images[cam].astype(np.float32) * g, 0, 255).astype(np.uint8)
            )
            gt = cv2.imread(str(trial / "ground_truth" / "masks" / cam / f"{k:06d}.png"), 0) > 0
            bgimg, bm = bgs[cam]
            t0 = time.perf_counter()
            fixed = seg.segment(fr, bm).mask_.copy()
            times.append(time.perf_counter() - t0)
            tracked = seg.segment(fr, trackers[cam].model).mask_
            trackers[cam].update(fr, tracked)
            st = stats[cam]
            st["fixed"].append(iou(fixed, gt))
            st["tracked"].append(iou(tracked, gt))
            band = _feet_band(gt)
            if band is not None:
                a, b = band
                t, m = gt[a:b], tracked[a:b]
                st["missed"].append(np.count_nonzero(t & ~m))
                st["extra"].append(np.count_nonzero(m & ~t))
                st["feet_px"] += np.count_nonzero(t)
            shadow = ~gt & (fr.astype(np.float32).sum(2) < 0.85 * bgimg.astype(np.float32).sum(2) * g)
            shadow_fp.append(np.count_nonzero(tracked & shadow) / max(np.count_nonzero(shadow), 1))
            if k % max(1, n // 25) == 0:
                frames_bf[cam].append(fr)
    for cam in streams.cameras:
        st = stats[cam]
        feet = max(st["feet_px"], 1)
        per_cam[cam] = {
            "iou_median": round(float(np.median(st["tracked"])), 4),
            "iou_p05": round(float(np.percentile(st["tracked"], 5)), 4),
            "iou_median_fixed_background": round(float(np.median(st["fixed"])), 4),
            "feet_missed_share": round(sum(st["missed"]) / feet, 4),
            "feet_extra_share": round(sum(st["extra"]) / feet, 4),
            "illumination_updates": trackers[cam].updates_,
        }
        all_fixed += st["fixed"]
        all_tracked += st["tracked"]
    # the background estimated from the trial's own frames instead of the empty scene (first frame's IoU)
    for _, images in streams.frames(0, 1):
        for cam in streams.cameras:
            gt = cv2.imread(str(trial / "ground_truth" / "masks" / cam / "000000.png"), 0) > 0
            ious_f.append(
                iou(
                    ColourSegmenter().segment(images[cam], BackgroundModel.from_frames(frames_bf[cam])).mask_,
                    gt,
                )
            )
    return {
        "trial": str(trial),
        "images": len(all_tracked),
        "drift": drift,
        "iou_median": round(float(np.median(all_tracked)), 4),
        "iou_min": round(float(np.min(all_tracked)), 4),
        "iou_median_fixed_background": round(float(np.median(all_fixed)), 4),
        "iou_min_fixed_background": round(float(np.min(all_fixed)), 4),
        "iou_first_frame_background_from_frames": round(float(np.median(ious_f)), 4),
        "shadow_false_positive_rate": round(float(np.mean(shadow_fp)), 4),
        "ms_per_image_median": round(1000 * float(np.median(times)), 2),
        "per_camera": per_cam,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("out", nargs="?", default="/tmp/gaitfit_seg_uu", help="overlay folder")
    ap.add_argument(
        "--synth", action="append", default=[], help="synthetic trial folder(s) (with ground_truth/masks)"
    )
    ap.add_argument(
        "--drift",
        type=float,
        nargs="*",
        default=[1.0],
        help="illumination gains reached at the trial's end, one run each (1 = none)",
    )
    ap.add_argument("--uu", default=str(REPO.parent / "shared" / "data" / "multicam" / "uu_4cam"))
    a = ap.parse_args()
    doc: dict = {"synthetic": [bench_synth(Path(t), d) for t in a.synth for d in a.drift]}
    if Path(a.uu).is_dir():
        doc["uu_4cam"] = bench_uu(Path(a.uu), Path(a.out))
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
