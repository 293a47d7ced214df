"""The board sequences of ``gaitfit synth-calibration``: the board, its poses and its ray-traced image.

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
frames hold the board in the walking volume (``volume_m`` of :func:`board_poses`; that of
synth-calibration: centre x ∈ [−1.5, 1.5], y ∈ [−0.5, 0.5], z ∈ [0.4, 1.6] m), roughly upright
(in-plane turn ≤ 30°), its face turned towards one camera or towards the bisector of a pair of
cameras that can share it, tilted by up to 40°.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from gaitfit.camera import Camera, undistort
from gaitfit.synth.scene import LIGHT_DIR, sees

__all__ = ["BoardRenderer", "BoardSpec", "BoardTexture", "board_poses", "board_poses_doc"]

_SUPERSAMPLE = 3  # board samples per pixel and axis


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
    return facing and bool(np.all(sees(cam, corners, 1.0)))


def board_poses(
    cameras: Sequence[Camera],
    board: BoardSpec,
    n: int,
    rng: np.random.Generator,
    volume_m: tuple[Sequence[float], Sequence[float]],
) -> tuple[NDArray, tuple[tuple[str, ...], ...]]:
    """Board poses T_world_board (n, 4, 4): frame 0 on the floor, then poses facing cameras or pairs.

    ``volume_m`` is the box (lowest x, y, z; highest x, y, z) in metres that holds the board
    centres after frame 0. Returns the poses and, per pose, the cameras that see the board face-on.
    """
    x0, x1, y0, y1 = board.extent()
    centre_b = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    lo, hi = np.array(volume_m[0]), np.array(volume_m[1])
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


class BoardTexture:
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
        m = margin_px
        img = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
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


class BoardRenderer:
    """Ray-traces the board into one camera's frames (distortion included), board area only."""

    def __init__(self, cam: Camera, texture: BoardTexture) -> None:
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


def board_poses_doc(board: BoardSpec, poses: NDArray, in_view: Sequence[Sequence[str]]) -> dict:
    """The content of ``ground_truth/board_poses.json``: the convention, the board and every pose.

    ``poses`` (B, 4, 4) T_world_board and ``in_view`` per pose the cameras seeing it, as
    :func:`board_poses` gives them.
    """
    return {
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
