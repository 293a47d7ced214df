"""The calibration folder (docs/calibration.md, "Input folder"): settings, videos, board files."""

from __future__ import annotations

import tomllib
from pathlib import Path

from gaitfit.errors import InputError

__all__ = ["VIDEO_EXT", "board_sources", "camera_names", "media", "read_settings"]

VIDEO_EXT = (".mp4", ".avi", ".mov", ".mkv")


def read_settings(folder: Path) -> dict:
    """``DIR/calibration.toml``'s ``[calibration]`` table, checked (InputError naming the file)."""
    path = folder / "calibration.toml"
    if not path.exists():
        return {}
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    other = [k for k in data if k != "calibration"]
    if other:
        raise InputError(f"{path}: unknown table or key {other[0]!r} (only [calibration])")
    table = data.get("calibration", {})
    if not isinstance(table, dict):
        raise InputError(f"{path}: 'calibration' must be a table [calibration]")
    allowed = {"cameras", "interior", "sigma_px", "fps", "origin_frame"}
    bad = [k for k in table if k not in allowed]
    if bad:
        raise InputError(f"{path}: unknown key {bad[0]!r} in [calibration]")
    cams = table.get("cameras")
    if cams is not None and (not isinstance(cams, list) or not cams
                             or not all(isinstance(c, str) and c for c in cams)):  # fmt: skip
        raise InputError(f"{path}: cameras must be a list of camera names, got {cams!r}")
    names = table.get("interior")
    if names is not None and not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise InputError(f"{path}: interior must be a list of parameter names, got {names!r}")
    for key in ("sigma_px", "fps"):
        v = table.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not v > 0):
            raise InputError(f"{path}: {key} must be a number > 0, got {v!r}")
    v = table.get("origin_frame")
    if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
        raise InputError(f"{path}: origin_frame must be a frame number ≥ 0, got {v!r}")
    return table


def media(folder: Path, camera: str) -> Path | None:
    """The camera's video (any of the extensions, in any case) or image folder in ``folder``."""
    if (folder / camera).is_dir():
        return folder / camera
    for p in sorted(folder.iterdir()) if folder.is_dir() else ():
        if p.is_file() and p.stem == camera and p.suffix.lower() in VIDEO_EXT:
            return p
    return None


def camera_names(folder: Path) -> list[str]:
    """Camera names of a media folder: the stems of its videos and the names of its sub-folders."""
    names = set()
    if folder.is_dir():
        for p in folder.iterdir():
            if (p.is_file() and p.suffix.lower() in VIDEO_EXT) or p.is_dir():
                names.add(p.stem if p.is_file() else p.name)
    return sorted(names)


def board_sources(folder: Path, board_path: Path | None) -> tuple[Path, dict[str, Path]] | None:
    """The board file and the board video of each camera, or None when there is no board."""
    candidates = [board_path] if board_path else [folder / n for n in ("board.toml", "charuco.toml",
                                                                         "checkerboard.xml")]  # fmt: skip
    board = next((p for p in candidates if p is not None and p.is_file()), None)
    if board is None:
        if board_path is not None:
            raise InputError(f"{board_path}: board file not found")
        return None
    videos: dict[str, Path] = {}
    if (folder / "board").is_dir():
        for cam in camera_names(folder / "board"):
            path = media(folder / "board", cam)
            if path is not None:  # always: the names are those of board/'s media
                videos[cam] = path
    if not videos:  # a caliscope project: cam_<i>.mp4 beside charuco.toml
        for p in sorted(folder.iterdir()):
            if p.is_file() and p.suffix.lower() in VIDEO_EXT:
                videos[p.stem] = p
    if not videos:  # per-camera sub-folders with checkerboard.avi (the UU rig)
        for p in sorted(folder.iterdir()):
            for ext in VIDEO_EXT:
                if (p / f"checkerboard{ext}").is_file():
                    videos[p.name] = p / f"checkerboard{ext}"
    if not videos:
        raise InputError(f"{folder}: a board file ({board.name}) but no board videos "
                         "(board/<camera>.mp4, <camera>.mp4 or <camera>/checkerboard.avi)")  # fmt: skip
    return board, videos
