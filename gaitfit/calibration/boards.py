"""Calibration boards (checkerboard, ChArUco): description files and detection.

The board half of ``gaitfit calibrate`` (docs/calibration.md, app. G) up to the bundle adjustment:

1. :func:`read_board` reads ``board.toml``, caliscope's ``charuco.toml`` or OpenCV's
   ``checkerboard.xml`` into a :class:`Board`;
2. :func:`detect_board` / :func:`detect_board_video` find its corners (OpenCV's detectors);
3. :mod:`gaitfit.calibration.board_rig` calibrates each camera's lens and gives the starting rig.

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
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from gaitfit.errors import CalibrationError, InputError

__all__ = ["Board", "BoardDetections", "detect_board", "detect_board_video", "read_board"]

#: A ChArUco view is kept with at least this many corners (and used for intrinsics and poses).
MIN_CHARUCO_CORNERS = 6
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
        text = "" if node is None else (node.text or "").strip()
        if not text:
            raise CalibrationError(f"is missing <{key}>")
        try:
            values.append(float(text))
        except ValueError:
            raise CalibrationError(f"<{key}> must be a number, got {text!r}") from None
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
    found = _find_checkerboard(board, grey)
    if found is None:
        return np.zeros(0, dtype=int), np.zeros((0, 2))
    return np.arange(board.n_corners), _canonical_checkerboard(board, grey, found)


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
    # flags=0: CALIB_CB_NORMALIZE_IMAGE used to be passed third, where OpenCV takes the `corners`
    # output, so SB never normalised; every detection so far is without it (with it SB's corners
    # differ), so it stays off until a change that compares both on real boards.
    found, corners = cv2.findChessboardCornersSB(grey, size, flags=0)
    classic = not found
    if classic:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE  # OpenCV's default
        found, corners = cv2.findChessboardCorners(grey, size, flags=flags)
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
        Video file or folder of numbered images (:func:`gaitfit.image.camera_stream.open_stream`).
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
    from gaitfit.image.camera_stream import open_stream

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
