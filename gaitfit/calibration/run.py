"""``gaitfit calibrate DIR``: a calibration folder → ``cameras.toml`` and its report (app. G).

The input kind is detected from the folder (docs/calibration.md): LED positions
(``points.csv`` with ``led/`` videos or ``observations.csv``), a board (``board.toml`` with
``board/`` videos, a caliscope project, per-camera ``checkerboard.avi``), or both (the board
views then join the LED adjustment and give the lens distortion). Nothing is written unless the
calibration succeeds; an existing ``cameras.toml`` is replaced only with ``force``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

import gaitfit
from gaitfit.calibration.board_solve import BOARD_INTERIOR, board_detections, board_tables, solve_board
from gaitfit.calibration.bundle import BundleResult, expand_interior
from gaitfit.calibration.folder import board_sources, read_settings
from gaitfit.calibration.led import SyncReport
from gaitfit.calibration.led_solve import (
    LED_INTERIOR,
    LedData,
    check_board_for_led,
    led_tables,
    read_led_data,
    solve_led,
    starting_cameras,
)
from gaitfit.calibration.quality import volume_error
from gaitfit.camera import INTERIOR_NAMES, read_cameras, write_cameras_toml
from gaitfit.camera.checks import check_upright
from gaitfit.errors import InputError
from gaitfit.io.atomic import atomic_write_text
from gaitfit.io.publish import publish, staging
from gaitfit.io.results import write_json

__all__ = ["CalibrateOptions", "REPORT_JSON", "REPORT_HTML", "run_calibrate"]

log = logging.getLogger(__name__)

REPORT_JSON = "calibration_report.json"
REPORT_HTML = "calibration_report.html"


@dataclass(frozen=True)
class CalibrateOptions:
    """Options of :func:`run_calibrate` (all optional; the folder's files are the defaults).

    Attributes
    ----------
    led : Path, optional
        The LED point list (default DIR/points.csv).
    board : Path, optional
        The board description (default DIR/board.toml, charuco.toml or checkerboard.xml).
    initial : Path, optional
        Rough starting cameras (default DIR/initial_cameras.toml when present).
    interior : tuple of str, optional
        Interior parameters to adjust (default c hx hy for LED, all nine for boards).
    sigma_px : float, optional
        σ of an image measurement (default 0.5 px, or calibration.toml's).
    origin_frame : int, optional
        Board calibrations: the frame whose board pose is the world frame.
    force : bool
        Replace an existing cameras.toml and report.
    """

    led: Path | None = None
    board: Path | None = None
    initial: Path | None = None
    interior: tuple[str, ...] | None = None
    sigma_px: float | None = None
    origin_frame: int | None = None
    force: bool = False


# ---------------------------------------------------------------------------------------------
# report


def _report(kind: str, folder: Path, names: list[str], result: BundleResult, warnings: list[str],
            sync: SyncReport | None, sigma_px: float) -> dict:  # fmt: skip
    adj = result.adjustment
    doc: dict = {
        "software_version": gaitfit.__version__, "kind": kind, "input": str(folder.resolve()),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "adjustment": {"sigma0": adj.sigma0, "redundancy": adj.redundancy,
                       "n_observations": adj.n_observations, "n_unknowns": adj.n_unknowns,
                       "iterations": adj.iterations, "status": adj.status, "condition": adj.condition,
                       "rank_defect": adj.rank_defect, "undetermined": list(adj.undetermined),
                       "sigma_px": sigma_px},
    }  # fmt: skip
    cams = {}
    for k, cam in enumerate(result.cameras):
        cams[cam.name] = {
            "parameters": {n: {"value": v, "sd": s} for n, (v, s) in result.parameters[k].items()},
            "interior_adjusted": list(result.interior[k]),
            "sync_sign": None if sync is None else sync.sign.get(cam.name),
            "delayed": False if sync is None else cam.name in sync.delayed,
            "warnings": [w for w in warnings if w.split(":")[0].split(" ")[0] == cam.name],
        }
    doc["cameras"] = cams
    doc["warnings"] = list(warnings)
    if sync is not None:
        for name in sync.delayed:
            doc["warnings"].append(
                f"{name}: the LED's band-pass response has the other sign than in the other cameras: "
                "this camera runs one frame late (or early); check its trigger"
            )
    return doc


def _interior(
    options: CalibrateOptions, settings: dict, default: tuple[str, ...], folder: Path
) -> tuple[str, ...]:
    """The interior parameters to adjust (option, calibration.toml, default), checked by name."""
    given, where = options.interior, "--interior"
    if given is None:
        given, where = settings.get("interior", default), str(folder / "calibration.toml")
    names = () if tuple(given) == ("none",) else expand_interior(given)
    bad = [n for n in names if n not in INTERIOR_NAMES]
    if bad:
        raise InputError(f"{where}: unknown interior parameter {bad[0]!r} "
                         f"(choose from {' '.join(INTERIOR_NAMES)}, h, distortion, or none)")  # fmt: skip
    return names


def run_calibrate(
    folder: str | Path,
    out: str | Path | None = None,
    options: CalibrateOptions = CalibrateOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Calibrate all cameras of a calibration folder together and write ``cameras.toml``.

    The inputs are checked first (:func:`_inputs`), then the LED flow (:func:`_calibrate_led`,
    with the board views joining it when there is a board) or the board flow
    (:func:`_calibrate_boards`) runs, and the cameras and both reports are published as one unit
    (:func:`_publish`).

    Parameters
    ----------
    folder : path-like
        The calibration folder (docs/calibration.md).
    out : path-like, optional
        The calibration to write (default DIR/cameras.toml); the reports go beside it.
    options : CalibrateOptions
    progress : callable, optional
        progress(done, total) over the frames read.

    Returns
    -------
    dict
        The report (as written to ``calibration_report.json``).

    Raises
    ------
    InputError
        Bad folder or files, an existing output without ``force`` (exit 2).
    MeasurementError
        A camera sees too few points, a degenerate geometry, a rank defect (exit 1).
    """
    t_start = time.perf_counter()
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"{root}: calibration folder not found")
    target = Path(out) if out is not None else root / "cameras.toml"
    if not options.force:
        for p in (target, target.with_name(REPORT_JSON), target.with_name(REPORT_HTML)):
            if p.exists():
                raise InputError(f"{p}: exists; use --force to replace it")
    if not target.parent.is_dir():
        raise InputError(f"{target.parent}: the folder for --out does not exist")
    inputs = _inputs(root, options)
    timings: dict[str, float] = {}
    if inputs.points is not None:
        doc, result, points_xyz = _calibrate_led(inputs, inputs.points, timings, progress)
    else:
        doc, result = _calibrate_boards(inputs, timings, progress)
        points_xyz = None
    _publish(target, doc, result, points_xyz, timings, t_start)
    return doc


@dataclass(frozen=True)
class _Inputs:
    """A calibration folder's inputs, checked: what to calibrate from and with which settings."""

    root: Path
    settings: dict  # calibration.toml's [calibration] table
    points: Path | None  # the LED point list, None for a board calibration
    boards: tuple[Path, dict[str, Path]] | None  # the board file and each camera's board video
    interior: tuple[str, ...]
    sigma_px: float
    origin_frame: int | None
    initial: Path | None  # rough starting cameras


def _inputs(root: Path, options: CalibrateOptions) -> _Inputs:
    """The options and the folder's files resolved and checked (the options first, then the folder's)."""
    settings = read_settings(root)
    if options.sigma_px is not None and not options.sigma_px > 0:
        raise InputError(f"--sigma-px must be > 0, got {options.sigma_px}")
    sigma_px = float(options.sigma_px if options.sigma_px is not None else settings.get("sigma_px", 0.5))
    points_path = options.led or (root / "points.csv")
    if options.led is not None and not options.led.is_file():
        raise InputError(f"{options.led}: LED point list not found")
    has_led = points_path.is_file()
    boards = board_sources(root, options.board)
    if not has_led and boards is None:
        raise InputError(f"{root}: nothing to calibrate from: no points.csv (LED) and no board file "
                         "(board.toml, charuco.toml, checkerboard.xml)")  # fmt: skip
    interior = _interior(options, settings, LED_INTERIOR if has_led else BOARD_INTERIOR, root)
    if has_led and options.origin_frame is not None:
        raise InputError("--origin-frame applies to board calibrations only (the LED's control points "
                         "give the world frame)")  # fmt: skip
    origin_frame = options.origin_frame if options.origin_frame is not None else settings.get("origin_frame")
    initial_path = options.initial
    if initial_path is None and (root / "initial_cameras.toml").is_file():
        initial_path = root / "initial_cameras.toml"
    return _Inputs(root, settings, points_path if has_led else None, boards, interior, sigma_px, origin_frame,
                   initial_path)  # fmt: skip


def _calibrate_led(
    inputs: _Inputs,
    points_path: Path,
    timings: dict[str, float],
    progress: Callable[[int, int], None] | None,
) -> tuple[dict, BundleResult, np.ndarray]:
    """The LED flow (:mod:`~gaitfit.calibration.led_solve`), the board views joining it when there is a board.

    ``points_path`` is the LED point list (``inputs.points``). Returns the report, the adjustment
    and the adjusted points (P, 3), m; adds the stage times to ``timings``.
    """
    root, boards, initial_path = inputs.root, inputs.boards, inputs.initial
    kind = "led+board" if boards is not None else "led"
    detected = None
    if boards is not None:  # the board views join the LED adjustment and give the lens distortion
        b, dets, timings["board_detection_s"] = board_detections(boards[0], boards[1], None)
        detected = (boards[0], b, dets)
    t0 = time.perf_counter()
    data = read_led_data(root, points_path, inputs.settings.get("cameras"), progress)
    timings["detection_s"] = time.perf_counter() - t0
    names = list(data.xy)
    sizes = data.sizes
    initial = read_cameras(initial_path, size=sizes or None) if initial_path is not None else None
    if initial is not None:  # rough poses in the floor frame: z up, every camera above the floor
        check_upright(list(initial.values()), str(initial_path))
    if not sizes and initial is not None:
        data = LedData(data.points, data.xy, {c: (initial[c].width, initial[c].height)
                                               for c in names if c in initial}, None, None)  # fmt: skip
    cams0 = starting_cameras(names, data, initial)
    board = None
    if detected is not None:
        board_path, b, dets = detected
        board = check_board_for_led((b, dets), board_path, cams0)
    t0 = time.perf_counter()
    sol = solve_led(names, data, cams0, inputs.interior, inputs.sigma_px, board)
    result = sol.result
    timings["adjustment_s"] = time.perf_counter() - t0
    doc = _report(kind, root, names, result, sol.warnings, data.sync, sol.sigma_px)
    doc["adjustment"]["sigma_px_start"] = inputs.sigma_px
    led_tables(doc, sol, data, names)
    xy_ext = result.points[:, :2]
    doc["volume"] = volume_error(result, (float(xy_ext[:, 0].min()), float(xy_ext[:, 0].max())),
                                 (float(xy_ext[:, 1].min()), float(xy_ext[:, 1].max())))  # fmt: skip
    return doc, result, result.points


def _calibrate_boards(
    inputs: _Inputs, timings: dict[str, float], progress: Callable[[int, int], None] | None
) -> tuple[dict, BundleResult]:
    """The board flow (:mod:`~gaitfit.calibration.board_solve`): the report and the adjustment."""
    boards = inputs.boards
    assert boards is not None
    t0 = time.perf_counter()
    lens = read_cameras(inputs.initial) if inputs.initial is not None else None
    result, extra, warnings = solve_board(boards[0], boards[1], inputs.interior, inputs.sigma_px,
                                          inputs.origin_frame, lens, progress)  # fmt: skip
    timings["detection_s"] = extra.pop("detection_s")
    timings["adjustment_s"] = time.perf_counter() - t0 - timings["detection_s"]
    names = extra.pop("names")
    doc = _report("board", inputs.root, names, result, warnings, None, inputs.sigma_px)
    frames = extra.pop("frames")
    obs = extra.pop("observations")
    doc.update(extra)
    board_tables(doc, result, obs, names, frames)
    centres = result.board_poses[:, :3, 3]
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    doc["volume"] = volume_error(result, (lo[0], hi[0]), (lo[1], hi[1]),
                                 tuple(np.linspace(lo[2], hi[2], 3)))  # fmt: skip
    return doc, result


def _publish(
    target: Path,
    doc: dict,
    result: BundleResult,
    points_xyz: np.ndarray | None,
    timings: dict[str, float],
    t_start: float,
) -> None:
    """The HTML report rendered, then ``target`` and both reports written and swapped in as one unit.

    Everything is computed before anything is written: a failure or Ctrl-C never leaves a new
    cameras.toml beside an old report. ``doc`` gets the warnings (logged), timings and output path.
    """
    t0 = time.perf_counter()
    for w in doc["warnings"]:
        log.warning("%s", w)
    cameras = {c.name: c for c in result.cameras}
    from gaitfit.calibration.report import render_calibration_html

    doc["timings_s"] = timings
    doc["output"] = str(target.resolve())
    page = render_calibration_html(doc, cameras, points_xyz)
    timings["report_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    with staging(target.parent) as staged:
        write_json(staged / REPORT_JSON, doc)
        atomic_write_text(staged / REPORT_HTML, page)
        write_cameras_toml(staged / target.name, cameras)
        publish(staged, target.parent, (target.name, REPORT_JSON, REPORT_HTML))
