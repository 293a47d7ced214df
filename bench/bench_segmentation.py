"""Segmentation bench: synthetic IoU / shadow rejection / speed, and UU real-video overlays.

Usage: python bench/bench_segmentation.py [OUT_DIR] [--synth TRIAL_DIR] [--uu UU_DIR]
Prints one JSON document; writes one overlay PNG per UU camera (mask outline in green) to OUT_DIR.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from gaitfit.image.segmentation import BackgroundModel, ColourSegmenter, iou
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


def bench_synth(trial: Path) -> dict:
    cams = sorted(p.stem for p in (trial / "video").glob("*.mp4"))
    ious, ious_f, shadow_fp, times = [], [], [], []
    seg = ColourSegmenter()
    for cam in cams:
        frames = list(read_frames(trial / "video" / f"{cam}.mp4"))
        bgimg = cv2.cvtColor(cv2.imread(str(trial / "background" / f"{cam}.png")), cv2.COLOR_BGR2RGB)
        bm = BackgroundModel.from_images(bgimg)
        bf = BackgroundModel.from_frames(frames)
        seg.segment(frames[0], bm)
        for k, fr in enumerate(frames):
            gt = cv2.imread(str(trial / "ground_truth" / "masks" / cam / f"{k:06d}.png"), 0) > 0
            t0 = time.perf_counter()
            seg.segment(fr, bm)
            times.append(time.perf_counter() - t0)
            ious.append(iou(seg.mask_, gt))
            shadow = ~gt & (fr.astype(np.float32).sum(2) < 0.85 * bgimg.astype(np.float32).sum(2))
            shadow_fp.append(np.count_nonzero(seg.mask_ & shadow) / max(np.count_nonzero(shadow), 1))
            ious_f.append(iou(ColourSegmenter().segment(fr, bf).mask_, gt))
    return {
        "trial": str(trial),
        "images": len(ious),
        "iou_median_background_images": round(float(np.median(ious)), 4),
        "iou_min_background_images": round(float(np.min(ious)), 4),
        "iou_median_background_from_frames": round(float(np.median(ious_f)), 4),
        "shadow_false_positive_rate": round(float(np.mean(shadow_fp)), 4),
        "ms_per_640x480_image_median": round(1000 * float(np.median(times)), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("out", nargs="?", default="/tmp/gaitfit_seg_uu", help="overlay folder")
    ap.add_argument("--synth", action="append", default=[], help="synthetic trial folder(s)")
    ap.add_argument("--uu", default=str(REPO.parent / "shared" / "data" / "multicam" / "uu_4cam"))
    a = ap.parse_args()
    doc: dict = {"synthetic": [bench_synth(Path(t)) for t in a.synth]}
    if Path(a.uu).is_dir():
        doc["uu_4cam"] = bench_uu(Path(a.uu), Path(a.out))
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
