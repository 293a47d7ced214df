"""``gaitfit synth-calibration``: synthetic calibration sequences with known truth (app. G).

The folder written is a calibration input folder of ``docs/calibration.md`` ("Input folder"):

- ``ground_truth/cameras.toml``, the true rig: :func:`~gaitfit.synth.scene.default_rig` around
  the walkway of a default ``gaitfit synth`` trial (a straight path along x from −1.5 m to +1.5 m
  at y = 0), with the principal point up to 4 px off the image centre and, with ``distortion``,
  a mild barrel distortion (k1 ∈ [−0.12, −0.06], k2 ∈ [0, 0.04], |p1|, |p2| ≤ 5·10⁻⁴, k3 = 0);
  or the cameras of a rig file as they are (``distortion`` gives the same lens to those without).
- ``initial_cameras.toml``, rough starting cameras: the truth with each position coordinate
  moved uniformly within ±``rough_m``, each of ω, φ, κ within ±``rough_deg``, c within ±5 %,
  h at the image centre and no distortion.
- ``points.csv`` and ``ground_truth/points.csv`` (every coordinate filled with the truth): a
  0.5 m floor grid of control points (x −1.5…1.5 m, y −1.5, −0.5, 0.5, 1.5 m, z = 0), control
  points on four plumb lines above grid points (z 0.5, 1.0, 1.5 m), ``height`` points (z known),
  ``planimetric`` points (x, y known) and 16 tie points spread through x ∈ [−1.5, 1.5],
  y ∈ [−1.5, 1.5],
  z ∈ [0.1, 1.9] m. Every point is seen by at least two cameras (4 px inside the image); known
  coordinates are the truth with σ = 0.001 m, unknown ones (and their σ) are left empty.
  ``ground_truth/observations.csv`` holds the true image points (point, camera, x_px, y_px).
- ``led/<cam>.mp4``: point k stands still in frames k·K … k·K + K − 1 (K = ``frames_per_point``,
  even); the LED is on in the even global frames and off in the odd ones. A frame is the room
  background with, when the LED is on and in view, a white Gaussian spot (σ = 0.8 px, peak +150
  grey levels, evaluated on the pixel grid) at ``camera.project(xyz)``, then the sensor. The
  ``delay`` camera runs one frame late: its frame t shows frame t − 1 of the others (frame 0
  repeats), so its LED is on in the odd frames. The delay applies to the LED videos only.
- ``board.toml``, ``board/<cam>.mp4`` and ``ground_truth/board_poses.json`` unless ``board`` is
  "none": one board pose per frame, ray-traced into every camera with the true lens (3 × 3
  samples per pixel, a mip-mapped board image), the back of the board plain grey.
- ``calibration.toml`` (``[calibration] cameras, fps, interior = ["c", "h"]``) and
  ``ground_truth/synth.json`` (options and software version).

The board, its poses and its image: :mod:`gaitfit.synth.calibration_board`.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import tomli_w
from numpy.typing import NDArray

import gaitfit
from gaitfit.camera import Camera, read_cameras, write_cameras_toml
from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text, check_output_folder
from gaitfit.io.publish import publish, staging
from gaitfit.io.video import VideoWriter
from gaitfit.synth.calibration_board import (
    BoardRenderer,
    BoardSpec,
    BoardTexture,
    board_poses,
    board_poses_doc,
)
from gaitfit.synth.scene import (
    Room,
    SensorSettings,
    background_image,
    check_rig_sees_walkway,
    default_rig,
    sees,
)

__all__ = [
    "POINT_COLUMNS",
    "CalibrationPoint",
    "CalibrationSynthOptions",
    "CalibrationSynthResult",
    "synthesize_calibration",
]

log = logging.getLogger(__name__)

#: The columns of ``points.csv`` (docs/calibration.md).
POINT_COLUMNS = (
    "point", "kind", "first_frame", "last_frame", "x_m", "y_m", "z_m", "sigma_xy_m", "sigma_z_m",
)  # fmt: skip
#: The walkway of the default ``gaitfit synth`` trial: x from −1.5 to +1.5 m at y = 0 (m).
WALKWAY_X_M = (-1.5, 1.5)
#: The box of the board centres after frame 0 (lowest x, y, z; highest x, y, z), metres.
BOARD_VOLUME_M = ((WALKWAY_X_M[0], -0.5, 0.4), (WALKWAY_X_M[1], 0.5, 1.6))
SIGMA_M = 0.001
LED_SIGMA_PX = 0.8
LED_PEAK_DN = 150.0
_LED_RADIUS_PX = 4  # the spot is evaluated on ±4 px (5σ) around its centre
_EDGE_PX = 4.0  # a point counts as seen this far inside the image (a 5×5 window fits)
_WRITTEN_DIRS = ("led", "board", "ground_truth")
_WRITTEN_FILES = ("points.csv", "board.toml", "calibration.toml", "initial_cameras.toml")
#: What ``gaitfit calibrate`` writes into such a folder (replaced too when the folder is rendered again).
_CALIBRATION_OUTPUTS = ("cameras.toml", "calibration_report.json", "calibration_report.html")


@dataclass(frozen=True)
class CalibrationSynthOptions:
    """Options of ``gaitfit synth-calibration`` (see the module docstring)."""

    n_cameras: int = 4
    rig: str | Path | None = None
    width: int = 640
    height: int = 480
    fps: float = 25.0
    frames_per_point: int = 10
    seed: int = 0
    noise: float = 1.0
    delay: str | None = None
    board: str = "charuco"
    board_frames: int = 40
    rough_m: float = 0.2
    rough_deg: float = 5.0
    distortion: bool = False
    crf: int = 12
    force: bool = False

    def __post_init__(self) -> None:
        if self.rig is None and self.n_cameras < 1:
            raise InputError(f"--cameras: need at least 1 camera, got {self.n_cameras}")
        if self.width < 16 or self.height < 16 or self.width % 2 or self.height % 2:
            raise InputError(
                f"--width/--height: even sizes of at least 16 px, got {self.width}×{self.height}"
            )
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"--fps: must be a number > 0, got {self.fps}")
        if self.frames_per_point < 2 or self.frames_per_point % 2:
            raise InputError(f"--frames-per-point: an even number ≥ 2, got {self.frames_per_point}")
        if self.seed < 0:
            raise InputError(f"--seed: must be ≥ 0, got {self.seed}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise InputError(f"--noise: must be ≥ 0, got {self.noise}")
        if self.board not in ("charuco", "checkerboard", "none"):
            raise InputError(f"--board: charuco, checkerboard or none, got {self.board!r}")
        if self.board != "none" and self.board_frames < 1:
            raise InputError(f"--board-frames: need at least 1 frame, got {self.board_frames}")
        if not (math.isfinite(self.rough_m) and self.rough_m >= 0):
            raise InputError(f"rough_m: metres ≥ 0, got {self.rough_m}")
        if not (math.isfinite(self.rough_deg) and 0 <= self.rough_deg < 90):
            raise InputError(f"rough_deg: degrees in [0, 90), got {self.rough_deg}")
        if not 0 <= self.crf <= 51:
            raise InputError(f"--crf: x264 CRF in 0…51, got {self.crf}")


@dataclass(frozen=True)
class CalibrationPoint:
    """One LED position: name, kind, the true position (3,) in m, its frames and who sees it."""

    name: str
    kind: str  # control | planimetric | height | tie
    xyz: NDArray
    first_frame: int
    last_frame: int
    seen_by: tuple[str, ...]

    def __post_init__(self) -> None:
        xyz = np.array(self.xyz, dtype=float)
        xyz.setflags(write=False)
        object.__setattr__(self, "xyz", xyz)


@dataclass(frozen=True)
class CalibrationSynthResult:
    """What :func:`synthesize_calibration` wrote.

    ``board_poses`` is (B, 4, 4) T_world_board per board frame (empty without a board),
    ``board_in_view`` per frame the cameras that see the whole board face-on (≤ 75° off).
    """

    folder: Path
    cameras: tuple[Camera, ...]
    initial: tuple[Camera, ...]
    points: tuple[CalibrationPoint, ...]
    led_frames: int
    board: BoardSpec | None
    board_poses: NDArray
    board_in_view: tuple[tuple[str, ...], ...]
    timings_s: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        poses = np.array(self.board_poses, dtype=float).reshape(-1, 4, 4)
        poses.setflags(write=False)
        object.__setattr__(self, "board_poses", poses)


# --------------------------------------------------------------------------- cameras
def _walkway_xy() -> NDArray:
    return np.c_[np.linspace(*WALKWAY_X_M, 61), np.zeros(61)]


def _lens(rng: np.random.Generator) -> NDArray:
    k1, k2 = rng.uniform(-0.12, -0.06), rng.uniform(0.0, 0.04)
    p1, p2 = rng.uniform(-5e-4, 5e-4, 2)
    return np.array([k1, k2, p1, p2, 0.0])


def _true_cameras(opts: CalibrationSynthOptions, rng: np.random.Generator) -> list[Camera]:
    path = _walkway_xy()
    if opts.rig is not None:
        cams = list(read_cameras(opts.rig).values())
        for c in cams:
            if c.width % 2 or c.height % 2:
                raise InputError(f"{opts.rig}: {c.name} is {c.width}×{c.height}; H.264 needs even sizes")
        cams = [
            c.replace(distortion=_lens(rng)) if opts.distortion and c.distortion is None else c for c in cams
        ]
    else:
        cams = [
            c.replace(h=c.h + rng.uniform(-4.0, 4.0, 2), distortion=_lens(rng) if opts.distortion else None)
            for c in default_rig(path, opts.n_cameras, width=opts.width, height=opts.height)
        ]
    check_rig_sees_walkway(cams, np.c_[path, np.full(len(path), 0.9)], str(opts.rig or "default rig"))
    return cams


def _rough_cameras(
    cameras: Sequence[Camera], opts: CalibrationSynthOptions, rng: np.random.Generator
) -> list[Camera]:
    """The truth moved within ±rough_m, ±rough_deg and ±5 % in c; h centred, no distortion."""
    out = []
    for c in cameras:
        out.append(
            c.replace(
                position=c.position + rng.uniform(-opts.rough_m, opts.rough_m, 3),
                rotation=c.rotation + np.radians(rng.uniform(-opts.rough_deg, opts.rough_deg, 3)),
                c=c.c * (1.0 + rng.uniform(-0.05, 0.05)),
                h=np.array([(c.width - 1) / 2.0, (c.height - 1) / 2.0]),
                distortion=None,
            )
        )
    return out


# ---------------------------------------------------------------------------- points
def _layout_points(cameras: Sequence[Camera], fpp: int, rng: np.random.Generator) -> list[CalibrationPoint]:
    """The LED positions (module docstring); seeded ones are redrawn until two cameras see them."""
    need = min(2, len(cameras))
    x0, x1 = WALKWAY_X_M
    specs: list[tuple[str, str, Callable[[], NDArray]]] = []

    def fixed(xyz: Sequence[float]) -> Callable[[], NDArray]:
        return lambda: np.array(xyz, dtype=float)

    def at_height(z: float) -> Callable[[], NDArray]:
        return lambda: np.array([rng.uniform(x0, x1), rng.uniform(-1.2, 1.2), z])

    # the points spread across the whole floor the cameras see (y ±1.5 m) and up to head height:
    # depth differences within each view are what separate the camera constant from the distance
    for i, x in enumerate(np.arange(x0, x1 + 1e-9, 0.5)):
        for j, y in enumerate((-1.5, -0.5, 0.5, 1.5)):
            specs.append((f"grid_{i}_{j}", "control", fixed((x, y, 0.0))))
    for k, (x, y) in enumerate(((-1.0, -0.5), (1.0, 0.5), (-1.0, 1.5), (1.0, -1.5))):
        for z in (0.5, 1.0, 1.5):
            specs.append((f"plumb_{k}_{round(100 * z):03d}", "control", fixed((x, y, z))))
    for k, z in enumerate((0.3, 0.8, 1.2, 1.7)):
        specs.append((f"height_{k}", "height", at_height(z)))
    for k in range(2):
        specs.append((f"plan_{k}", "planimetric", lambda: rng.uniform([x0, -1.2, 0.6], [x1, 1.2, 1.6])))
    n_tie = 16  # a Latin hypercube: one tie point per sixteenth of each axis
    lo, hi = np.array([x0, -1.5, 0.1]), np.array([x1, 1.5, 1.9])
    strata = np.stack([rng.permutation(n_tie) for _ in range(3)], axis=-1)

    def in_cell(cell: NDArray) -> Callable[[], NDArray]:
        return lambda: cell + (hi - lo) / n_tie * rng.random(3)

    for k in range(n_tie):
        specs.append((f"tie_{k:02d}", "tie", in_cell(lo + (hi - lo) * strata[k] / n_tie)))

    points: list[CalibrationPoint] = []
    for name, kind, draw in specs:
        for _ in range(1 if kind == "control" else 200):
            xyz = draw()
            seen = tuple(c.name for c in cameras if sees(c, xyz, _EDGE_PX))
            if len(seen) >= need:
                first = len(points) * fpp
                points.append(CalibrationPoint(name, kind, xyz, first, first + fpp - 1, seen))
                break
        else:
            log.warning("LED point %s dropped: fewer than %d cameras see it", name, need)
    return points


def _fmt(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def _points_csv(points: Sequence[CalibrationPoint], truth: bool) -> str:
    known = {"control": (1, 1, 1), "planimetric": (1, 1, 0), "height": (0, 0, 1), "tie": (0, 0, 0)}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(POINT_COLUMNS)
    for p in points:
        k = known[p.kind]
        xyz = [_fmt(v) if (k[i] or truth) else "" for i, v in enumerate(p.xyz)]
        w.writerow([p.name, p.kind, p.first_frame, p.last_frame, *xyz,
                    _fmt(SIGMA_M) if k[0] else "", _fmt(SIGMA_M) if k[2] else ""])  # fmt: skip
    return buf.getvalue()


def _observations_csv(points: Sequence[CalibrationPoint], cameras: Sequence[Camera]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("point", "camera", "x_px", "y_px"))
    for p in points:
        for c in cameras:
            if c.name in p.seen_by:
                w.writerow([p.name, c.name, *(repr(float(v)) for v in c.project(p.xyz))])
    return buf.getvalue()


# ------------------------------------------------------------------------- rendering
class _Sensor:
    """:func:`~gaitfit.synth.scene.apply_sensor`'s vignetting and read noise, fast.

    The vignetting is the same formula; the Gaussian read noise (σ = ``noise_dn``) comes from a
    table of the 256 normal quantiles indexed by random bytes, which after rounding to 8 bits is
    indistinguishable from normal noise and five times faster than drawing normals.
    """

    def __init__(self, settings: SensorSettings, height: int, width: int, rng: np.random.Generator) -> None:
        from scipy.special import ndtri

        yy, xx = np.mgrid[0:height, 0:width]
        r2 = ((xx - (width - 1) / 2) ** 2 + (yy - (height - 1) / 2) ** 2) / (
            (width / 2) ** 2 + (height / 2) ** 2
        )
        self.vignette = (1.0 - settings.vignetting * r2)[..., None].astype(np.float32)
        q = ndtri((np.arange(256) + 0.5) / 256)
        self.table = (q / q.std() * settings.noise_dn).astype(np.float32)
        self.noise_dn, self.rng, self.shape = settings.noise_dn, rng, (height, width, 3)

    def __call__(self, image: NDArray) -> NDArray:
        out = image * self.vignette
        if self.noise_dn > 0:
            out += self.table[np.frombuffer(self.rng.bytes(out.size), np.uint8).reshape(self.shape)]
        return np.clip(out, 0, 255, out=out).astype(np.uint8)


def _add_led(frame: NDArray, p: NDArray) -> None:
    """Add the LED spot centred at the sub-pixel point ``p`` (2,) to ``frame`` (H, W, 3), in place."""
    H, W = frame.shape[:2]
    cx, cy = int(math.floor(p[0])), int(math.floor(p[1]))
    xa, xb = max(cx - _LED_RADIUS_PX, 0), min(cx + _LED_RADIUS_PX + 2, W)
    ya, yb = max(cy - _LED_RADIUS_PX, 0), min(cy + _LED_RADIUS_PX + 2, H)
    if xa >= xb or ya >= yb:
        return
    gx = np.exp(-((np.arange(xa, xb) - p[0]) ** 2) / (2 * LED_SIGMA_PX**2))
    gy = np.exp(-((np.arange(ya, yb) - p[1]) ** 2) / (2 * LED_SIGMA_PX**2))
    frame[ya:yb, xa:xb] += (LED_PEAK_DN * gy[:, None] * gx[None, :])[..., None].astype(np.float32)


def _check_out(root: Path, force: bool) -> None:
    check_output_folder(root)
    if root.exists() and any(root.iterdir()) and not force:
        raise InputError(f"{root}: the folder is not empty; use --force to overwrite")


def synthesize_calibration(
    out: str | Path,
    options: CalibrationSynthOptions = CalibrationSynthOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> CalibrationSynthResult:
    """Write a synthetic calibration folder (docs/calibration.md) into ``out``.

    The truth is laid out first (:func:`_layout`), then every camera's LED and board videos are
    rendered (:func:`_render_videos`) and the tables written (:func:`_write_tables`), all into a
    staging folder that is swapped in at the end (an error or Ctrl-C half way leaves an earlier
    folder as it was, :mod:`gaitfit.io.publish`).

    Parameters
    ----------
    out : str or Path
        The folder; created if missing, and it must be empty unless ``options.force``.
    options : CalibrationSynthOptions
        Rig, sequences, seed, noise (see the module docstring).
    progress : callable, optional
        Called as ``progress(done, total)`` after every frame rendered (all cameras).

    Returns
    -------
    CalibrationSynthResult
        The truth, the rough cameras, the points and the board poses; deterministic for a seed.

    Raises
    ------
    InputError
        A non-empty ``out`` without ``force``, ``--delay`` naming no camera, an unreadable rig or
        one that sees nothing of the walkway.
    """
    opts = options
    t0 = time.perf_counter()
    final = Path(out)
    _check_out(final, opts.force)
    streams = np.random.SeedSequence(opts.seed).spawn(5)  # rig, rough cameras, points, board, noise
    truth = _layout(final, opts, streams[:4])
    texture = None if truth.board is None else BoardTexture(truth.board)
    timings = {"layout_s": time.perf_counter() - t0}
    with staging(final) as root:
        for sub in ("led", "ground_truth") + (("board",) if truth.board is not None else ()):
            (root / sub).mkdir(parents=True, exist_ok=True)
        timings |= _render_videos(root, truth, texture, opts, streams[4], progress)
        _write_tables(root, truth, opts)
        # an earlier calibration of the earlier videos goes with them
        publish(root, final, (*_WRITTEN_DIRS, *_WRITTEN_FILES, *_CALIBRATION_OUTPUTS))
    timings["total_s"] = time.perf_counter() - t0
    log.info("synthesised %d LED + %d board frames × %d cameras in %.1f s", truth.led_frames,
             len(truth.board_poses), len(truth.cameras), timings["total_s"])  # fmt: skip
    return replace(truth, timings_s=timings)


def _layout(
    folder: Path, opts: CalibrationSynthOptions, streams: Sequence[np.random.SeedSequence]
) -> CalibrationSynthResult:
    """The truth, nothing written yet: the rig, the rough cameras, the LED positions, the board poses.

    ``streams`` seed the rig's lenses, the rough cameras, the points and the board poses.
    """
    rng_rig, rng_rough, rng_points, rng_board = (np.random.default_rng(s) for s in streams)
    cameras = _true_cameras(opts, rng_rig)
    names = [c.name for c in cameras]
    if opts.delay is not None and opts.delay not in names:
        raise InputError(f"--delay: no camera {opts.delay!r} (cameras: {', '.join(names)})")
    initial = _rough_cameras(cameras, opts, rng_rough)
    fpp = opts.frames_per_point
    points = _layout_points(cameras, fpp, rng_points)
    for c in cameras:
        n_seen = sum(c.name in p.seen_by for p in points)
        if n_seen < 12:
            log.warning("%s sees only %d of the %d LED positions", c.name, n_seen, len(points))
    board = None if opts.board == "none" else BoardSpec.default(opts.board)
    poses: NDArray = np.zeros((0, 4, 4))
    in_view: tuple[tuple[str, ...], ...] = ()
    if board is not None:
        poses, in_view = board_poses(cameras, board, opts.board_frames, rng_board, BOARD_VOLUME_M)
    return CalibrationSynthResult(
        folder, tuple(cameras), tuple(initial), tuple(points), len(points) * fpp, board, poses, in_view
    )


def _render_videos(
    root: Path,
    truth: CalibrationSynthResult,
    texture: BoardTexture | None,
    opts: CalibrationSynthOptions,
    noise_seed: np.random.SeedSequence,
    progress: Callable[[int, int], None] | None,
) -> dict[str, float]:
    """Every camera's ``led/<cam>.mp4`` and (with a ``texture``) ``board/<cam>.mp4`` under ``root``.

    Each camera's room background is ray cast once; its sensor noise comes from its own stream
    spawned from ``noise_seed``. Returns the seconds spent on backgrounds, LED and board videos.
    """
    cameras = truth.cameras
    total, done = len(cameras) * (truth.led_frames + len(truth.board_poses)), 0

    def rendered() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    room = Room.around(cameras, _walkway_xy())
    sensor_settings = SensorSettings(noise_dn=2.0 * opts.noise)
    noise_rngs = [np.random.default_rng(s) for s in noise_seed.spawn(len(cameras))]
    xyz = np.array([p.xyz for p in truth.points]).reshape(-1, 3)
    timings = {"background_s": 0.0, "led_s": 0.0, "board_s": 0.0}
    for cam, rng in zip(cameras, noise_rngs, strict=True):
        tb = time.perf_counter()
        background = background_image(cam, room, seed=opts.seed)[0].astype(np.float32)
        sensor = _Sensor(sensor_settings, cam.height, cam.width, rng)
        timings["background_s"] += time.perf_counter() - tb
        tl = time.perf_counter()
        delayed = cam.name == opts.delay
        led = _led_frames(cam, background, xyz, opts.frames_per_point, truth.led_frames, delayed)
        _write_video(root / "led" / f"{cam.name}.mp4", cam, opts, led, sensor, rendered)
        timings["led_s"] += time.perf_counter() - tl
        if texture is None:
            continue
        tl = time.perf_counter()
        board = _board_frames(BoardRenderer(cam, texture), background, truth.board_poses)
        _write_video(root / "board" / f"{cam.name}.mp4", cam, opts, board, sensor, rendered)
        timings["board_s"] += time.perf_counter() - tl
    return timings


def _led_frames(
    cam: Camera, background: NDArray, xyz: NDArray, fpp: int, n_frames: int, delayed: bool
) -> Iterator[NDArray]:
    """The LED sequence of ``cam`` before the sensor, frames (H, W, 3) float32 (module docstring).

    Point k of ``xyz`` (P, 3) stands in frames k·fpp … k·fpp + fpp − 1, lit in the even ones (the
    odd ones when ``delayed``: the camera shows frame t − 1 at t).
    """
    proj, drawn = cam.project(xyz), sees(cam, xyz, -float(_LED_RADIUS_PX))
    for f in range(n_frames):
        s = max(f - 1, 0) if delayed else f  # the content this camera shows at frame f
        frame = background.copy()
        if s % 2 == 0 and drawn[s // fpp]:
            _add_led(frame, proj[s // fpp])
        yield frame


def _board_frames(renderer: BoardRenderer, background: NDArray, poses: NDArray) -> Iterator[NDArray]:
    """The board sequence of one camera before the sensor: the board at each pose (B, 4, 4)."""
    for T in poses:
        frame = background.copy()
        renderer.draw(frame, T)
        yield frame


def _write_video(
    path: Path,
    cam: Camera,
    opts: CalibrationSynthOptions,
    frames: Iterable[NDArray],
    sensor: _Sensor,
    rendered: Callable[[], None],
) -> None:
    """Encode ``frames`` through the ``sensor`` into ``path`` (H.264), calling ``rendered`` after each."""
    with VideoWriter(path, opts.fps, cam.width, cam.height, crf=opts.crf) as w:
        for frame in frames:
            w.write(sensor(frame))
            rendered()


def _write_tables(root: Path, truth: CalibrationSynthResult, opts: CalibrationSynthOptions) -> None:
    """The cameras, ``points.csv``, ``board.toml``, ``calibration.toml`` and ``ground_truth/`` tables."""
    gt = root / "ground_truth"
    cameras, points, board = truth.cameras, truth.points, truth.board
    write_cameras_toml(gt / "cameras.toml", {c.name: c for c in cameras})
    write_cameras_toml(root / "initial_cameras.toml", {c.name: c for c in truth.initial})
    atomic_write_text(root / "points.csv", _points_csv(points, truth=False))
    atomic_write_text(gt / "points.csv", _points_csv(points, truth=True))
    atomic_write_text(gt / "observations.csv", _observations_csv(points, cameras))
    if board is not None:
        atomic_write_text(root / "board.toml", tomli_w.dumps(board.to_toml()))
        doc = board_poses_doc(board, truth.board_poses, truth.board_in_view)
        atomic_write_text(gt / "board_poses.json", json.dumps(doc, indent=1))
    names = [c.name for c in cameras]
    calib = {"calibration": {"cameras": names, "fps": float(opts.fps), "interior": ["c", "h"]}}
    atomic_write_text(root / "calibration.toml", tomli_w.dumps(calib))
    meta = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items() if k != "force"}
    meta |= {"software_version": gaitfit.__version__, "delayed_camera": opts.delay}
    atomic_write_text(gt / "synth.json", json.dumps(meta, indent=1))
