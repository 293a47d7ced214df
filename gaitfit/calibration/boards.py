"""Calibration boards (checkerboard, ChArUco): description files, detection, intrinsics, a first rig.

The board half of ``gaitfit calibrate`` (docs/calibration.md, app. G) up to the bundle adjustment:

1. :func:`read_board` reads ``board.toml``, caliscope's ``charuco.toml`` or OpenCV's
   ``checkerboard.xml`` into a :class:`Board`;
2. :func:`detect_board` / :func:`detect_board_video` find its corners (OpenCV's detectors);
3. :func:`calibrate_intrinsics` calibrates each camera's lens (``cv2.calibrateCamera``);
4. :func:`board_poses` and :func:`initial_rig` give every camera's pose and every board pose in the
   world frame of the board at ``origin_frame``: the starting values of the bundle.

Conventions
-----------
- Board frame (OpenCV's): x along the columns, y along the rows (down the printed image), z = x × y
  *into* the printed face; corner ids 0 … C−1 row by row (``CharucoBoard.getChessboardCorners``;
  a checkerboard corner (i, j) is id j·columns + i at (i·square, j·square, 0)).
- World frame of a board calibration: the board at ``origin_frame`` with x along its columns, y
  against its rows and z out of its face, so T_world_board(origin) = diag(1, −1, −1).
- Pixels: origin at the centre of the top-left pixel (DESIGN §3). OpenCV's corner detectors and
  ``cornerSubPix`` sample pixel (x, y) at integer coordinates, i.e. the same convention: no shift.
- T_a_b maps b coordinates to a coordinates (4 × 4); camera frames here are OpenCV's (x right,
  y down, z forward) until :func:`initial_rig` converts them with ``Camera.from_opencv``.
- RMS values are OpenCV's: sqrt(mean over corners of the squared 2D reprojection distance), px.

A checkerboard whose square colours are symmetric under a half turn (columns + rows even, e.g.
the 8 × 6 UU board) cannot tell its two ends apart: :func:`detect_board` then numbers it from the
end nearest the image's top-left, so cameras on opposite sides may disagree; use a ChArUco board
or a checkerboard with columns + rows odd for multi-camera calibration.
"""

from __future__ import annotations

import math
import os
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gaitfit.camera.model import Camera
from gaitfit.errors import CalibrationError, InputError, MeasurementError
from gaitfit.geometry.transforms import invert_rigid

__all__ = [
    "Board",
    "BoardDetections",
    "Intrinsics",
    "board_poses",
    "calibrate_intrinsics",
    "corner_rms",
    "detect_board",
    "detect_board_video",
    "initial_rig",
    "read_board",
]

#: A ChArUco view is kept with at least this many corners (and used for intrinsics and poses).
MIN_CHARUCO_CORNERS = 6
#: Intrinsics need the board in at least this many distinct positions.
MIN_VIEWS = 4
#: Two views are the same position when their shared corners move less than this fraction of the
#: image diagonal on average (a board lying still, a video paused).
_DISTINCT_FRACTION = 0.002
#: T_world_board at the origin frame: x along the columns, y against the rows, z out of the face.
_WORLD_FROM_BOARD = np.diag([1.0, -1.0, -1.0, 1.0])
#: findChessboardCornersSB's corners are refined by cornerSubPix when they lie at least this far apart.
_SB_REFINE_SPACING_PX = 12.0
_BOARD_KEYS = ("type", "columns", "rows", "square_m", "marker_m", "dictionary", "inverted", "origin_frame")
_INCHES_PER_CM = 0.393701  # caliscope's conversion of board sizes given in inches


# --------------------------------------------------------------------------------------- board
@dataclass(frozen=True)
class Board:
    """A planar calibration board.

    Parameters
    ----------
    type : {"charuco", "checkerboard"}
        The pattern.
    columns, rows : int
        ChArUco: squares across and down; checkerboard: inner corners across and down.
    square_m : float
        Edge of one square, metres.
    marker_m : float or None
        Edge of an ArUco marker, metres (ChArUco only, smaller than ``square_m``).
    dictionary : str or None
        OpenCV predefined dictionary name, e.g. ``"DICT_4X4_1000"`` (ChArUco only).
    inverted : bool
        The board is printed white on black (the image is inverted before detection).
    origin_frame : int or None
        The frame whose board pose defines the world frame (None: chosen by :func:`initial_rig`).

    Raises
    ------
    CalibrationError
        A field is out of range; the message names it.
    """

    type: Literal["charuco", "checkerboard"]
    columns: int
    rows: int
    square_m: float
    marker_m: float | None = None
    dictionary: str | None = None
    inverted: bool = False
    origin_frame: int | None = None

    def __post_init__(self) -> None:
        if self.type not in ("charuco", "checkerboard"):
            raise CalibrationError(f"board type must be 'charuco' or 'checkerboard', got {self.type!r}")
        for key in ("columns", "rows"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
                raise CalibrationError(f"board {key} must be an integer ≥ 2, got {value!r}")
            object.__setattr__(self, key, int(value))
        _positive("square_m", self.square_m)
        object.__setattr__(self, "square_m", float(self.square_m))
        if not isinstance(self.inverted, bool | np.bool_):
            raise CalibrationError(f"board inverted must be true or false, got {self.inverted!r}")
        object.__setattr__(self, "inverted", bool(self.inverted))
        if self.origin_frame is not None:
            of = self.origin_frame
            if isinstance(of, bool) or not isinstance(of, int | np.integer) or of < 0:
                raise CalibrationError(f"board origin_frame must be an integer ≥ 0, got {of!r}")
            object.__setattr__(self, "origin_frame", int(of))
        if self.type == "checkerboard":
            for key in ("marker_m", "dictionary"):
                if getattr(self, key) is not None:
                    raise CalibrationError(f"board {key} applies to ChArUco boards only")
            return
        if self.marker_m is None or self.dictionary is None:
            missing = "marker_m" if self.marker_m is None else "dictionary"
            raise CalibrationError(f"a ChArUco board needs {missing}")
        _positive("marker_m", self.marker_m)
        object.__setattr__(self, "marker_m", float(self.marker_m))
        if self.marker_m >= self.square_m:
            raise CalibrationError(
                f"board marker_m ({self.marker_m:g}) must be smaller than square_m ({self.square_m:g})"
            )
        import cv2

        if not isinstance(self.dictionary, str) or not isinstance(
            getattr(cv2.aruco, self.dictionary, None), int
        ):
            raise CalibrationError(f"board dictionary {self.dictionary!r} is not an OpenCV ArUco dictionary")

    @property
    def n_corners(self) -> int:
        """Number C of corners (ChArUco: inner chessboard corners)."""
        if self.type == "charuco":
            return (self.columns - 1) * (self.rows - 1)
        return self.columns * self.rows

    @property
    def corner_grid(self) -> tuple[int, int]:
        """Corners across and down: ``(nx, ny)`` with C = nx·ny, id = j·nx + i."""
        if self.type == "charuco":
            return self.columns - 1, self.rows - 1
        return self.columns, self.rows

    def object_points(self) -> NDArray:
        """Board-frame coordinates of the corners, ids 0 … C−1.

        Returns
        -------
        ndarray, shape (C, 3)
            Metres; z = 0. ChArUco: OpenCV's ``getChessboardCorners()`` (first corner at
            (square, square)); checkerboard: corner (i, j) at (i·square, j·square).
        """
        if self.type == "charuco":
            return np.asarray(_charuco(self)[0].getChessboardCorners(), dtype=float).reshape(-1, 3)
        nx, ny = self.corner_grid
        i, j = np.meshgrid(np.arange(nx), np.arange(ny))
        return np.stack([i.ravel(), j.ravel(), np.zeros(nx * ny)], axis=1) * np.array(
            [self.square_m, self.square_m, 1.0]
        )


def _positive(name: str, value: Any) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or value <= 0
    ):
        raise CalibrationError(f"board {name} must be a positive number of metres, got {value!r}")


@lru_cache(maxsize=8)
def _charuco_cached(columns: int, rows: int, square: float, marker: float, dictionary: str) -> tuple:
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    board = cv2.aruco.CharucoBoard((columns, rows), square, marker, d)
    return board, cv2.aruco.CharucoDetector(board)


def _charuco(board: Board) -> tuple:
    """OpenCV's CharucoBoard and CharucoDetector for a ChArUco :class:`Board` (cached)."""
    return _charuco_cached(board.columns, board.rows, board.square_m, float(board.marker_m or 0.0),
                           str(board.dictionary))  # fmt: skip


# --------------------------------------------------------------------------------- reading
def read_board(path: str | os.PathLike[str]) -> Board:
    """Read a board description: ``board.toml``, caliscope's ``charuco.toml`` or ``checkerboard.xml``.

    - ``board.toml``: a ``[board]`` table with the fields of :class:`Board` (docs/calibration.md);
      unknown keys are rejected.
    - caliscope (``charuco.toml``, or the ``[charuco]`` table of its ``config.toml``): ``columns``,
      ``rows``, ``square_size_override_cm`` (else the largest square fitting ``board_width`` ×
      ``board_height`` in ``units``), ``aruco_scale`` (marker / square), ``dictionary``,
      ``inverted``; other caliscope keys are ignored.
    - OpenCV XML: ``CheckerBoardWidth``, ``CheckerBoardHeight`` (inner corners) and
      ``CheckerBoardSquareSize`` (mm).

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    Board

    Raises
    ------
    CalibrationError
        ``"<path>: <problem>"`` for a missing or unreadable file, a missing or unknown key, or a
        value out of range.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot be read ({exc.__class__.__name__}: {exc})") from None
    try:
        if p.suffix.lower() == ".xml" or text.lstrip().startswith("<"):
            return _board_from_xml(text)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CalibrationError(f"not valid TOML ({exc})") from None
        if "board" in data:
            return _board_from_ours(data)
        if isinstance(data.get("charuco"), dict):
            return _board_from_caliscope(data["charuco"])
        if "square_size_override_cm" in data or "aruco_scale" in data:
            return _board_from_caliscope(data)
        raise CalibrationError("no [board] table (nor a caliscope charuco description)")
    except CalibrationError as exc:
        raise CalibrationError(f"{p}: {exc}") from None


def _board_from_ours(data: dict[str, Any]) -> Board:
    extra = sorted(set(data) - {"board"})
    if extra:
        raise CalibrationError(f"unknown table or key {extra[0]!r} (only [board] is allowed)")
    table = data["board"]
    if not isinstance(table, dict):
        raise CalibrationError("'board' must be a table")
    unknown = sorted(set(table) - set(_BOARD_KEYS))
    if unknown:
        raise CalibrationError(f"[board] has unknown key {unknown[0]!r} (allowed: {', '.join(_BOARD_KEYS)})")
    for key in ("type", "columns", "rows", "square_m"):
        if key not in table:
            raise CalibrationError(f"[board] is missing {key!r}")
    try:
        return Board(**table)
    except CalibrationError as exc:
        raise CalibrationError(f"[board] {exc}") from None


def _board_from_caliscope(table: dict[str, Any]) -> Board:
    for key in ("columns", "rows", "dictionary"):
        if key not in table:
            raise CalibrationError(f"caliscope charuco description is missing {key!r}")
    if table.get("legacy_pattern", False) and int(table["rows"]) % 2 == 0:
        raise CalibrationError("legacy ChArUco patterns with an even number of rows are not supported")
    scale = table.get("aruco_scale", 0.75)
    cm = table.get("square_size_override_cm")
    if cm is None:
        try:
            w, h = float(table["board_width"]), float(table["board_height"])
        except (KeyError, TypeError, ValueError):
            raise CalibrationError(
                "caliscope charuco description needs square_size_override_cm or board_width/board_height"
            ) from None
        if table.get("units", "inch") == "inch":
            w, h = w / _INCHES_PER_CM, h / _INCHES_PER_CM
        cm = min(h / int(table["rows"]), w / int(table["columns"]))
    try:
        # rounded so that 5.4 cm reads as 0.054 m, not 0.054000000000000006
        square = round(float(cm) / 100.0, 12)
        marker = round(square * float(scale), 12)
    except (TypeError, ValueError):
        raise CalibrationError(
            f"square_size_override_cm {cm!r} / aruco_scale {scale!r} must be numbers"
        ) from None
    return Board(
        "charuco", table["columns"], table["rows"], square, marker, table["dictionary"],
        bool(table.get("inverted", False)),
    )  # fmt: skip


def _board_from_xml(text: str) -> Board:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise CalibrationError(f"not valid XML ({exc})") from None
    values = []
    for key in ("CheckerBoardWidth", "CheckerBoardHeight", "CheckerBoardSquareSize"):
        node = root.find(key)
        if node is None or not (node.text or "").strip():
            raise CalibrationError(f"is missing <{key}>")
        try:
            values.append(float(node.text))
        except ValueError:
            raise CalibrationError(f"<{key}> must be a number, got {node.text.strip()!r}") from None
    w, h, mm = values
    if w != int(w) or h != int(h):
        raise CalibrationError(f"CheckerBoardWidth/Height must be integers, got {w:g}, {h:g}")
    return Board("checkerboard", int(w), int(h), mm / 1000.0)


# ------------------------------------------------------------------------------- detection
def _grey(image: Any) -> NDArray[np.uint8]:
    import cv2

    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3)):
        raise InputError(f"image must be a (H, W) or (H, W, 3) uint8 array, got {a.dtype} {a.shape}")
    if a.ndim == 3:
        a = a[..., 0] if a.shape[2] == 1 else cv2.cvtColor(a, cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(a)


def detect_board(board: Board, image: NDArray) -> tuple[NDArray, NDArray]:
    """Find the board's corners in one image.

    ChArUco: ``cv2.aruco.CharucoDetector`` (on the inverted image when ``board.inverted``), every
    corner it interpolates. Checkerboard: ``cv2.findChessboardCornersSB``, else
    ``cv2.findChessboardCorners`` + ``cornerSubPix``; only the full pattern counts. Its corners are
    numbered in a fixed way: the board seen from its front (x, y of the board frame have the
    image's handedness), corner 0 at the black outer square when the colours tell the ends apart
    (columns + rows odd), else at the end nearest the image's top-left.

    Parameters
    ----------
    board : Board
        The board.
    image : ndarray of uint8, shape (H, W) or (H, W, 3)
        Grey or RGB image.

    Returns
    -------
    ids : ndarray of int, shape (M,)
        Corner ids (rows of :meth:`Board.object_points`), ascending; empty when not found.
    xy_px : ndarray of float, shape (M, 2)
        Their pixel coordinates (origin at the top-left pixel's centre).

    Raises
    ------
    InputError
        ``image`` is not a uint8 grey or RGB array.
    """
    grey = _grey(image)
    if board.inverted:
        grey = 255 - grey
    if board.type == "charuco":
        corners, ids, _, _ = _charuco(board)[1].detectBoard(grey)
        if ids is None or len(ids) == 0:
            return np.zeros(0, dtype=int), np.zeros((0, 2))
        ids = np.asarray(ids, dtype=int).reshape(-1)
        xy = np.asarray(corners, dtype=float).reshape(-1, 2)
        order = np.argsort(ids)
        return ids[order], xy[order]
    xy = _find_checkerboard(board, grey)
    if xy is None:
        return np.zeros(0, dtype=int), np.zeros((0, 2))
    return np.arange(board.n_corners), _canonical_checkerboard(board, grey, xy)


def _find_checkerboard(board: Board, grey: NDArray[np.uint8]) -> NDArray | None:
    """The full pattern's corners (C, 2) in OpenCV's order; None if not found.

    findChessboardCornersSB first, the classic detector when it fails (it copes better with some
    small, blurred boards). The classic corners are always refined by ``cornerSubPix``; SB's only
    when neighbouring corners lie ≥ 12 px apart: there SB is off by up to 0.35 px on sharp
    synthetic images and refined within 0.1 px, while on the UU videos' 6–8 px squares SB's own
    corners fit the camera best (0.18 px RMS against 0.22–0.37 px refined).
    """
    import cv2

    size = board.corner_grid
    found, corners = cv2.findChessboardCornersSB(grey, size, cv2.CALIB_CB_NORMALIZE_IMAGE)
    classic = not found
    if classic:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(grey, size, flags)
    if not found:
        return None
    xy = np.asarray(corners, dtype=np.float32).reshape(-1, 2)
    nx, ny = size
    grid = xy.reshape(ny, nx, 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
        np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
    )
    if not classic and spacing < _SB_REFINE_SPACING_PX:
        return xy.astype(float)
    half = int(np.clip(round(0.4 * spacing), 3, 11))  # the window stays clear of the neighbours
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.001)
    refined = cv2.cornerSubPix(grey, xy.reshape(-1, 1, 2), (half, half), (-1, -1), criteria)
    return np.asarray(refined, dtype=float).reshape(-1, 2)


def _canonical_checkerboard(board: Board, grey: NDArray[np.uint8], xy: NDArray) -> NDArray:
    """Renumber a full checkerboard detection (C, 2) in the fixed way of :func:`detect_board`."""
    nx, ny = board.corner_grid
    grid = xy.reshape(ny, nx, 2)
    ex, ey = grid[0, -1] - grid[0, 0], grid[-1, 0] - grid[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:  # seen from behind: a mirrored numbering
        grid = grid[::-1]
    candidates = [grid, grid[::-1, ::-1]]  # a half turn keeps the grid's shape and handedness
    if nx == ny:  # a square grid also fits turned by a quarter
        candidates += [np.rot90(grid, 1), np.rot90(grid, 3)]

    def outer_darkness(g: NDArray) -> float:
        # the square diagonally outside corner 0: black on the printed board
        p = g[0, 0] + 0.5 * (g[0, 0] - g[1, 1])
        x, y = int(round(p[0])), int(round(p[1]))
        if not (1 <= x < grey.shape[1] - 1 and 1 <= y < grey.shape[0] - 1):
            return math.nan
        return -float(grey[y - 1 : y + 2, x - 1 : x + 2].mean())

    if (nx + ny) % 2 == 1:  # the outer squares at the two ends have different colours
        dark = np.array([outer_darkness(g) for g in candidates])
        if np.all(np.isfinite(dark)):
            return candidates[int(np.argmax(dark))].reshape(-1, 2)
    return min(candidates, key=lambda g: float(g[0, 0].sum())).reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class BoardDetections:
    """The corners found in one camera's frames, one row per corner (sorted by frame, then id).

    Parameters
    ----------
    camera : str
        Camera id.
    image_size : tuple of int
        ``(width, height)`` of the images, px.
    frames : ndarray of int, shape (M,)
        Frame index (from 0) of each corner.
    ids : ndarray of int, shape (M,)
        Corner id (row of :meth:`Board.object_points`).
    xy_px : ndarray of float, shape (M, 2)
        Pixel coordinates (origin at the top-left pixel's centre).
    """

    camera: str
    image_size: tuple[int, int]
    frames: NDArray
    ids: NDArray
    xy_px: NDArray

    def __post_init__(self) -> None:
        frames = np.asarray(self.frames, dtype=int).reshape(-1)
        ids = np.asarray(self.ids, dtype=int).reshape(-1)
        xy = np.asarray(self.xy_px, dtype=float).reshape(-1, 2)
        if not (frames.size == ids.size == xy.shape[0]):
            raise InputError(
                f"{self.camera}: detections need as many frames, ids and xy_px rows, got "
                f"{frames.size}, {ids.size}, {xy.shape[0]}"
            )
        order = np.lexsort((ids, frames))
        for name, arr in (("frames", frames[order]), ("ids", ids[order]), ("xy_px", xy[order])):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))

    @property
    def frame_indices(self) -> NDArray:
        """The frames with detections, ascending, shape (F,)."""
        return np.unique(self.frames)

    def views(self) -> list[tuple[int, NDArray, NDArray]]:
        """Per frame ``(frame, ids (m,), xy_px (m, 2))``, ascending by frame."""
        if self.frames.size == 0:
            return []
        starts = np.flatnonzero(np.r_[True, np.diff(self.frames) != 0])
        ends = np.r_[starts[1:], self.frames.size]
        return [
            (int(self.frames[a]), self.ids[a:b], self.xy_px[a:b]) for a, b in zip(starts, ends, strict=True)
        ]


def detect_board_video(
    board: Board,
    camera: str,
    path: str | os.PathLike[str],
    every: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> BoardDetections:
    """Detect the board in every ``every``-th frame of one camera's video or image folder.

    A frame is kept when it shows at least 6 corners (ChArUco) or the full pattern (checkerboard).
    Frames a video decodes short of its header count (repeated by the reader) are not used.

    Parameters
    ----------
    board : Board
        The board.
    camera : str
        Camera id (named in errors, stored in the result).
    path : path-like
        Video file or folder of numbered images (:func:`gaitfit.image.streams.open_stream`).
    every : int
        Step between the frames searched (1 = all).
    progress : callable, optional
        Called as ``progress(frame, n_frames)`` after each searched frame.

    Returns
    -------
    BoardDetections

    Raises
    ------
    InputError
        ``every`` < 1, or the video / images cannot be read.
    """
    from gaitfit.image.streams import open_stream

    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise InputError(f"every must be an integer ≥ 1, got {every!r}")
    stream = open_stream(camera, path)
    minimum = MIN_CHARUCO_CORNERS if board.type == "charuco" else board.n_corners
    frames: list[NDArray] = []
    ids: list[NDArray] = []
    xys: list[NDArray] = []
    for index, image in enumerate(stream):
        if stream.repeated_frames:
            break
        if index % every:
            continue
        found_ids, xy = detect_board(board, image)
        if found_ids.size >= minimum:
            frames.append(np.full(found_ids.size, index))
            ids.append(found_ids)
            xys.append(xy)
        if progress is not None:
            progress(index, stream.n_frames)
    if not frames:
        return BoardDetections(camera, stream.size, np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)))
    return BoardDetections(
        camera, stream.size, np.concatenate(frames), np.concatenate(ids), np.concatenate(xys)
    )


# ------------------------------------------------------------------------------ intrinsics
@dataclass(frozen=True, eq=False)
class Intrinsics:
    """One camera's lens from ``cv2.calibrateCamera``.

    Parameters
    ----------
    K : ndarray, shape (3, 3)
        Camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], px.
    dist : ndarray, shape (5,)
        ``[k1, k2, p1, p2, k3]``.
    rms_px : float
        Reprojection RMS over the views used, px.
    n_views : int
        Number of views used.
    per_view_rms : ndarray, shape (n_views,)
        RMS of each view, px.
    frames : ndarray of int, shape (n_views,)
        The frames used.

    Raises
    ------
    InputError
        K is not (3, 3), or ``dist`` has fewer than 4 or non-zero terms beyond k3 (a shorter
        ``dist`` is padded with zeros; arrays are stored read-only).
    """

    K: NDArray
    dist: NDArray
    rms_px: float
    n_views: int
    per_view_rms: NDArray
    frames: NDArray

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(f"Intrinsics.K must be a finite (3, 3) matrix, got shape {K.shape}")
        d = np.array(self.dist, dtype=float).reshape(-1)
        if d.size < 4 or np.any(d[5:] != 0) or not np.all(np.isfinite(d)):
            raise InputError(f"Intrinsics.dist must be k1 k2 p1 p2 [k3] (finite), got {d.tolist()}")
        d5 = np.zeros(5)
        d5[: min(5, d.size)] = d[:5]
        per_view = np.array(self.per_view_rms, dtype=float).reshape(-1)
        frames = np.array(self.frames, dtype=int).reshape(-1)
        for name, arr in (("K", K), ("dist", d5), ("per_view_rms", per_view), ("frames", frames)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "rms_px", float(self.rms_px))
        object.__setattr__(self, "n_views", int(self.n_views))

    @classmethod
    def from_opencv(cls, K: ArrayLike, dist: ArrayLike | None) -> Intrinsics:
        """A lens from elsewhere (another tool's K and distortion), with no views of its own."""
        return cls(np.asarray(K), np.zeros(5) if dist is None else np.asarray(dist), math.nan, 0, (), ())


def _usable_views(board: Board, detections: BoardDetections) -> list[tuple[int, NDArray, NDArray]]:
    """Views with enough corners, not all on one line."""
    obj = board.object_points()
    minimum = MIN_CHARUCO_CORNERS if board.type == "charuco" else board.n_corners
    out = []
    for frame, ids, xy in detections.views():
        if ids.size < minimum or np.any(ids < 0) or np.any(ids >= board.n_corners):
            continue
        pts = obj[ids, :2] - obj[ids, :2].mean(axis=0)
        s = np.linalg.svd(pts, compute_uv=False)
        if s[1] > 0.05 * s[0]:
            out.append((frame, ids, xy))
    return out


def _distinct(board: Board, views: list, image_size: tuple[int, int]) -> list:
    """Drop views whose corners lie where an earlier kept view's do (the board did not move)."""
    limit = _DISTINCT_FRACTION * math.hypot(*image_size)
    kept: list = []
    dense = np.full((0, board.n_corners, 2), np.nan)
    for view in views:
        d = np.full((board.n_corners, 2), np.nan)
        d[view[1]] = view[2]
        if kept:
            moved = np.linalg.norm(dense - d, axis=2)
            shared = np.isfinite(moved)
            counts = shared.sum(axis=1)
            mean = np.where(
                counts > 0, np.where(shared, moved, 0.0).sum(axis=1) / np.maximum(counts, 1), np.inf
            )
            if np.any((counts >= 4) & (mean < limit)):
                continue
        kept.append(view)
        dense = np.concatenate([dense, d[None]])
    return kept


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def calibrate_intrinsics(
    board: Board, detections: BoardDetections, max_views: int = 60, flags: int = 0
) -> Intrinsics:
    """Calibrate one camera's lens from its board views (``cv2.calibrateCamera``).

    Views need ≥ 6 corners (ChArUco; the object points of the detected ids) or the full pattern
    (checkerboard), not all on a line; views where the board stands where it stood in an earlier
    view (mean corner motion below 0.2 % of the image diagonal) are dropped. Up to ``max_views``
    views evenly spread over the rest are calibrated; views whose RMS exceeds max(1 px, 3 × the
    median) are dropped once and the calibration repeated.

    Parameters
    ----------
    board : Board
        The board.
    detections : BoardDetections
        The camera's detections.
    max_views : int
        Most views used (calibrateCamera's cost grows with them).
    flags : int
        OpenCV calibration flags that keep the 5-coefficient model (e.g. ``cv2.CALIB_FIX_K3`` for a
        board too small to determine k3).

    Returns
    -------
    Intrinsics

    Raises
    ------
    MeasurementError
        Fewer than 4 usable or distinct views, naming the camera.
    """
    import cv2

    views = _usable_views(board, detections)
    name = detections.camera
    if len(views) < MIN_VIEWS:
        found = "in no frame" if not views else f"in only {_count(len(views), 'frame')}"
        raise MeasurementError(f"{name}: the board was found {found}; need at least {MIN_VIEWS}")
    distinct = _distinct(board, views, detections.image_size)
    if len(distinct) < MIN_VIEWS:
        raise MeasurementError(
            f"{name}: the board was found in {len(views)} frames but at only "
            f"{_count(len(distinct), 'distinct position')}; need at least {MIN_VIEWS} (move or turn "
            "the board between views)"
        )
    if len(distinct) > max_views:
        pick = np.unique(np.round(np.linspace(0, len(distinct) - 1, max_views)).astype(int))
        distinct = [distinct[i] for i in pick]
    obj = board.object_points()

    def run(vs: list) -> tuple[float, NDArray, NDArray, NDArray]:
        op = [obj[ids].astype(np.float32).reshape(-1, 1, 3) for _, ids, _ in vs]
        ip = [xy.astype(np.float32).reshape(-1, 1, 2) for _, _, xy in vs]
        out = cv2.calibrateCameraExtended(op, ip, detections.image_size, None, None, flags=flags)
        rms, K, dist, per_view = out[0], out[1], out[2], out[7]
        return (
            float(rms),
            np.asarray(K, float),
            np.asarray(dist, float).reshape(-1),
            np.asarray(per_view).reshape(-1),
        )

    try:
        rms, K, dist, per_view = run(distinct)
        bad = per_view > max(1.0, 3.0 * float(np.median(per_view)))
        if bad.any() and (~bad).sum() >= MIN_VIEWS:
            distinct = [v for v, b in zip(distinct, bad, strict=True) if not b]
            rms, K, dist, per_view = run(distinct)
    except cv2.error as exc:
        raise MeasurementError(f"{name}: calibrateCamera failed ({' '.join(str(exc).split())})") from None
    frames = np.array([f for f, _, _ in distinct], dtype=int)
    return Intrinsics(K, dist, rms, len(distinct), per_view, frames)


# ---------------------------------------------------------------------------------- poses
def _pnp(obj: NDArray, xy: NDArray, K: NDArray, dist: NDArray) -> NDArray | None:
    """T_cam_board (4, 4) of one planar view: IPPE, refined by Levenberg–Marquardt."""
    import cv2

    o = obj.astype(np.float64).reshape(-1, 1, 3)
    p = xy.astype(np.float64).reshape(-1, 1, 2)
    try:
        ok, rvec, tvec = cv2.solvePnP(o, p, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(o, p, K, dist, rvec, tvec)
    except cv2.error:
        return None
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.reshape(3)
    return T


def board_poses(board: Board, detections: BoardDetections, intrinsics: Intrinsics) -> dict[int, NDArray]:
    """The board's pose in each usable view of one camera (``cv2.solvePnP``, IPPE + LM refinement).

    Parameters
    ----------
    board : Board
        The board.
    detections : BoardDetections
        The camera's detections.
    intrinsics : Intrinsics
        The camera's lens.

    Returns
    -------
    dict of int to ndarray, shape (4, 4)
        frame → T_cam_board: board coordinates (m) → OpenCV camera coordinates (m).
    """
    obj = board.object_points()
    poses = {}
    for frame, ids, xy in _usable_views(board, detections):
        T = _pnp(obj[ids], xy, intrinsics.K, intrinsics.dist)
        if T is not None and T[2, 3] > 0:
            poses[frame] = T
    return poses


def corner_rms(board: Board, detections: BoardDetections, K: NDArray, dist: NDArray | None) -> float:
    """Reprojection RMS (px) of a lens on the detections, each view's pose fitted by solvePnP.

    Used to state our RMS beside another tool's on the same corners.

    Parameters
    ----------
    board : Board
        The board.
    detections : BoardDetections
        The detections (usable views only are counted).
    K : array_like, shape (3, 3)
        Camera matrix, px.
    dist : array_like, shape (4,), (5,) …, or None
        OpenCV distortion coefficients.

    Returns
    -------
    float
        sqrt(mean squared 2D distance) over all corners of the usable views, px (nan if none).
    """
    import cv2

    K = np.asarray(K, dtype=float)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=float).reshape(-1)
    obj = board.object_points()
    sq = []
    for _, ids, xy in _usable_views(board, detections):
        T = _pnp(obj[ids], xy, K, d)
        if T is None:
            continue
        proj, _ = cv2.projectPoints(obj[ids], cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, d)
        sq.append(np.sum((proj.reshape(-1, 2) - xy) ** 2, axis=1))
    return float(np.sqrt(np.mean(np.concatenate(sq)))) if sq else math.nan


# ------------------------------------------------------------------------------- the rig
def _angle_deg(Ra: NDArray, Rb: NDArray) -> NDArray:
    """Rotation angle(s) between rotations, degrees (broadcasts over leading axes)."""
    c = (np.trace(np.swapaxes(Ra, -1, -2) @ Rb, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _robust_mean_pose(Ts: NDArray, weights: NDArray) -> NDArray:
    """A robust mean of rigid transforms (n, 4, 4): medoid start, inliers, chordal mean.

    Inliers lie within max(1°, 3 × median) in rotation and max(1 cm, 3 × median) in translation
    of the medoid; the mean rotation is the projection of their weighted sum onto SO(3).
    """
    R, t = Ts[:, :3, :3], Ts[:, :3, 3]
    if len(Ts) > 1:
        ang = _angle_deg(R[:, None], R[None, :])
        dist = np.linalg.norm(t[:, None] - t[None, :], axis=2)
        i0 = int(np.argmin(np.median(ang / 1.0 + dist / 0.01, axis=1)))
        a, d = ang[i0], dist[i0]
        keep = (a <= max(1.0, 3.0 * np.median(a))) & (d <= max(0.01, 3.0 * np.median(d)))
    else:
        keep = np.ones(1, bool)
    w = weights[keep] / weights[keep].sum()
    U, _, Vt = np.linalg.svd(np.einsum("n,nij->ij", w, R[keep]))
    out = np.eye(4)
    out[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    out[:3, 3] = w @ t[keep]
    return out


def initial_rig(
    board: Board,
    detections_by_camera: Mapping[str, BoardDetections],
    intrinsics_by_camera: Mapping[str, Intrinsics],
    origin_frame: int | None = None,
) -> tuple[dict[str, Camera], dict[int, NDArray], int]:
    """Starting cameras and board poses from views shared by several cameras.

    Each camera's board poses come from :func:`board_poses`. For each pair of cameras the relative
    pose is the robust mean of T_a_board·T_b_board⁻¹ over their shared frames (each weighted by
    the fewer of its two corner counts); the poses are chained along a maximum spanning tree of
    the camera graph weighted by the number of shared frames, rooted at the camera that sees the
    origin frame in the most frames. The world frame is the board at ``origin_frame`` with x along
    its columns, y against its rows, z out of its face: T_world_board(origin) = diag(1, −1, −1).
    Every other frame's board pose is the robust mean over the cameras that see it.

    Parameters
    ----------
    board : Board
        The board.
    detections_by_camera : mapping of str to BoardDetections
        Each camera's detections; frame indices must be synchronised across cameras.
    intrinsics_by_camera : mapping of str to Intrinsics
        Each camera's lens (same keys).
    origin_frame : int, optional
        The datum frame; default ``board.origin_frame``, else the frame seen by the most cameras
        (ties: the lowest frame).

    Returns
    -------
    cameras : dict of str to Camera
        Built with ``Camera.from_opencv`` (K, dist, world → OpenCV camera R, t), in input order.
    T_world_board : dict of int to ndarray, shape (4, 4)
        Board → world for every frame seen by at least one camera.
    origin_frame : int
        The datum frame used.

    Raises
    ------
    InputError
        The two mappings have different cameras.
    MeasurementError
        A camera with no usable view, a camera sharing no frame with the others (directly or
        through others), or an ``origin_frame`` no camera sees; the message names it.
    """
    names = list(detections_by_camera)
    if not names or set(names) != set(intrinsics_by_camera):
        raise InputError(
            f"detections ({', '.join(names)}) and intrinsics ({', '.join(intrinsics_by_camera)}) "
            "must name the same cameras"
        )
    poses = {c: board_poses(board, detections_by_camera[c], intrinsics_by_camera[c]) for c in names}
    counts = {c: {f: int(n) for f, n in zip(*np.unique(detections_by_camera[c].frames, return_counts=True),
                                              strict=True)} for c in names}  # fmt: skip
    for c in names:
        if not poses[c]:
            raise MeasurementError(f"{c}: the board was found in no usable frame")
    seen: dict[int, list[str]] = {}
    for c in names:
        for f in poses[c]:
            seen.setdefault(f, []).append(c)
    if origin_frame is None:
        origin_frame = board.origin_frame
    if origin_frame is None:
        origin_frame = min(seen, key=lambda f: (-len(seen[f]), f))
    elif origin_frame not in seen:
        raise MeasurementError(f"origin_frame {origin_frame}: no camera sees the board there")
    shared = {(a, b): sorted(set(poses[a]) & set(poses[b])) for a in names for b in names if a != b}
    root = max(seen[origin_frame], key=lambda c: (len(poses[c]), -names.index(c)))
    # Prim's algorithm on the number of shared frames
    T_world_cam = {root: _WORLD_FROM_BOARD @ invert_rigid(poses[root][origin_frame])}
    while len(T_world_cam) < len(names):
        edges = [(len(shared[a, b]), a, b) for a in T_world_cam for b in names
                 if b not in T_world_cam and shared[a, b]]  # fmt: skip
        if not edges:
            lost = [c for c in names if c not in T_world_cam]
            raise MeasurementError(
                f"{lost[0]}: shares no board frame with {', '.join(T_world_cam)} (directly or through "
                f"other cameras); the relative pose cannot be found"
            )
        _, a, b = max(edges, key=lambda e: (e[0], -names.index(e[2])))
        frames = shared[a, b]
        rel = np.array([poses[a][f] @ invert_rigid(poses[b][f]) for f in frames])
        w = np.array([min(counts[a][f], counts[b][f]) for f in frames], dtype=float)
        T_world_cam[b] = T_world_cam[a] @ _robust_mean_pose(rel, w)
    T_world_board: dict[int, NDArray] = {}
    for f in sorted(seen):
        cams = seen[f]
        est = np.array([T_world_cam[c] @ poses[c][f] for c in cams])
        T_world_board[f] = _robust_mean_pose(est, np.array([counts[c][f] for c in cams], dtype=float))
    T_world_board[origin_frame] = _WORLD_FROM_BOARD.copy()
    cameras = {}
    for c in names:
        T_cam_world = invert_rigid(T_world_cam[c])
        w, h = detections_by_camera[c].image_size
        intr = intrinsics_by_camera[c]
        cameras[c] = Camera.from_opencv(c, w, h, intr.K, intr.dist, T_cam_world[:3, :3], T_cam_world[:3, 3])
    return cameras, T_world_board, int(origin_frame)
