"""``gaitfit calibrate``: all cameras together by bundle adjustment (app. G, docs/calibration.md).

Registered in :mod:`gaitfit.cli` with ``app.command("calibrate")(calibrate)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = ["calibrate"]


def calibrate(
    folder: Annotated[
        Path, typer.Argument(help="Calibration folder (LED videos and points.csv, or board videos).")
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="Calibration to write; default DIR/cameras.toml.")
    ] = None,
    led: Annotated[
        Path | None, typer.Option("--led", help="LED point list (default DIR/points.csv).")
    ] = None,
    board: Annotated[
        Path | None,
        typer.Option(
            "--board", help="Board description (board.toml, caliscope charuco.toml, OpenCV checkerboard.xml)."
        ),
    ] = None,
    initial: Annotated[
        Path | None,
        typer.Option(
            "--initial", help="Starting cameras: rough poses (LED; tape measure), or the lenses (boards)."
        ),
    ] = None,
    interior: Annotated[
        str | None,
        typer.Option(help="Interior parameters to adjust, e.g. 'c,hx,hy' or 'c,h,s_y,k1,k2', or 'none'."),
    ] = None,
    sigma_px: Annotated[float | None, typer.Option(help="σ of an image measurement (px).")] = None,
    origin_frame: Annotated[
        int | None, typer.Option(help="Board calibrations: the frame whose board pose is the world frame.")
    ] = None,
    force: Annotated[bool, typer.Option(help="Replace an existing calibration and report.")] = False,
) -> None:
    """Calibrate all cameras together (bundle adjustment in the floor frame) and write cameras.toml.

    Example: gaitfit calibrate calib/ --out trial/cameras.toml
    (or: gaitfit calibrate calib/ --initial rough.toml)
    """
    from gaitfit.calibration.run import REPORT_HTML, CalibrateOptions, run_calibrate
    from gaitfit.cli_progress import progress_bar
    from gaitfit.errors import InputError

    names = None
    if interior is not None:
        names = tuple(n.strip() for n in interior.split(",") if n.strip())
        if names == ("none",):
            names = ()
        elif not names:
            raise InputError("--interior: give parameters, e.g. 'c,hx,hy', or 'none' to keep the lenses")
    options = CalibrateOptions(led=led, board=board, initial=initial, interior=names, sigma_px=sigma_px,
                               origin_frame=origin_frame, force=force)  # fmt: skip
    with progress_bar("reading calibration videos") as bar:
        task = bar.add_task("calibrate", total=None)
        doc = run_calibrate(
            folder, out, options, progress=lambda d, t: bar.update(task, completed=d, total=t)
        )
    adj = doc["adjustment"]
    typer.echo(f"calibrated {len(doc['cameras'])} cameras from {doc['kind']}: sigma0 {adj['sigma0']:.3f}, "
               f"redundancy {adj['redundancy']} (n {adj['n_observations']} − u {adj['n_unknowns']}), "
               f"reprojection RMS {doc['rms_px']:.3f} px")  # fmt: skip
    for name, cam in doc["cameras"].items():
        flag = "  runs one frame late" if cam.get("delayed") else ""
        rms = cam.get("rms_px")
        rms_text = f"{rms:.3f} px RMS" if isinstance(rms, float) else ""
        n = cam.get("n_points")
        typer.echo(f"  {name}: {'' if n is None else f'{n} points, '}{rms_text}{flag}")
    vol = doc.get("volume", {}).get("error_mm", {})
    if vol.get("median") is not None:
        typer.echo(f"expected 3D error across the walking volume: median {vol['median']:.2f} mm, "
                   f"p95 {vol['p95']:.2f} mm, max {vol['max']:.2f} mm")  # fmt: skip
    t = doc["timings_s"]
    typer.echo(f"detection {t.get('detection_s', 0):.1f} s, adjustment {t.get('adjustment_s', 0):.1f} s")
    typer.echo(f"cameras: {doc['output']}")
    typer.echo(f"report: {Path(doc['output']).with_name(REPORT_HTML)}")
