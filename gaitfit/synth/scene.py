"""The scene of a synthetic trial: camera rig around the walkway, textured room, light, shadows, sensor.

The room (floor with tiles, walls, ceiling) is static, so each camera's empty-scene image is ray
cast once per pixel with the full camera model (distortion included) and reused as the background
of every frame and as ``background/<id>.png``. The subject's soft shadow is the body mesh projected
along the light onto the floor, rendered, blurred and used to darken the background.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera, undistort
from gaitfit.errors import InputError

__all__ = [
    "Room",
    "SensorSettings",
    "apply_sensor",
    "background_image",
    "check_rig_sees_walkway",
    "belt_texture",
    "default_rig",
    "paint_belt",
    "sees",
    "shadow_vertices",
]

#: Direction towards the (distant) main light: above, slightly to the side and in front.
LIGHT_DIR = np.array([0.35, -0.45, 1.0]) / np.linalg.norm([0.35, -0.45, 1.0])


def default_rig(
    path_xy: NDArray,
    n_cameras: int = 4,
    *,
    width: int = 640,
    height: int = 480,
    focal_px: float = 800.0,
    camera_height_m: float = 1.0,
) -> list[Camera]:
    """Cameras around the walkway the pelvis path ``path_xy`` (F, 2) covers.

    Two side views facing each other across the walkway, then oblique views from the front-left
    and back-right, then further views on a ring; all at ``camera_height_m``, aimed at the middle
    of the path at hip height. The side views are far enough for the walkway (the path, at least
    3 m, plus a metre) to fit across the image and for a standing person (2 m with margin) to fit
    from the floor to the top of the head.
    """
    if n_cameras < 1:
        raise InputError(f"--cameras: need at least 1 camera, got {n_cameras}")
    lo, hi = path_xy.min(axis=0), path_xy.max(axis=0)
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2])
    length = max(hi[0] - lo[0], 3.0) + 1.0
    half_fov = math.atan(0.5 * width / focal_px)
    half_vfov = math.atan(0.5 * height / focal_px)
    target = np.array([centre[0], centre[1], 0.9])
    side = max(0.5 * length / math.tan(half_fov), (2.05 - target[2]) / math.tan(half_vfov))
    positions = [
        (centre[0], centre[1] - side),
        (centre[0], centre[1] + side),
        (centre[0] + 0.5 * length + 2.0, centre[1] + 0.6 * side),
        (centre[0] - 0.5 * length - 2.0, centre[1] - 0.6 * side),
    ]
    for k in range(4, n_cameras):  # more views on a ring, between the first four
        a = 2 * math.pi * (k - 4 + 0.5) / max(n_cameras - 4, 1) + math.pi / 4
        positions.append((centre[0] + 0.8 * side * math.cos(a), centre[1] + 0.8 * side * math.sin(a)))
    return [
        Camera.looking_at(f"cam{k}", np.array([*xy, camera_height_m]), target, focal_px, width, height)
        for k, xy in enumerate(positions[:n_cameras])
    ]


def sees(camera: Camera, points_world: NDArray, edge_px: float = 0.0) -> NDArray:
    """Whether points (..., 3), metres, lie in front of ``camera`` and ``edge_px`` inside its image.

    Pixel centres run from 0 to width − 1 (height − 1); a negative ``edge_px`` reaches outside.
    Returns a bool array of shape (...).
    """
    p = camera.project(points_world)
    inside = (p[..., 0] >= edge_px) & (p[..., 0] <= camera.width - 1 - edge_px)
    inside &= (p[..., 1] >= edge_px) & (p[..., 1] <= camera.height - 1 - edge_px)
    return camera.in_front(points_world) & inside


def check_rig_sees_walkway(cameras: Sequence[Camera], path_xyz: NDArray, source: str) -> None:
    """Raise InputError when fewer than two cameras (one for a single camera) see the walkway.

    A camera sees the walkway when at least a fifth of the pelvis path projects inside its image.
    """
    seeing = [cam.name for cam in cameras if sees(cam, path_xyz).mean() >= 0.2]
    need = min(2, len(cameras))
    if len(seeing) < need:
        raise InputError(
            f"{source}: the cameras see nothing of the walkway (path x {path_xyz[:, 0].min():.2f}…"
            f"{path_xyz[:, 0].max():.2f} m); seen by {seeing or 'none'}, need {need}"
        )


@dataclass(frozen=True)
class Room:
    """A box-shaped room around the walkway: floor z = 0, walls, ceiling (metres)."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    height_m: float = 3.0
    tile_m: float = 0.5
    belt: tuple[float, float, float, float] | None = None  # treadmill belt x0, x1, y0, y1 on the floor

    @classmethod
    def around(
        cls, cameras: Sequence[Camera], path_xy: NDArray, margin_m: float = 1.5, treadmill: bool = False
    ) -> Room:
        """The smallest room holding the cameras and the path, plus a margin.

        With ``treadmill`` a belt (1.8 m × 0.6 m) lies on the floor under the middle of the path.
        """
        pts = np.vstack([np.array([c.position[:2] for c in cameras]), path_xy])
        lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
        belt = None
        if treadmill:
            cx, cy = np.median(path_xy, axis=0)
            belt = (float(cx - 0.9), float(cx + 0.9), float(cy - 0.3), float(cy + 0.3))
        return cls(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), belt=belt)


def _value_noise(u: NDArray, v: NDArray, seed: int, cell: float) -> NDArray:
    """Smooth seeded noise in [0, 1] on a lattice of ``cell`` metres (bilinear value noise)."""
    rng = np.random.default_rng(seed)
    table = rng.random((257, 257))
    gu, gv = u / cell, v / cell
    i, j = np.floor(gu).astype(np.int64), np.floor(gv).astype(np.int64)
    fu, fv = gu - i, gv - j
    fu, fv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
    i0, j0, i1, j1 = i % 256, j % 256, (i + 1) % 256, (j + 1) % 256
    a = table[i0, j0] * (1 - fu) + table[i1, j0] * fu
    b = table[i0, j1] * (1 - fu) + table[i1, j1] * fu
    return a * (1 - fv) + b * fv


def belt_texture(u: NDArray, offset_m: float) -> NDArray:
    """Rubber belt colour (N, 3) in [0, 1] at belt coordinates ``u`` (m), moved by ``offset_m``."""
    w = np.mod(u + offset_m, 0.025) / 0.025
    ribs = np.where(w < 0.3, 0.16, 0.22)
    mark = np.where(np.mod(u + offset_m, 0.6) < 0.03, 0.45, 0.0)  # a light seam to see it move
    v = ribs + mark
    return np.stack([v, v, v * 1.05], axis=-1)


def background_image(camera: Camera, room: Room, seed: int = 0) -> tuple[NDArray, NDArray]:
    """The empty room as this camera sees it, ray cast per pixel (distortion included).

    Returns
    -------
    image : ndarray, shape (H, W, 3), uint8
    belt_u : ndarray, shape (H, W)
        The belt coordinate (m along x) of pixels that see the treadmill belt, nan elsewhere;
        :func:`belt_texture` paints them for a frame.
    """
    H, W = camera.height, camera.width
    py, px = np.mgrid[0:H, 0:W].astype(float)
    ud = (camera.h[0] - px) / camera.c
    vd = (camera.h[1] - py) / (camera.c * camera.s_y)
    uv = undistort(np.stack([ud, vd], axis=-1), camera.distortion)
    d_cam = np.stack([-uv[..., 0], -uv[..., 1], np.ones((H, W))], axis=-1)
    d = d_cam @ camera.R_world_cam.T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = camera.position
    t_best = np.full((H, W), np.inf)
    surface = np.zeros((H, W), np.int8)  # 1 floor, 2 ceiling, 3 wall x, 4 wall y
    with np.errstate(divide="ignore", invalid="ignore"):
        for kind, axis, value in (
            (1, 2, 0.0),
            (2, 2, room.height_m),
            (3, 0, room.x_min),
            (3, 0, room.x_max),
            (4, 1, room.y_min),
            (4, 1, room.y_max),
        ):
            t = (value - o[axis]) / d[..., axis]
            ok = (t > 1e-6) & (t < t_best)
            t_best = np.where(ok, t, t_best)
            surface = np.where(ok, kind, surface)
    hit = o + d * np.where(np.isfinite(t_best), t_best, 0.0)[..., None]
    x, y, z = hit[..., 0], hit[..., 1], hit[..., 2]
    img = np.zeros((H, W, 3))
    # floor: two-tone tiles with grout lines and speckle
    fu, fv = x / room.tile_m, y / room.tile_m
    checker = (np.floor(fu) + np.floor(fv)) % 2
    grout = (np.minimum(np.abs(fu - np.round(fu)), np.abs(fv - np.round(fv))) * room.tile_m) < 0.006
    speck = _value_noise(x, y, seed, 0.05)
    floor = np.where(checker[..., None] > 0, [0.62, 0.58, 0.52], [0.55, 0.52, 0.47]) * (
        0.9 + 0.2 * speck[..., None]
    )
    floor = np.where(grout[..., None], [0.35, 0.34, 0.32], floor)
    walls_u = np.where(surface == 3, y, x)
    plaster = 0.92 + 0.08 * _value_noise(walls_u, z, seed + 1, 0.3)
    wall = np.array([0.86, 0.84, 0.78]) * plaster[..., None]
    wall = np.where((z < 0.12)[..., None], [0.30, 0.28, 0.26], wall)  # skirting board
    wall = np.where(((z > 0.9) & (z < 0.95))[..., None], [0.55, 0.60, 0.68], wall)  # a coloured stripe
    ceiling = np.array([0.9, 0.9, 0.88]) * (0.95 + 0.05 * _value_noise(x, y, seed + 2, 0.5))[..., None]
    on_belt = np.zeros((H, W), bool)
    if room.belt is not None:
        x0, x1, y0, y1 = room.belt
        on_belt = (surface == 1) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        frame_edge = (
            (surface == 1)
            & ~on_belt
            & (x >= x0 - 0.12)
            & (x <= x1 + 0.12)
            & (y >= y0 - 0.08)
            & (y <= y1 + 0.08)
        )
        floor = np.where(frame_edge[..., None], [0.5, 0.52, 0.55], floor)  # the deck's aluminium frame
    img = np.where((surface == 1)[..., None], floor, img)
    img = np.where((surface == 2)[..., None], ceiling, img)
    img = np.where((surface >= 3)[..., None], wall, img)
    # light: Lambert for the floor, softer for walls, darker towards the room's corners
    normal_z = np.where(surface == 1, 1.0, np.where(surface == 2, -1.0, 0.0))
    lambert = np.clip(normal_z * LIGHT_DIR[2], 0.0, 1.0)
    shade = np.where(surface == 1, 0.6 + 0.45 * lambert, np.where(surface == 2, 0.9, 0.88))
    edge = np.minimum.reduce([x - room.x_min, room.x_max - x, y - room.y_min, room.y_max - y])
    shade *= 0.8 + 0.2 * np.clip(edge / 1.5, 0.0, 1.0)
    img *= shade[..., None]
    belt_u = np.where(on_belt, x, np.nan)
    if on_belt.any():
        img[on_belt] = belt_texture(x[on_belt], 0.0) * shade[on_belt, None]
    return np.clip(img * 255.0, 0, 255).astype(np.uint8), belt_u


def paint_belt(image: NDArray, belt_u: NDArray, offset_m: float) -> NDArray:
    """The background with the belt moved by ``offset_m`` (a copy when there is a belt)."""
    mask = np.isfinite(belt_u)
    if not mask.any():
        return image
    out = image.copy()
    shade = 0.6 + 0.45 * LIGHT_DIR[2]
    out[mask] = np.clip(belt_texture(belt_u[mask], offset_m) * shade * 255.0, 0, 255).astype(np.uint8)
    return out


def shadow_vertices(vertices: NDArray, light_dir: NDArray = LIGHT_DIR) -> NDArray:
    """Vertices (..., V, 3) projected along the light onto the floor z = 0 (a planar shadow)."""
    v = np.asarray(vertices, dtype=float)
    t = v[..., 2:3] / light_dir[2]
    out = v - t * light_dir
    out[..., 2] = 1e-4  # just above the floor, so the shadow mesh is not coplanar with it
    return out


@dataclass(frozen=True)
class SensorSettings:
    """Camera sensor effects: Gaussian read noise (DN of 255), vignetting, shadow strength."""

    noise_dn: float = 2.0
    vignetting: float = 0.12
    shadow_strength: float = 0.45
    shadow_blur_px: float = 5.0


def apply_sensor(image: NDArray, settings: SensorSettings, rng: np.random.Generator) -> NDArray:
    """Vignetting and read noise on an RGB image (H, W, 3) uint8; returns a new uint8 image."""
    H, W = image.shape[:2]
    yy, xx = np.mgrid[0:H, 0:W]
    r2 = ((xx - (W - 1) / 2) ** 2 + (yy - (H - 1) / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
    out = image.astype(np.float32) * (1.0 - settings.vignetting * r2)[..., None].astype(np.float32)
    if settings.noise_dn > 0:
        out += rng.normal(0.0, settings.noise_dn, out.shape).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)
