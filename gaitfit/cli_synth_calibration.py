"""``gaitfit synth-calibration``: a synthetic calibration folder (LED and board videos) with known truth.

Registered in :mod:`gaitfit.cli` with ``app.command("synth-calibration")(synth_calibration)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = ["synth_calibration"]


def synth_calibration(
    out: Annotated[Path, typer.Argument(help="Calibration folder to write.")],
    cameras: Annotated[int, typer.Option("--cameras", help="Number of cameras of the default rig.")] = 4,
    rig: Annotated[
        Path | None, typer.Option(help="A real rig's calibration instead of the default rig.")
    ] = None,
    width: Annotated[int, typer.Option(help="Image width (px) of the default rig.")] = 640,
    height: Annotated[int, typer.Option(help="Image height (px) of the default rig.")] = 480,
    fps: Annotated[float, typer.Option(help="Frame rate (Hz).")] = 25.0,
    frames_per_point: Annotated[
        int, typer.Option(help="LED frames per position (even; the LED is on in even frames).")
    ] = 10,
    seed: Annotated[int, typer.Option(help="Random seed (the folder is deterministic for a seed).")] = 0,
    noise: Annotated[float, typer.Option(help="Sensor noise level (1 = normal, 0 = none).")] = 1.0,
    delay: Annotated[
        str | None, typer.Option(help="A camera that runs one frame late (its LED is on in odd frames).")
    ] = None,
    board: Annotated[str, typer.Option(help="Board sequence: charuco, checkerboard or none.")] = "charuco",
    board_frames: Annotated[int, typer.Option(help="Board poses (frame 0 lies on the floor).")] = 40,
    distortion: Annotated[bool, typer.Option(help="Give the true cameras a mild lens distortion.")] = False,
    crf: Annotated[
        int, typer.Option(help="x264 quality: 0 lossless; 12 keeps the LED sub-pixel precision.")
    ] = 12,
    force: Annotated[bool, typer.Option(help="Write into a folder that is not empty.")] = False,
) -> None:
    """Render a synthetic calibration folder: LED and board videos, points.csv, rough and true cameras.

    Example: gaitfit synth-calibration calib/synth01 --seed 1 --delay cam2
    """
    from gaitfit.cli_progress import progress_bar
    from gaitfit.synth.calibration import CalibrationSynthOptions, synthesize_calibration

    options = CalibrationSynthOptions(
        n_cameras=cameras,
        rig=rig,
        width=width,
        height=height,
        fps=fps,
        frames_per_point=frames_per_point,
        seed=seed,
        noise=noise,
        delay=delay,
        board=board,
        board_frames=board_frames,
        distortion=distortion,
        crf=crf,
        force=force,
    )
    with progress_bar("rendering frames") as bar:
        task = bar.add_task("synth-calibration", total=None)
        result = synthesize_calibration(
            out, options, progress=lambda done, total: bar.update(task, completed=done, total=total)
        )
    kinds: dict[str, int] = {}
    for p in result.points:
        kinds[p.kind] = kinds.get(p.kind, 0) + 1
    by_kind = ", ".join(f"{n} {kind}" for kind, n in kinds.items())
    typer.echo(f"calibration folder: {result.folder.resolve()}")
    typer.echo(f"LED: {len(result.points)} positions ({by_kind}), {result.led_frames} frames per camera")
    if result.board is not None:
        typer.echo(f"board: {result.board.type}, {len(result.board_poses)} frames per camera")
    typer.echo(
        f"synthesised {len(result.cameras)} cameras at {options.fps:g} Hz "
        f"in {result.timings_s['total_s']:.1f} s"
    )
