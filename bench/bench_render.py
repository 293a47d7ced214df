"""Speed of the software renderer: ms per camera-frame at 640×480 for a ~8 000-triangle mesh.

Prints JSON. The mesh is a legs-like set of closed tubes (pelvis, thighs, shanks, feet, trunk
stub); four cameras around it cover ~10–20 % of the image with it. Times are warm medians
(JIT compiled); the compile time is measured separately in a subprocess with an empty numba
cache (cold) and as the first call of this process (a load from the on-disk cache if present).
Each repetition moves the vertices slightly so no result can be reused.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

_FIRST_CALL = """
import time
t0 = time.perf_counter()
from gaitfit.render import face_adjacency, occlusion_edges, pixel_points, render
from gaitfit.camera import Camera
cam = Camera.looking_at("c", [0, -3, 1], [0, 0, 1], 100.0, 40, 30)
v = [[-1.0, 0, 0.5], [1.0, 0, 0.5], [0, 0, 1.5]]
f = [[0, 1, 2]]
r = render(cam, v, f)
pixel_points(r, v, f)
occlusion_edges(r, face_adjacency(f))
print(time.perf_counter() - t0)
"""


def tube(p0, p1, r0, r1, n_around=32, n_along=16):
    """Closed truncated cone (with end caps), faces counter-clockwise seen from outside."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    a = (p1 - p0) / np.linalg.norm(p1 - p0)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(helper, a)
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    t = np.linspace(0.0, 1.0, n_along + 1)
    theta = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    e = np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v
    rings = p0 + t[:, None] * (p1 - p0)
    verts = (rings[:, None, :] + (r0 + t * (r1 - r0))[:, None, None] * e[None]).reshape(-1, 3)
    i, j = (g.ravel() for g in np.meshgrid(np.arange(n_along), np.arange(n_around), indexing="ij"))
    jn = (j + 1) % n_around
    vid = lambda ii, jj: ii * n_around + jj  # noqa: E731
    jj = np.arange(n_around)
    n = len(verts)
    faces = np.concatenate(
        [
            np.stack([vid(i, j), vid(i, jn), vid(i + 1, jn)], axis=1),
            np.stack([vid(i, j), vid(i + 1, jn), vid(i + 1, j)], axis=1),
            np.stack([np.full(n_around, n), vid(0, (jj + 1) % n_around), vid(0, jj)], axis=1),
            np.stack([np.full(n_around, n + 1), vid(n_along, jj), vid(n_along, (jj + 1) % n_around)], axis=1),
        ]
    )
    return np.vstack([verts, p0, p1]), faces


def legs_mesh() -> tuple[np.ndarray, np.ndarray]:
    """About 8 000 triangles: 7 tubes of 1 088 triangles plus a finer trunk stub."""
    parts = [
        tube([0.0, -0.12, 0.95], [0.0, 0.12, 0.95], 0.13, 0.13),  # pelvis
        tube([0.05, -0.09, 0.93], [0.18, -0.09, 0.52], 0.085, 0.06),  # thigh r (forward)
        tube([0.18, -0.09, 0.52], [0.10, -0.09, 0.10], 0.055, 0.04),  # shank r
        tube([0.07, -0.09, 0.06], [0.25, -0.09, 0.04], 0.045, 0.035),  # foot r
        tube([-0.05, 0.09, 0.93], [-0.20, 0.09, 0.53], 0.085, 0.06),  # thigh l (back)
        tube([-0.20, 0.09, 0.53], [-0.35, 0.09, 0.13], 0.055, 0.04),  # shank l
        tube([-0.38, 0.09, 0.08], [-0.20, 0.09, 0.02], 0.045, 0.035),  # foot l
        tube([0.0, 0.0, 1.0], [0.0, 0.0, 1.35], 0.16, 0.15, n_around=24, n_along=6),  # trunk stub
    ]
    verts, faces, offset = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(verts), np.vstack(faces)


def median_ms(fn, repeats: int) -> float:
    times = []
    for k in range(repeats):
        t0 = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    from gaitfit.camera import Camera

    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        cold = subprocess.run(
            [sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True, check=True
        )
    warm_load = subprocess.run(
        [sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True, check=True
    )

    from gaitfit.render import face_adjacency, occlusion_edges, pixel_points, render, silhouette_contour

    verts, faces = legs_mesh()
    cams = [
        Camera.looking_at(f"cam{i}", pos, [0.0, 0.0, 0.68], 650.0, 640, 480, distortion=dist)
        for i, (pos, dist) in enumerate(
            [
                ([-0.9, -1.8, 1.0], [-0.12, 0.05, 0.0, 0.0, 0.0]),
                ([0.9, -1.8, 0.8], None),
                ([0.9, 1.8, 1.0], [-0.12, 0.05, 0.001, -0.001, 0.0]),
                ([-0.9, 1.8, 0.8], None),
            ]
        )
    ]
    rng = np.random.default_rng(0)
    jitter = [verts + rng.normal(0.0, 1e-3, verts.shape) for _ in range(8)]
    colors = np.tile([0.8, 0.7, 0.6], (len(verts), 1))
    background = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    adjacency = face_adjacency(faces, rings=2)

    repeats = 40
    per_cam = {}
    renders = {}
    for cam in cams:
        per_cam[cam.name] = median_ms(lambda k, cam=cam: render(cam, jitter[k % 8], faces, colors), repeats)
        renders[cam.name] = render(cam, verts, faces, colors, background=background)
    frame_ms = median_ms(lambda k: [render(c, jitter[k % 8], faces, colors) for c in cams], repeats)
    bg_ms = median_ms(lambda k: render(cams[0], jitter[k % 8], faces, colors, background=background), repeats)
    flat_ms = median_ms(lambda k: render(cams[0], jitter[k % 8], faces, colors, shading="flat"), repeats)
    r0 = renders[cams[0].name]
    pts_ms = median_ms(lambda k: pixel_points(r0, verts, faces), repeats)
    occ_ms = median_ms(lambda k: occlusion_edges(r0, adjacency), repeats)
    contour_ms = median_ms(lambda k: silhouette_contour(r0), repeats)
    adj_ms = median_ms(lambda k: face_adjacency(faces, rings=2), 5)
    print(
        json.dumps(
            {
                "python": platform.python_version(),
                "machine": platform.machine(),
                "cpu_count": os.cpu_count(),
                "image": [640, 480],
                "n_triangles": int(len(faces)),
                "n_vertices": int(len(verts)),
                "coverage_fraction": {n: round(float(r.silhouette.mean()), 4) for n, r in renders.items()},
                "render_ms_per_camera_frame": {n: round(t, 3) for n, t in per_cam.items()},
                "render_ms_4_cameras": round(frame_ms, 3),
                "frames_per_s_4_cameras": round(1e3 / frame_ms, 1),
                "render_ms_with_background": round(bg_ms, 3),
                "render_ms_flat_shading": round(flat_ms, 3),
                "pixel_points_ms": round(pts_ms, 3),
                "occlusion_edges_ms": round(occ_ms, 3),
                "silhouette_contour_ms": round(contour_ms, 3),
                "face_adjacency_rings2_ms": round(adj_ms, 3),
                "first_call_s_cold_jit_compile": round(float(cold.stdout.strip()), 3),
                "first_call_s_from_numba_cache": round(float(warm_load.stdout.strip()), 3),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
