"""Reading and writing camera calibrations.

:func:`read_cameras` detects the format from the content:

- our ``cameras.toml`` (DESIGN §4): one table per camera with ``width height c h s_y position
  rotation`` and optional ``distortion``;
- Pose2Sim / Anipose TOML: tables with ``name size matrix distortions rotation translation
  fisheye`` (OpenCV convention, Rodrigues rotation, metres), an optional ``[metadata]`` table;
- caliscope's ``camera_array.toml``: ``[cameras.<id>]`` tables of the same keys with a 3×3
  rotation matrix, cameras named ``cam_<id>`` like caliscope's videos;
- OpenCV ``opencv_storage`` XML (``CameraMatrix DistortionCoeffs Rotation Translation``,
  translation in mm), one file or a folder of per-camera sub-folders holding ``config.xml``;
- Qualisys ``.qca.txt`` XML (``<camera serial=…>`` with ``transform``, ``intrinsic`` and
  ``fov_video``).

``docs/formats.md`` describes every conversion. All problems are reported as
:class:`~gaitfit.errors.CalibrationError` with a one-line message naming the file.
"""

from __future__ import annotations

import math
import os
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from numpy.typing import NDArray

from gaitfit.camera.model import Camera, euler_from_rotation
from gaitfit.errors import CalibrationError

__all__ = ["QUALISYS_SUBPIXELS", "read_cameras", "write_cameras_toml"]

#: Qualisys stores focal lengths and principal points in 1/64 px.
QUALISYS_SUBPIXELS = 64.0

_OUR_REQUIRED = ("width", "height", "c", "h", "s_y", "position", "rotation")
_OUR_OPTIONAL = ("distortion",)
_OUR_SHAPES = {"h": 2, "position": 3, "rotation": 3, "distortion": 5}
_POSE2SIM_KEYS = ("name", "size", "matrix", "distortions", "rotation", "translation", "fisheye")
# Qualisys camera frame: x right, y up, z backwards; ours: x left, y up, z forward.
_FLIP_QUALISYS = np.diag([-1.0, 1.0, -1.0])

Size = tuple[int, int]


# --------------------------------------------------------------------------- helpers
def _fail(path: Path, problem: str) -> CalibrationError:
    return CalibrationError(f"{path}: {problem}".replace("\n", " "))


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _numbers(path: Path, where: str, value: Any, n: int) -> list[float]:
    if not isinstance(value, list) or len(value) != n or not all(_is_number(v) for v in value):
        raise _fail(path, f"{where} must be a list of {n} numbers, got {value!r}")
    out = [float(v) for v in value]
    if not all(math.isfinite(v) for v in out):
        raise _fail(path, f"{where} must be finite, got {value!r}")
    return out


def _camera(path: Path, where: str, **fields: Any) -> Camera:
    try:
        return Camera(**fields)
    except ValueError as exc:
        raise _fail(path, f"{where}: {exc}") from None


def _camera_from_opencv(path: Path, where: str, *args: Any) -> Camera:
    try:
        return Camera.from_opencv(*args)
    except ValueError as exc:
        raise _fail(path, f"{where}: {exc}") from None


def _size_for(path: Path, name: str, size: Size | Mapping[str, Size] | None) -> Size | None:
    if size is None:
        return None
    if isinstance(size, Mapping):
        return size.get(name)
    return size


def _video_size(folder: Path) -> Size | None:
    """Image size of ``folder/video.avi`` if it exists and OpenCV can open it."""
    video = folder / "video.avi"
    if not video.is_file():
        return None
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            return None
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    return (w, h) if w > 0 and h > 0 else None


# ------------------------------------------------------------------------ public API
def read_cameras(
    path: str | os.PathLike[str],
    *,
    size: Size | Mapping[str, Size] | None = None,
) -> dict[str, Camera]:
    """Read a camera calibration; the format is detected from the content.

    Parameters
    ----------
    path : path-like
        A ``cameras.toml``, a Pose2Sim/Anipose TOML, an OpenCV ``opencv_storage`` XML, a
        Qualisys ``.qca.txt``, or a folder whose sub-folders each hold an OpenCV
        ``config.xml`` (camera name = sub-folder name).
    size : (width, height) or mapping camera name → (width, height), optional
        Image size for OpenCV XML calibrations, which do not store it. Used only when no
        ``video.avi`` beside the XML gives the size.

    Returns
    -------
    dict of str to Camera
        Cameras by name, in file order.

    Raises
    ------
    CalibrationError
        The file is missing, unreadable, of unknown format, or a field is missing or malformed;
        the message names the file and the problem.
    """
    from gaitfit.camera.checks import check_plausible

    cameras = _read_any(Path(path), size)
    check_plausible(list(cameras.values()), str(path))
    return cameras


def _read_any(p: Path, size: Size | Mapping[str, Size] | None) -> dict[str, Camera]:
    if p.is_dir():
        return _read_opencv_folder(p, size)
    if not p.is_file():
        raise _fail(p, "calibration file not found")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise _fail(p, f"cannot read file: {exc.strerror or exc}") from None
    if raw.lstrip().startswith(b"<"):
        try:
            root = ET.fromstring(raw)
        except ET.ParseError as exc:
            raise _fail(p, f"malformed XML: {exc}") from None
        if root.tag == "opencv_storage":
            name = p.parent.name if p.stem == "config" and p.parent.name else p.stem
            return {name: _read_opencv_xml(p, root, name, _size_for(p, name, size))}
        if root.tag == "calibration" and root.find("cameras") is not None:
            return _read_qualisys(p, root)
        raise _fail(p, f"unknown XML calibration format (root element <{root.tag}>)")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise _fail(p, f"malformed TOML: {exc}") from None
    cams = data.get("cameras")
    if isinstance(cams, dict) and cams and all(isinstance(v, dict) and "matrix" in v for v in cams.values()):
        # caliscope's camera_array.toml: [cameras.<id>] tables, cameras named cam_<id> as its videos
        return _read_pose2sim(p, {f"cam_{k}": v for k, v in cams.items()})
    tables = {k: v for k, v in data.items() if isinstance(v, dict) and k != "metadata"}
    if tables and any("matrix" in t for t in tables.values()):
        return _read_pose2sim(p, data)
    return _read_ours(p, data)


def write_cameras_toml(path: str | os.PathLike[str], cameras: Mapping[str, Camera]) -> None:
    """Write cameras in the ``cameras.toml`` format of DESIGN §4, atomically.

    Floats are written with ``repr`` precision, so :func:`read_cameras` returns cameras equal
    (==) to those written. The file is written to a temporary file in the same folder and then
    moved into place with :func:`os.replace`, so a reader never sees a partial file.

    Parameters
    ----------
    path : path-like
        Output file.
    cameras : mapping of str to Camera
        Cameras by table name (the key; a camera's own ``name`` is not stored separately).
    """
    doc: dict[str, Any] = {}
    for key, cam in cameras.items():
        table: dict[str, Any] = {
            "width": int(cam.width),
            "height": int(cam.height),
            "c": float(cam.c),
            "h": [float(v) for v in cam.h],
            "s_y": float(cam.s_y),
            "position": [float(v) for v in cam.position],
            "rotation": [float(v) for v in cam.rotation],
        }
        if cam.distortion is not None:
            table["distortion"] = [float(v) for v in cam.distortion]
        doc[str(key)] = table
    from gaitfit.io.atomic import atomic_write_text  # the permissions an ordinary write gives (mkstemp: 0600)

    atomic_write_text(Path(path), tomli_w.dumps(doc))


# ------------------------------------------------------------------- cameras.toml
def _read_ours(path: Path, data: dict[str, Any]) -> dict[str, Camera]:
    if not data:
        raise _fail(path, "no camera tables")
    cameras: dict[str, Camera] = {}
    for name, table in data.items():
        if not isinstance(table, dict):
            raise _fail(path, f"top-level key {name!r} must be a camera table [{name}]")
        unknown = sorted(set(table) - set(_OUR_REQUIRED) - set(_OUR_OPTIONAL))
        if unknown:
            raise _fail(path, f"[{name}] unknown key {unknown[0]!r}")
        for key in _OUR_REQUIRED:
            if key not in table:
                raise _fail(path, f"[{name}] missing key {key!r}")
        fields: dict[str, Any] = {"name": name}
        for key in ("width", "height"):
            v = table[key]
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise _fail(path, f"[{name}] {key!r} must be a positive integer, got {v!r}")
            fields[key] = v
        for key in ("c", "s_y"):
            v = table[key]
            if not _is_number(v) or not math.isfinite(v):
                raise _fail(path, f"[{name}] {key!r} must be a finite number, got {v!r}")
            fields[key] = float(v)
        for key, n in _OUR_SHAPES.items():
            if key in table:
                fields[key] = np.array(_numbers(path, f"[{name}] {key!r}", table[key], n))
        cameras[name] = _camera(path, f"[{name}]", **fields)
    return cameras


# ---------------------------------------------------------------- Pose2Sim TOML
def _read_pose2sim(path: Path, data: dict[str, Any]) -> dict[str, Camera]:
    cameras: dict[str, Camera] = {}
    for name, table in data.items():
        if name == "metadata":
            continue
        if not isinstance(table, dict):
            raise _fail(path, f"top-level key {name!r} must be a camera table")
        for key in ("size", "matrix", "distortions", "rotation", "translation"):
            if key not in table:
                raise _fail(path, f"[{name}] missing key {key!r}")
        if table.get("fisheye", False):
            raise _fail(path, f"[{name}] fisheye calibrations are not supported")
        width, height = _numbers(path, f"[{name}] 'size'", table["size"], 2)
        if width != int(width) or height != int(height) or width <= 0 or height <= 0:
            raise _fail(path, f"[{name}] 'size' must be two positive integers, got {table['size']}")
        matrix = table["matrix"]
        if not isinstance(matrix, list) or len(matrix) != 3:
            raise _fail(path, f"[{name}] 'matrix' must be a 3×3 list, got {matrix!r}")
        K = np.array([_numbers(path, f"[{name}] 'matrix' row", row, 3) for row in matrix])
        dist_raw = table["distortions"]
        if not isinstance(dist_raw, list) or len(dist_raw) not in (4, 5, 8, 12, 14):
            raise _fail(path, f"[{name}] 'distortions' must have 4 or 5 numbers, got {dist_raw!r}")
        dist = _numbers(path, f"[{name}] 'distortions'", dist_raw, len(dist_raw))
        rot = table["rotation"]
        if isinstance(rot, list) and len(rot) == 3 and all(isinstance(r, list) for r in rot):
            # caliscope stores the 3×3 matrix
            rvec = np.array([_numbers(path, f"[{name}] 'rotation' row", r, 3) for r in rot])
        else:
            rvec = np.array(_numbers(path, f"[{name}] 'rotation'", rot, 3))
        tvec = _numbers(path, f"[{name}] 'translation'", table["translation"], 3)
        cameras[name] = _camera_from_opencv(
            path, f"[{name}]", name, int(width), int(height), K, dist, rvec, tvec
        )
    if not cameras:
        raise _fail(path, "no camera tables")
    return cameras


# -------------------------------------------------------------------- OpenCV XML
def _xml_matrix(path: Path, root: ET.Element, tag: str) -> NDArray:
    node = root.find(tag)
    if node is None:
        raise _fail(path, f"missing element <{tag}>")
    try:
        rows = int((node.findtext("rows") or "").strip())
        cols = int((node.findtext("cols") or "").strip())
        values = [float(v) for v in (node.findtext("data") or "").split()]
    except ValueError:
        raise _fail(path, f"<{tag}> has malformed rows, cols or data") from None
    if len(values) != rows * cols:
        raise _fail(path, f"<{tag}> has {len(values)} values, expected rows×cols = {rows * cols}")
    arr = np.array(values).reshape(rows, cols)
    if not np.all(np.isfinite(arr)):
        raise _fail(path, f"<{tag}> contains non-finite values")
    return arr


def _read_opencv_xml(path: Path, root: ET.Element, name: str, size: Size | None) -> Camera:
    """One OpenCV camera; Translation is in mm and converted to metres."""
    K = _xml_matrix(path, root, "CameraMatrix")
    dist = _xml_matrix(path, root, "DistortionCoeffs").reshape(-1)
    rot = _xml_matrix(path, root, "Rotation")
    tvec = _xml_matrix(path, root, "Translation").reshape(-1)
    if K.shape != (3, 3):
        raise _fail(path, f"<CameraMatrix> must be 3×3, got {K.shape[0]}×{K.shape[1]}")
    if rot.size == 3:
        rot = rot.reshape(3)
    elif rot.shape != (3, 3):
        raise _fail(path, f"<Rotation> must be a 3-vector (Rodrigues) or 3×3, got {rot.shape}")
    if tvec.size != 3:
        raise _fail(path, f"<Translation> must have 3 values, got {tvec.size}")
    if size is None:
        size = _video_size(path.parent)
    if size is None:
        raise _fail(
            path,
            f"image size of camera {name!r} unknown (not in the file, no readable video.avi "
            "beside it); pass size=(width, height)",
        )
    return _camera_from_opencv(
        path, f"camera {name!r}", name, int(size[0]), int(size[1]), K, dist, rot, tvec / 1000.0
    )


def _read_opencv_folder(folder: Path, size: Size | Mapping[str, Size] | None) -> dict[str, Camera]:
    cameras: dict[str, Camera] = {}
    for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
        config = sub / "config.xml"
        if not config.is_file():
            continue
        try:
            root = ET.parse(config).getroot()
        except ET.ParseError as exc:
            raise _fail(config, f"malformed XML: {exc}") from None
        except OSError as exc:
            raise _fail(config, f"cannot read file: {exc.strerror or exc}") from None
        if root.tag != "opencv_storage":
            raise _fail(config, f"expected an <opencv_storage> file, got <{root.tag}>")
        cameras[sub.name] = _read_opencv_xml(config, root, sub.name, _size_for(config, sub.name, size))
    if not cameras:
        raise _fail(folder, "no sub-folder with a config.xml calibration")
    return cameras


# -------------------------------------------------------------------- Qualisys
def _attr(path: Path, node: ET.Element, key: str, where: str) -> float:
    value = node.get(key)
    if value is None:
        raise _fail(path, f"{where} <{node.tag}> missing attribute {key!r}")
    try:
        out = float(value)
    except ValueError:
        raise _fail(path, f"{where} <{node.tag}> attribute {key!r} is not a number: {value!r}") from None
    if not math.isfinite(out):
        raise _fail(path, f"{where} <{node.tag}> attribute {key!r} is not finite")
    return out


def _child(path: Path, node: ET.Element, tag: str, where: str) -> ET.Element:
    child = node.find(tag)
    if child is None:
        raise _fail(path, f"{where} missing element <{tag}>")
    return child


def _read_qualisys(path: Path, root: ET.Element) -> dict[str, Camera]:
    """Qualisys ``.qca.txt``: see ``docs/formats.md`` for the conversion."""
    cameras: dict[str, Camera] = {}
    for i, node in enumerate(root.iter("camera")):
        name = node.get("serial") or f"cam{i + 1:02d}"
        where = f"camera {name!r}"
        if node.get("viewrotation", "0").strip() not in ("0", ""):
            raise _fail(path, f"{where}: viewrotation={node.get('viewrotation')} is not supported")
        fov = _child(path, node, "fov_video", where)
        left, right = _attr(path, fov, "left", where), _attr(path, fov, "right", where)
        top, bottom = _attr(path, fov, "top", where), _attr(path, fov, "bottom", where)
        width, height = int(right - left + 1), int(bottom - top + 1)
        tr = _child(path, node, "transform", where)
        # r11..r33 (row-major) is the world → Qualisys-camera rotation R_q_world.
        R_q_world = np.array([[_attr(path, tr, f"r{i}{j}", where) for j in (1, 2, 3)] for i in (1, 2, 3)])
        R = R_q_world
        rotation = (
            np.all(np.abs(R) <= 1.0 + 1e-6)  # first: an entry of 1e300 overflows the product below
            and np.max(np.abs(R.T @ R - np.eye(3))) <= 1e-6
            and np.linalg.det(R) >= 0
        )
        if not rotation:
            raise _fail(path, f"{where} <transform> r11..r33 is not a rotation matrix")
        position_m = np.array([_attr(path, tr, k, where) for k in ("x", "y", "z")]) / 1000.0
        intr = _child(path, node, "intrinsic", where)
        fu = _attr(path, intr, "focalLengthU", where) / QUALISYS_SUBPIXELS
        fv = _attr(path, intr, "focalLengthV", where) / QUALISYS_SUBPIXELS
        cu = _attr(path, intr, "centerPointU", where) / QUALISYS_SUBPIXELS - left
        cv = _attr(path, intr, "centerPointV", where) / QUALISYS_SUBPIXELS - top
        skew = _attr(path, intr, "skew", where) if intr.get("skew") else 0.0
        if skew != 0.0:
            raise _fail(path, f"{where}: skew={skew} is not supported")
        # The coefficients are dimensionless OpenCV ones; they are NOT in 1/64 units.
        k1, k2, k3 = (_attr(path, intr, f"radialDistortion{j}", where) for j in (1, 2, 3))
        p1, p2 = (_attr(path, intr, f"tangentalDistortion{j}", where) for j in (1, 2))
        dist = np.array([k1, k2, p1, p2, k3])
        cameras[name] = _camera(
            path,
            where,
            name=name,
            width=width,
            height=height,
            c=-fu,
            h=np.array([cu, cv]),
            s_y=fv / fu,
            position=position_m,
            rotation=euler_from_rotation(R_q_world.T @ _FLIP_QUALISYS),
            distortion=dist if np.any(dist != 0) else None,
        )
    if not cameras:
        raise _fail(path, "no <camera> elements")
    return cameras
