"""Speed of the search-ray edge measurement: 2 000 rays, R = 15 px, on a 640×480 mask. Prints JSON."""

from __future__ import annotations

import json
import time

import numpy as np

from gaitfit.image.search_rays import search_edges


def main() -> None:
    yy, xx = np.mgrid[:480, :640]
    mask = np.hypot(xx - 320, yy - 240) < 150
    ang = np.random.default_rng(0).uniform(0, 2 * np.pi, 2000)
    normals = np.c_[np.cos(ang), np.sin(ang)]
    points = np.c_[320, 240] + 145.0 * normals
    t0 = time.perf_counter()
    search_edges(mask, points, normals)  # JIT compile or cache load
    first = time.perf_counter() - t0
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        search_edges(mask, points, normals)
        times.append(time.perf_counter() - t0)
    print(json.dumps({"benchmark": "search_rays", "rays": 2000, "radius_px": 15, "first_call_s": first,
                      "ms_per_call_median": 1e3 * float(np.median(times))}, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
