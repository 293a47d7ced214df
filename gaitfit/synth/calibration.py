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

Board frame (``ground_truth/board_poses.json``)
-----------------------------------------------
``T_world_board`` (4 × 4) maps board coordinates to world coordinates (metres). Board coordinates
are OpenCV's: x along the columns, y along the rows (down the printed image), z = x × y into the
printed face, z = 0 on the face. The origin is, for a ChArUco board, the outer top-left corner of
the square grid, chessboard corner id k = j·(columns − 1) + i lying at ((i + 1)·s, (j + 1)·s, 0)
(``CharucoBoard.getChessboardCorners()``); for a checkerboard the first inner corner, corner
k = j·columns + i at (i·s, j·s, 0). The board frame of ``docs/calibration.md`` (x along the
columns, y against the rows, z out of the face) is ``T_world_board · diag(1, −1, −1, 1)``.

Frame 0, the ``origin_frame``, lies face up on the floor with the board origin at the walkway
centre, the world origin: ``T_world_board = diag(1, −1, −1, 1)``, a 180° rotation about x, so
board +x is world +x and board +y is world −y. Its board frame in the sense of
``docs/calibration.md`` is therefore exactly the world (floor) frame of the truth. The other
frames hold the board in the walking volume (centre x ∈ [−1.5, 1.5], y ∈ [−0.5, 0.5],
z ∈ [0.4, 1.6] m), roughly upright (in-plane turn ≤ 30°), its face turned towards one camera or
towards the bisector of a pair of cameras that can share it, tilted by up to 40°.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import tomli_w
from numpy.typing import NDArray

import gaitfit
from gaitfit.camera import Camera, read_cameras, undistort, write_cameras_toml
from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text, check_output_folder
from gaitfit.io.publish import publish, staging
from gaitfit.io.video import VideoWriter
from gaitfit.synth.scene import (
    LIGHT_DIR,
    Room,
    SensorSettings,
    background_image,
    check_rig_sees_walkway,
    default_rig,
)

__all__ = [
    "POINT_COLUMNS",
    "BoardSpec",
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
SIGMA_M = 0.001
LED_SIGMA_PX = 0.8
LED_PEAK_DN = 150.0
_LED_RADIUS_PX = 4  # the spot is evaluated on ±4 px (5σ) around its centre
_EDGE_PX = 4.0  # a point counts as seen this far inside the image (a 5×5 window fits)
_SUPERSAMPLE = 3  # board samples per pixel and axis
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
class BoardSpec:
    """A calibration board as ``board.toml`` describes it, plus its white margin.

    ``columns``/``rows`` are squares for a ChArUco board and inner corners for a checkerboard
    (docs/calibration.md); lengths in metres.
    """

    type: str
    columns: int
    rows: int
    square_m: float
    marker_m: float | None = None
    dictionary: str | None = None
    margin_m: float = 0.05

    @classmethod
    def default(cls, kind: str) -> BoardSpec:
        """The board of ``--board charuco`` (7 × 5 squares of 0.15 m) or ``checkerboard`` (9 × 6 of 0.12 m).

        Squares this large keep the ArUco cells ≥ 2.5 px wide at the 5 m of the default rig.
        """
        if kind == "charuco":
            return cls("charuco", 7, 5, 0.15, 0.11, "DICT_4X4_1000")
        return cls("checkerboard", 9, 6, 0.12)

    def opencv_board(self):  # noqa: ANN201 - cv2.aruco.CharucoBoard
        """The ChArUco board as OpenCV builds it (ChArUco only)."""
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, str(self.dictionary)))
        return cv2.aruco.CharucoBoard((self.columns, self.rows), self.square_m, self.marker_m, dictionary)

    def object_points(self) -> NDArray:
        """Corner coordinates in the board frame (module docstring), shape (N, 3), metres, in id order."""
        s = self.square_m
        nx, ny, first = (
            (self.columns - 1, self.rows - 1, 1) if self.type == "charuco" else (self.columns, self.rows, 0)
        )
        j, i = np.mgrid[0:ny, 0:nx]
        return np.stack([(i.ravel() + first) * s, (j.ravel() + first) * s, np.zeros(nx * ny)], axis=-1)

    def extent(self) -> tuple[float, float, float, float]:
        """The physical board with its margin in board coordinates: x0, x1, y0, y1 (m)."""
        s, m = self.square_m, self.margin_m
        if self.type == "charuco":
            return -m, self.columns * s + m, -m, self.rows * s + m
        return -s - m, self.columns * s + m, -s - m, self.rows * s + m

    def to_toml(self) -> dict:
        """The ``[board]`` table of ``board.toml``.

        No ``origin_frame``: the floor board of frame 0 is seen too obliquely by cameras 1 m high
        to be detected, so a board-only calibration takes the frame most cameras see.
        """
        table: dict = {
            "type": self.type,
            "columns": self.columns,
            "rows": self.rows,
            "square_m": self.square_m,
        }
        if self.type == "charuco":
            table |= {"marker_m": self.marker_m, "dictionary": self.dictionary, "inverted": False}
        return {"board": table}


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


def _sees(cam: Camera, xyz: NDArray, edge_px: float = _EDGE_PX) -> NDArray:
    """Whether points (..., 3) lie in front of ``cam`` and ``edge_px`` inside its image."""
    p = cam.project(xyz)
    inside = (p[..., 0] >= edge_px) & (p[..., 0] <= cam.width - 1 - edge_px)
    inside &= (p[..., 1] >= edge_px) & (p[..., 1] <= cam.height - 1 - edge_px)
    return cam.in_front(xyz) & inside


# ---------------------------------------------------------------------------- points
def _layout_points(cameras: Sequence[Camera], fpp: int, rng: np.random.Generator) -> list[CalibrationPoint]:
    """The LED positions (module docstring); seeded ones are redrawn until two cameras see them."""
    need = min(2, len(cameras))
    x0, x1 = WALKWAY_X_M
    specs: list[tuple[str, str, Callable[[], NDArray]]] = []

    def fixed(xyz: Sequence[float]) -> Callable[[], NDArray]:
        return lambda: np.array(xyz, dtype=float)

    # the points spread across the whole floor the cameras see (y ±1.5 m) and up to head height:
    # depth differences within each view are what separate the camera constant from the distance
    for i, x in enumerate(np.arange(x0, x1 + 1e-9, 0.5)):
        for j, y in enumerate((-1.5, -0.5, 0.5, 1.5)):
            specs.append((f"grid_{i}_{j}", "control", fixed((x, y, 0.0))))
    for k, (x, y) in enumerate(((-1.0, -0.5), (1.0, 0.5), (-1.0, 1.5), (1.0, -1.5))):
        for z in (0.5, 1.0, 1.5):
            specs.append((f"plumb_{k}_{round(100 * z):03d}", "control", fixed((x, y, z))))
    for k, z in enumerate((0.3, 0.8, 1.2, 1.7)):
        specs.append(
            (f"height_{k}", "height", lambda z=z: np.array([rng.uniform(x0, x1), rng.uniform(-1.2, 1.2), z]))
        )
    for k in range(2):
        specs.append((f"plan_{k}", "planimetric", lambda: rng.uniform([x0, -1.2, 0.6], [x1, 1.2, 1.6])))
    n_tie = 16  # a Latin hypercube: one tie point per sixteenth of each axis
    lo, hi = np.array([x0, -1.5, 0.1]), np.array([x1, 1.5, 1.9])
    strata = np.stack([rng.permutation(n_tie) for _ in range(3)], axis=-1)
    for k in range(n_tie):
        cell = lo + (hi - lo) * strata[k] / n_tie
        specs.append((f"tie_{k:02d}", "tie", lambda cell=cell: cell + (hi - lo) / n_tie * rng.random(3)))

    points: list[CalibrationPoint] = []
    for name, kind, draw in specs:
        for _ in range(1 if kind == "control" else 200):
            xyz = draw()
            seen = tuple(c.name for c in cameras if _sees(c, xyz))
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


# ----------------------------------------------------------------------------- board
def _rodrigues(axis: NDArray, angle: float) -> NDArray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def _corners_world(board: BoardSpec, T: NDArray) -> NDArray:
    x0, x1, y0, y1 = board.extent()
    c = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)
    return c @ T[:3, :3].T + T[:3, 3]


def _in_view(cam: Camera, board: BoardSpec, T: NDArray, max_deg: float = 75.0) -> bool:
    """The whole board inside the image and its face turned towards the camera (≤ ``max_deg``)."""
    corners = _corners_world(board, T)
    to_cam = cam.position - corners.mean(axis=0)
    facing = float(-T[:3, 2] @ to_cam) > math.cos(math.radians(max_deg)) * np.linalg.norm(to_cam)
    return facing and bool(np.all(_sees(cam, corners, 1.0)))


def _board_poses(
    cameras: Sequence[Camera], board: BoardSpec, n: int, rng: np.random.Generator
) -> tuple[NDArray, tuple[tuple[str, ...], ...]]:
    """Board poses T_world_board (n, 4, 4): frame 0 on the floor, then poses facing cameras or pairs."""
    x0, x1, y0, y1 = board.extent()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    lo, hi = np.array([WALKWAY_X_M[0], -0.5, 0.4]), np.array([WALKWAY_X_M[1], 0.5, 1.6])
    pos = np.array([c.position for c in cameras])

    def angle_between(ij: tuple[int, ...], centre: NDArray) -> float:
        d = pos[list(ij)] - centre
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return math.degrees(math.acos(np.clip(d[0] @ d[-1], -1, 1)))

    probe = rng.uniform(lo, hi, (64, 3))
    pairs = [
        (i, j) for i in range(len(cameras)) for j in range(i + 1, len(cameras))
        if min(angle_between((i, j), p) for p in probe) <= 120.0
    ]  # fmt: skip
    targets: list[tuple[int, ...]] = []
    for k in range(max(len(cameras), len(pairs))):  # singles and pairs alternate
        targets += [(k % len(cameras),)] + ([pairs[k % len(pairs)]] if pairs else [])

    poses = [np.diag([1.0, -1.0, -1.0, 1.0])]  # the origin frame: face up at the world origin
    for f in range(1, n):
        target = targets[(f - 1) % len(targets)]
        T = poses[0]
        for _ in range(60):
            cands = rng.uniform(lo, hi, (24, 3))
            ang = np.array([angle_between(target, p) for p in cands])
            ok = np.flatnonzero(ang <= ang.min() + 20.0)
            centre, a = cands[ok[0]], float(ang[ok[0]])
            d = pos[list(target)] - centre
            n0 = (d / np.linalg.norm(d, axis=-1, keepdims=True)).sum(axis=0)
            n0 /= np.linalg.norm(n0)
            axis = np.cross(n0, rng.normal(size=3))
            axis /= np.linalg.norm(axis)
            max_tilt = 40.0 if len(target) == 1 else float(np.clip(65.0 - a / 2, 0.0, 40.0))
            normal = _rodrigues(axis, math.radians(rng.uniform(0, max_tilt))) @ n0
            z = -normal  # OpenCV's board z points into the face
            down = np.array([0.0, 0.0, -1.0]) - z * -z[2]
            if np.linalg.norm(down) < 1e-6:
                down = np.array([1.0, 0.0, 0.0]) - z * z[0]
            y = down / np.linalg.norm(down)
            R = np.column_stack([np.cross(y, z), y, z]) @ _rodrigues(
                np.array([0.0, 0.0, 1.0]), math.radians(rng.uniform(-30.0, 30.0))
            )
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, centre - R @ centre_b
            if all(_in_view(cameras[i], board, T) for i in target):
                break
        poses.append(T)
    seen = tuple(tuple(c.name for c in cameras if _in_view(c, board, T)) for T in poses)
    return np.array(poses), seen


class _BoardTexture:
    """The printed board as a mip-map of float32 grey images (0 black … 255 white), board metres → texels."""

    def __init__(self, board: BoardSpec, square_px: int = 300) -> None:
        self.board = board
        self.ppm = square_px / board.square_m
        margin_px = round(board.margin_m * self.ppm)
        if board.type == "charuco":
            img = board.opencv_board().generateImage(
                (board.columns * square_px, board.rows * square_px), marginSize=0, borderBits=1
            )
        else:
            j, i = np.mgrid[0 : (board.rows + 1) * square_px, 0 : (board.columns + 1) * square_px]
            img = np.where((i // square_px + j // square_px) % 2 == 0, 0, 255).astype(np.uint8)
        img = cv2.copyMakeBorder(img, *(4 * [margin_px]), cv2.BORDER_CONSTANT, value=255)
        pad = [(-s) % 32 for s in img.shape]
        img = cv2.copyMakeBorder(img, 0, pad[0], 0, pad[1], cv2.BORDER_CONSTANT, value=255)
        # board coordinates of the image's outer corner (a checkerboard's origin is its first inner corner)
        self.x0 = self.y0 = -margin_px / self.ppm - (0.0 if board.type == "charuco" else board.square_m)
        self.levels = [img.astype(np.float32)]
        for _ in range(5):
            self.levels.append(cv2.pyrDown(self.levels[-1]))

    def sample(self, xb: NDArray, yb: NDArray, texel_m: float) -> NDArray:
        """Bilinear look-up at board coordinates (m) on the coarsest level with texels ≤ ``texel_m``."""
        level = int(np.clip(math.floor(math.log2(max(texel_m * self.ppm, 1.0))), 0, len(self.levels) - 1))
        # pyrDown centres texel i of level L on texel 2^L·i of level 0
        mx = (((xb - self.x0) * self.ppm - 0.5) / 2**level).astype(np.float32)
        my = (((yb - self.y0) * self.ppm - 0.5) / 2**level).astype(np.float32)
        return cv2.remap(self.levels[level], mx, my, cv2.INTER_LINEAR, borderValue=255.0)


class _BoardRenderer:
    """Ray-traces the board into one camera's frames (distortion included), board area only."""

    def __init__(self, cam: Camera, texture: _BoardTexture) -> None:
        self.cam, self.tex = cam, texture
        self.undist: NDArray | None = None
        if cam.distortion is not None:  # undistorted coordinates on the pixel grid −1 … W, −1 … H
            py, px = np.mgrid[-1 : cam.height + 1, -1 : cam.width + 1].astype(float)
            ud = np.stack([(cam.h[0] - px) / cam.c, (cam.h[1] - py) / (cam.c * cam.s_y)], axis=-1)
            self.undist = undistort(ud, cam.distortion, iterations=8)  # Newton: quadratic convergence

    def _normalised(self, px: NDArray, py: NDArray) -> tuple[NDArray, NDArray]:
        cam = self.cam
        if self.undist is None:
            return (cam.h[0] - px) / cam.c, (cam.h[1] - py) / (cam.c * cam.s_y)
        gx, gy = px + 1.0, py + 1.0  # bilinear in the grid (the map is smooth at sub-pixel scale)
        ix = np.clip(np.floor(gx).astype(int), 0, cam.width)
        iy = np.clip(np.floor(gy).astype(int), 0, cam.height)
        fx, fy = (gx - ix)[..., None], (gy - iy)[..., None]
        m = self.undist
        uv = (m[iy, ix] * (1 - fx) + m[iy, ix + 1] * fx) * (1 - fy) + (
            m[iy + 1, ix] * (1 - fx) + m[iy + 1, ix + 1] * fx
        ) * fy
        return uv[..., 0], uv[..., 1]

    def draw(self, frame: NDArray, T: NDArray) -> None:
        """Composite the board with pose ``T`` (T_world_board) into ``frame`` (H, W, 3) float32, in place."""
        cam, board = self.cam, self.tex.board
        W, H = cam.width, cam.height
        x0, x1, y0, y1 = board.extent()
        t = np.linspace(0, 1, 17)[:, None]
        c = _corners_world(board, T)
        outline = np.concatenate([c[k] + t * (c[(k + 1) % 4] - c[k]) for k in range(4)])
        texel_m = 0.0
        if np.all(cam.in_front(outline)):
            p = cam.project(outline)
            lo, hi = np.floor(p.min(axis=0)) - 2, np.ceil(p.max(axis=0)) + 2
            edges = np.linalg.norm(p[[16, 33, 50, 67]] - p[[0, 17, 34, 51]], axis=-1)
            px_per_m = float(np.max(edges / np.array([x1 - x0, y1 - y0, x1 - x0, y1 - y0])))
            texel_m = 1.0 / (_SUPERSAMPLE * max(px_per_m, 1e-9))
            bx0, by0 = int(max(lo[0], 0)), int(max(lo[1], 0))
            bx1, by1 = int(min(hi[0], W - 1)), int(min(hi[1], H - 1))
        else:
            bx0, by0, bx1, by1 = 0, 0, W - 1, H - 1
        if bx1 < bx0 or by1 < by0:
            return
        S = _SUPERSAMPLE
        sx = bx0 - 0.5 + (np.arange((bx1 - bx0 + 1) * S) + 0.5) / S
        sy = by0 - 0.5 + (np.arange((by1 - by0 + 1) * S) + 0.5) / S
        px, py = np.meshgrid(sx, sy)
        u, v = self._normalised(px, py)
        R, tb = T[:3, :3], T[:3, 3]
        M = R.T @ cam.R_world_cam  # camera → board directions
        o = R.T @ (cam.position - tb)
        d = [M[k, 2] - M[k, 0] * u - M[k, 1] * v for k in range(3)]  # d_cam = (−u, −v, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -o[2] / d[2]
        xb, yb = o[0] + s * d[0], o[1] + s * d[1]
        on = (s > 0) & (xb >= x0) & (xb <= x1) & (yb >= y0) & (yb <= y1)
        if not on.any():
            return
        lambert = float(-R[:, 2] @ LIGHT_DIR)
        if o[2] < 0:  # the camera is on the printed side: ink 7 %, paper 85 % of white
            ink = 18.0 + (217.0 - 18.0) / 255.0 * self.tex.sample(xb, yb, texel_m)
            grey = ink * (0.75 + 0.25 * max(lambert, 0.0))
        else:
            grey = np.full(xb.shape, 128.0 * (0.75 + 0.25 * max(-lambert, 0.0)))
        hb, wb = by1 - by0 + 1, bx1 - bx0 + 1
        cover = on.reshape(hb, S, wb, S).mean(axis=(1, 3))
        value = np.where(on, grey, 0.0).reshape(hb, S, wb, S).mean(axis=(1, 3))
        region = frame[by0 : by1 + 1, bx0 : bx1 + 1]
        region *= (1.0 - cover)[..., None].astype(np.float32)
        region += value[..., None].astype(np.float32)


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
    streams = np.random.SeedSequence(opts.seed).spawn(5)
    rng_rig, rng_rough, rng_points, rng_board = (np.random.default_rng(s) for s in streams[:4])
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
    poses, in_view = (np.zeros((0, 4, 4)), ())
    if board is not None:
        poses, in_view = _board_poses(cameras, board, opts.board_frames, rng_board)
        texture = _BoardTexture(board)
    timings = {"layout_s": time.perf_counter() - t0}

    # written into a staging folder inside OUT and swapped in at the end: an error or Ctrl-C half
    # way leaves an earlier folder as it was (gaitfit.io.publish)
    with staging(final) as root:
        for sub in ("led", "ground_truth") + (("board",) if board is not None else ()):
            (root / sub).mkdir(parents=True, exist_ok=True)

        n_led = len(points) * fpp
        total, done = len(cameras) * (n_led + len(poses)), 0
        room = Room.around(cameras, _walkway_xy())
        sensor_settings = SensorSettings(noise_dn=2.0 * opts.noise)
        noise_rngs = [np.random.default_rng(s) for s in streams[4].spawn(len(cameras))]
        xyz = np.array([p.xyz for p in points]).reshape(-1, 3)
        timings |= {"background_s": 0.0, "led_s": 0.0, "board_s": 0.0}
        for cam, rng in zip(cameras, noise_rngs, strict=True):
            tb = time.perf_counter()
            background = background_image(cam, room, seed=opts.seed)[0].astype(np.float32)
            sensor = _Sensor(sensor_settings, cam.height, cam.width, rng)
            timings["background_s"] += time.perf_counter() - tb
            tl = time.perf_counter()
            proj, drawn = cam.project(xyz), _sees(cam, xyz, -float(_LED_RADIUS_PX))
            delayed = cam.name == opts.delay
            with VideoWriter(
                root / "led" / f"{cam.name}.mp4", opts.fps, cam.width, cam.height, crf=opts.crf
            ) as w:
                for f in range(n_led):
                    s = max(f - 1, 0) if delayed else f  # the content this camera shows at frame f
                    frame = background.copy()
                    if s % 2 == 0 and drawn[s // fpp]:
                        _add_led(frame, proj[s // fpp])
                    w.write(sensor(frame))
                    done += 1
                    if progress is not None:
                        progress(done, total)
            timings["led_s"] += time.perf_counter() - tl
            if board is None:
                continue
            tl = time.perf_counter()
            renderer = _BoardRenderer(cam, texture)
            with VideoWriter(
                root / "board" / f"{cam.name}.mp4", opts.fps, cam.width, cam.height, crf=opts.crf
            ) as w:
                for T in poses:
                    frame = background.copy()
                    renderer.draw(frame, T)
                    w.write(sensor(frame))
                    done += 1
                    if progress is not None:
                        progress(done, total)
            timings["board_s"] += time.perf_counter() - tl

        gt = root / "ground_truth"
        write_cameras_toml(gt / "cameras.toml", {c.name: c for c in cameras})
        write_cameras_toml(root / "initial_cameras.toml", {c.name: c for c in initial})
        atomic_write_text(root / "points.csv", _points_csv(points, truth=False))
        atomic_write_text(gt / "points.csv", _points_csv(points, truth=True))
        atomic_write_text(gt / "observations.csv", _observations_csv(points, cameras))
        if board is not None:
            atomic_write_text(root / "board.toml", tomli_w.dumps(board.to_toml()))
            doc = {
                "convention": (
                    "T_world_board maps OpenCV board coordinates (x along the columns, y along the rows, "
                    "z into the printed face) to world coordinates in metres; object_points_m are the "
                    "corners in id order (ChArUco: getChessboardCorners(), origin the outer top-left "
                    "corner of the squares; checkerboard: origin the first inner corner). The board frame "
                    "of docs/calibration.md is T_world_board @ diag(1, -1, -1, 1)."
                ),
                "board": asdict(board),
                "origin_frame": 0,
                "object_points_m": board.object_points().tolist(),
                "frames": [
                    {"frame": k, "T_world_board": T.tolist(), "in_view": list(v)}
                    for k, (T, v) in enumerate(zip(poses, in_view, strict=True))
                ],
            }
            atomic_write_text(gt / "board_poses.json", json.dumps(doc, indent=1))
        calib = {"calibration": {"cameras": names, "fps": float(opts.fps), "interior": ["c", "h"]}}
        atomic_write_text(root / "calibration.toml", tomli_w.dumps(calib))
        meta = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items() if k != "force"}
        meta |= {"software_version": gaitfit.__version__, "delayed_camera": opts.delay}
        atomic_write_text(gt / "synth.json", json.dumps(meta, indent=1))
        # an earlier calibration of the earlier videos goes with them
        publish(root, final, (*_WRITTEN_DIRS, *_WRITTEN_FILES, *_CALIBRATION_OUTPUTS))
    timings["total_s"] = time.perf_counter() - t0
    log.info("synthesised %d LED + %d board frames × %d cameras in %.1f s", n_led, len(poses), len(cameras),
             timings["total_s"])  # fmt: skip
    return CalibrationSynthResult(
        final, tuple(cameras), tuple(initial), tuple(points), n_led, board, poses, in_view, timings
    )
