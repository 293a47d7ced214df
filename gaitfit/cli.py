"""The ``gaitfit`` command line. Thin: it parses, calls one library function, prints.

Exit codes (DESIGN §1): 0 success, 1 the measurement failed, 2 bad usage or bad input file.
A user error never ends in a traceback: :func:`main` turns gaitfit's errors into one line.
"""

from __future__ import annotations

import atexit
import logging
import math
import os
import sys
import threading
from pathlib import Path
from typing import Annotated, Literal, NoReturn

import typer

from gaitfit import cli_options as opt
from gaitfit.cli_progress import progress_bar

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Markerless multi-camera gait analysis.")

log = logging.getLogger("gaitfit")


def _setup_logging(verbose: bool) -> None:
    from rich.console import Console
    from rich.logging import RichHandler

    handler = RichHandler(console=Console(stderr=True), show_time=False, show_path=False)
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO, handlers=[handler], format="%(message)s", force=True
    )


@app.callback()
def _root(verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Debug logging.")] = False) -> None:
    _setup_logging(verbose)


def _fit(keypoints_dir: Path, cameras: Path, out: Path, options) -> dict:  # noqa: ANN001
    from gaitfit.pipeline.fit_keypoints import run_fit_keypoints

    with progress_bar("fitting frames") as bar:
        task = bar.add_task("fit", total=None)
        summary = run_fit_keypoints(
            keypoints_dir,
            cameras,
            out,
            options,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    return summary


def _report(out: Path, summary: dict) -> None:
    frames = summary["frames"]
    typer.echo(
        f"fitted {frames['fitted']}/{frames['total']} frames; reprojection median "
        f"{summary['reprojection_px']['median']:.2f} px; sigma0 {summary['sigma0']:.3g}"
    )
    if frames["failed"]:
        typer.echo(f"{len(frames['failed'])} frames not fitted (see fit.json)", err=True)
    for line in _outcome_lines(out):
        typer.echo(line)
    typer.echo(f"results: {out.resolve()}")


@app.command("fit-keypoints")
def fit_keypoints(
    keypoints_dir: Annotated[Path, typer.Argument(help="Folder with one OpenPose-JSON folder per camera.")],
    cameras: Annotated[
        Path,
        typer.Option(
            "--cameras",
            help="cameras.toml, Pose2Sim/Anipose TOML, OpenCV XML (file or rig folder) or Qualisys .qca.txt.",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Results folder.")],
    fps: Annotated[float | None, typer.Option(help="Frame rate (Hz); default from trial.toml.")] = None,
    height: Annotated[
        float | None, typer.Option(help="Body height (m); default from trial.toml, else estimated.")
    ] = None,
    layout: Annotated[str, typer.Option(help="Keypoint layout: auto, BODY_25 or BODY_25B.")] = "auto",
    estimate_lengths: Annotated[
        bool, typer.Option(help="Estimate thigh, shank, foot and hip width over the trial.")
    ] = True,
    robust: Annotated[str, typer.Option(help="Robust re-weighting: huber, tukey or none.")] = "huber",
    sigma_px: Annotated[float, typer.Option(help="A-priori keypoint σ at confidence 1 (px).")] = 5.0,
    min_confidence: Annotated[float, typer.Option(help="Ignore keypoints below this confidence.")] = 0.3,
    model: Annotated[
        str, typer.Option(help="Body model: legs (12 DOFs), legs_obliquity, or a model .toml file.")
    ] = "legs",
    static: Annotated[
        Path | None,
        typer.Option(help="Keypoint folders of a static trial: estimate segment lengths there instead."),
    ] = None,
    max_condition: Annotated[
        float, typer.Option(help="Condition number above which a frame counts as rank deficient.")
    ] = 1e3,
    jobs: Annotated[
        int, typer.Option(help="Processes fitting the frames' chunks at once (0 = one per core).")
    ] = 0,
    force: Annotated[bool, typer.Option(help="Overwrite existing results.")] = False,
) -> None:
    """Fit the leg model to 2D keypoints of several cameras; write angles.csv, joints.csv, fit.json.

    Example: gaitfit fit-keypoints trial/keypoints --cameras trial/cameras.toml --out results
    """
    from gaitfit.errors import InputError
    from gaitfit.pipeline.fit_keypoints import FitKeypointsOptions

    losses: dict[str, Literal["huber", "tukey"] | None] = {"huber": "huber", "tukey": "tukey", "none": None}
    if robust not in losses:
        raise InputError(f"--robust: expected huber, tukey or none, got {robust!r}")
    options = FitKeypointsOptions(
        fps=fps,
        height_m=height,
        layout=layout,
        estimate_lengths=estimate_lengths,
        robust=losses[robust],
        sigma_px=sigma_px,
        min_confidence=min_confidence,
        force=force,
        model=model,
        static_keypoints_dir=static,
        max_condition=max_condition,
        jobs=jobs,
    )
    _report(out, _fit(keypoints_dir, cameras, out, options))


@app.command()
def analyze(
    trial: Annotated[Path, typer.Argument(help="Trial folder (DESIGN §4).")],
    out: Annotated[Path, typer.Option("--out", help="Results folder.")],
    motion_model: opt.MotionModel = "fourier",
    observations: opt.Observations = "contours",
    keypoints: Annotated[
        Path | None, typer.Option(help="Keypoint folders (default TRIAL/keypoints).")
    ] = None,
    init: Annotated[
        str | None,
        typer.Option(
            help="Starting values: auto (from the images, ch. 9; the default without keypoints/), a .toml "
            "with marked heel strikes (docs/initialisation.md), or an angles.csv."
        ),
    ] = None,
    estimate_shape: opt.EstimateShape = True,
    floor_sd: opt.FloorSd = 0.003,
    masks: Annotated[
        Path | None,
        typer.Option(
            help="Silhouettes to use instead of segmenting: DIR/<camera>/<frame:06d>.png, non-zero = subject."
        ),
    ] = None,
    jobs: opt.Jobs = 0,
    harmonics: opt.Harmonics = None,
    timing: opt.Timing = "phase",
    phase_smoothness: opt.PhaseSmoothness = 0.05,
    symmetric: opt.Symmetric = False,
    period_multiple: opt.PeriodMultiple = 1,
    cyclic: opt.Cyclic = None,
    window_strides: opt.WindowStrides = 5,
    sequence_lengths: opt.SequenceLengths = None,
    force: Annotated[bool, typer.Option(help="Overwrite existing results.")] = False,
) -> None:
    """Measure a trial from its images: segmentation, search rays, contour fit (6.13), motion model (8.14).

    Example: gaitfit analyze trials/walk01 --out results-walk01
    """
    options = opt.analyze_options(
        harmonics=harmonics, timing=timing, phase_smoothness=phase_smoothness, symmetric=symmetric,
        period_multiple=period_multiple, cyclic=cyclic, window_strides=window_strides,
        sequence_lengths=sequence_lengths, floor_sd=floor_sd, motion_model=motion_model,
        observations=observations, keypoints_dir=keypoints, init=init, estimate_shape=estimate_shape,
        masks_dir=masks, jobs=jobs, force=force,
    )  # fmt: skip
    from gaitfit.pipeline.analyze import run_analyze

    with progress_bar("analysing frames") as bar:
        task = bar.add_task("analyze", total=None)
        summary = run_analyze(
            trial, out, options, progress=lambda d, t: bar.update(task, completed=d, total=t)
        )
    frames = summary["frames"]
    _echo_start(summary)
    per_camera = ", ".join(f"{c} {v:.2f}" for c, v in summary["residual_rms_px"].items() if v is not None)
    typer.echo(f"fitted {frames['fitted']}/{frames['total']} frames; residual RMS (px): {per_camera}")
    if summary.get("motion"):
        m = summary["motion"]
        typer.echo(
            f"motion model: K = {m['harmonics']}, stride {m['stride_period_s']:.3f} s "
            f"(cadence {m['cadence_steps_per_min']:.1f} steps/min), {m['status']}"
        )
    if frames["failed"]:
        typer.echo(f"{len(frames['failed'])} frames not fitted (see fit.json)", err=True)
    for line in _outcome_lines(out):
        typer.echo(line)
    typer.echo(f"results: {out.resolve()}")


def _echo_start(summary: dict) -> None:
    """How an analysis started from the images (stdout) and the frames a camera did not see (stderr)."""
    init = summary.get("initialisation")
    if not init:
        return
    margin = init["leading_leg"]["relative_margin"]
    lead = (
        f"the other leg leading disagrees {margin:.0%} more with the silhouettes"
        if isinstance(margin, float) and math.isfinite(margin)
        else "which leg leads is undecided"
    )
    typer.echo(
        f"started from the images: cadence {init['cadence_start_steps_per_min']:.1f} steps/min "
        f"({init['phase_from']}, {init['phase_camera']}), heading {init['heading_start_deg']:.1f}°, {lead}"
    )
    for cam, where in init["frames_not_seen"].items():
        typer.echo(f"{cam} does not see the subject's head in frames {where}", err=True)


@app.command()
def synth(
    out: Annotated[Path, typer.Argument(help="Trial folder to write.")],
    cameras: Annotated[int, typer.Option("--cameras", help="Number of cameras of the default rig.")] = 4,
    rig: Annotated[
        Path | None, typer.Option(help="A real rig's calibration instead of the default rig.")
    ] = None,
    backgrounds: Annotated[
        str | None,
        typer.Option(help="The rig's empty-scene footage: pattern with {cam} (video, image folder, image)."),
    ] = None,
    frames: Annotated[int, typer.Option(help="Number of frames.")] = 60,
    fps: Annotated[
        float | None, typer.Option(help="Frame rate (Hz); default 50, or the recording's.")
    ] = None,
    width: Annotated[int, typer.Option(help="Image width (px).")] = 640,
    height: Annotated[int, typer.Option(help="Image height (px).")] = 480,
    motion: Annotated[
        Path | None, typer.Option(help="Motion file (.c3d .trc .amc .bvh); default a normative mean gait.")
    ] = None,
    start: Annotated[int, typer.Option(help="First frame of the motion file to use.")] = 0,
    direction: Annotated[str, typer.Option(help="Walking direction: +x or -x.")] = "+x",
    subject_height: Annotated[
        float | None,
        typer.Option(help="Body height (m); default 1.75 (mean gait) or the recording's own height."),
    ] = None,
    seed: Annotated[int, typer.Option(help="Random seed (the trial is deterministic for a seed).")] = 0,
    noise: Annotated[float, typer.Option(help="Sensor noise level (1 = normal, 0 = none).")] = 1.0,
    overground: Annotated[
        bool | None, typer.Option("--overground/--treadmill", help="Treadmill recordings: walk over ground.")
    ] = None,
    speed: Annotated[float | None, typer.Option(help="Mean gait: walking speed (m/s).")] = None,
    cadence: Annotated[float | None, typer.Option(help="Mean gait: cadence (steps/min).")] = None,
    step_width: Annotated[float, typer.Option(help="Mean gait: step width (m).")] = 0.1,
    motion_blur: Annotated[bool, typer.Option(help="Blur the subject over half a frame interval.")] = False,
    lossless: Annotated[
        bool, typer.Option(help="PNG image folders video/<cam>/ instead of H.264 videos (exact pixels).")
    ] = False,
    force: Annotated[bool, typer.Option(help="Overwrite an existing trial.")] = False,
) -> None:
    """Render a synthetic multi-camera walking trial with known truth.

    Example: gaitfit synth trials/walk01 --frames 60 --seed 1
    """
    from gaitfit.errors import InputError
    from gaitfit.synth.trial import SynthOptions, synthesize

    if direction not in ("+x", "-x"):
        raise InputError(f"--direction: expected +x or -x, got {direction!r}")
    options = SynthOptions(
        n_cameras=cameras,
        rig=rig,
        backgrounds=backgrounds,
        frames=frames,
        fps=fps,
        width=width,
        height=height,
        motion=motion,
        start=start,
        direction=1.0 if direction == "+x" else -1.0,
        subject_height_m=subject_height,
        seed=seed,
        noise=noise,
        overground=overground,
        force=force,
        speed_m_s=speed,
        cadence_steps_per_min=cadence,
        step_width_m=step_width,
        motion_blur=motion_blur,
        lossless=lossless,
    )
    with progress_bar("rendering frames") as bar:
        task = bar.add_task("synth", total=None)
        result = synthesize(
            out, options, progress=lambda done, total: bar.update(task, completed=done, total=total)
        )
    typer.echo(
        f"synthesised {len(result.x)} frames × {len(result.cameras)} cameras at {result.fps:g} Hz "
        f"in {result.timings_s['total_s']:.1f} s"
    )
    typer.echo(f"trial: {result.folder.resolve()}")
    typer.echo(f"preview: {(result.folder / 'preview.png').resolve()}")


@app.command("trial")
def trial(
    out: Annotated[Path, typer.Argument(help="Trial folder to write.")],
    videos: Annotated[
        str, typer.Option(help="The videos or image folders: pattern with {cam}, e.g. 'rig/{cam}/video.avi'.")
    ],
    calibration: Annotated[
        Path, typer.Option(help="The cameras: cameras.toml, Pose2Sim TOML, OpenCV XML or folder, Qualisys.")
    ],
    backgrounds: Annotated[
        str | None, typer.Option(help="Empty-scene footage per camera: pattern with {cam} (video or image).")
    ] = None,
    fps: Annotated[float | None, typer.Option(help="Frame rate (Hz); default the videos'.")] = None,
    subject_height: Annotated[float | None, typer.Option(help="The subject's body height (m).")] = None,
    name: Annotated[str | None, typer.Option(help="Trial name; default the folder's.")] = None,
    up: Annotated[
        str, typer.Option(help="The calibration's up axis: auto, +z, -z, +y or -y (turned so that z is up).")
    ] = "auto",
    force: Annotated[bool, typer.Option(help="Overwrite an existing trial.")] = False,
) -> None:
    """Make a trial folder from a lab's videos and calibration, the world turned z-up.

    Example: gaitfit trial trials/uu --videos 'uu_4cam/{cam}/video.avi' --calibration uu_4cam
    --backgrounds 'uu_4cam/{cam}/background.avi' --subject-height 1.75
    """
    from gaitfit.pipeline.make_trial import make_trial

    with progress_bar("storing videos") as bar:
        task = bar.add_task("trial", total=None)
        result = make_trial(
            out, videos, calibration, backgrounds=backgrounds, fps=fps, subject_height_m=subject_height,
            name=name, up=up, force=force,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )  # fmt: skip
    turned = "" if result.up == "+z" else f"; the calibration's {result.up} axis is up now (world turned)"
    how = ", ".join(f"{c} {h}" for c, h in result.videos.items())
    bg = "; backgrounds from the empty-scene footage" if result.backgrounds else ""
    typer.echo(
        f"trial: {len(result.cameras)} cameras × {result.n_frames} frames at {result.fps:g} Hz ({how})"
        f"{turned}{bg}: {result.folder}"
    )


@app.command("detect")
def detect(
    trial: Annotated[Path, typer.Argument(help="Trial folder (trial.toml, video/<cam>).")],
    out: Annotated[Path | None, typer.Option(help="Keypoints folder; default TRIAL/keypoints.")] = None,
    force: Annotated[bool, typer.Option(help="Replace keypoints that exist.")] = False,
) -> None:
    r"""2D keypoints of every camera with the built-in detector (BlazePose; extra gaitfit\[detect]).

    Written as OpenPose BODY_25 JSON, one file per frame, in TRIAL/keypoints/<cam>/, which
    fit-keypoints and analyze read. Example: gaitfit detect trials/walk01
    """
    from gaitfit.pipeline.detect import run_detect

    with progress_bar("detecting {task.description}") as bar:  # one bar per camera
        tasks: dict[str, int] = {}

        def progress(cam: str, done: int, total: int) -> None:
            if cam not in tasks:
                tasks[cam] = bar.add_task(cam, total=total)
            bar.update(tasks[cam], completed=done)

        result = run_detect(trial, out, force=force, progress=progress)
    found = ", ".join(f"{c} {n}/{result.n_frames}" for c, n in result.with_person.items())
    typer.echo(f"keypoints: a person in {found} frames ({result.seconds:.1f} s): {result.folder}")


def _outcome_lines(results: Path) -> list[str]:
    """One-line summaries of the gait outcomes in a results folder (what a lab reads first)."""
    import math

    from gaitfit.io.results import read_results_json, read_scores_json

    lines = []
    st_path, sc_path = results / "spatiotemporal.json", results / "scores.json"

    def f(doc: dict, key: str, fmt: str) -> str:
        v = doc.get(key)
        return format(v, fmt) if isinstance(v, (int, float)) and math.isfinite(v) else "–"

    if st_path.exists():
        st = read_results_json(st_path)

        lines.append(
            f"gait: cadence {f(st, 'cadence_steps_per_min', '.1f')} steps/min, "
            f"speed {f(st, 'speed_m_s', '.2f')} m/s, "
            f"stride {f(st, 'stride_length_m', '.2f')} m, stance {f(st, 'stance_pct', '.1f')} %, "
            f"step width {f(st, 'step_width_m', '.3f')} m (events: {st.get('events_method', '?')})"
        )
    if sc_path.exists():
        sc = read_scores_json(sc_path)
        g = sc["gps_deg"]
        lines.append(
            f"Gait Profile Score (8 variables, {sc['normative']} {sc['speed_class']}): "
            f"left {f(g, 'l', '.1f')}°, right {f(g, 'r', '.1f')}°, overall {f(g, 'overall', '.1f')}°"
        )
    return lines


@app.command()
def demo(
    out: Annotated[
        Path, typer.Option("--out", help="Folder for the synthetic trial, its results and the archive.")
    ] = Path("demo-results"),
    force: Annotated[bool, typer.Option(help="Overwrite existing results.")] = False,
    frames: Annotated[int, typer.Option(help="Number of frames to synthesise (25 Hz).")] = 120,
    db: Annotated[
        str | None, typer.Option("--db", help="Archive URL or SQLite file (default OUT/archive.sqlite).")
    ] = None,
) -> None:
    """The main job on a synthetic trial: synth → analyze → report → archive.

    Renders a 4-camera mean-gait trial into OUT/trial, analyses it with the motion model (started
    from the images alone, ch. 9) into OUT/results, writes OUT/results/report.html, adds
    the trial to the archive and prints the report's path. Example: gaitfit demo --out demo-results
    """
    from gaitfit.pipeline.demo import run_demo

    with progress_bar("{task.description}") as bar:
        rendering = bar.add_task("rendering frames", total=None)
        fitting = bar.add_task("analysing frames", total=None)
        done = run_demo(
            out, force, frames, db,
            on_synth=lambda d, t: bar.update(rendering, completed=d, total=t),
            on_analyze=lambda d, t: bar.update(fitting, completed=d, total=t),
        )  # fmt: skip
    summary = done.summary
    _echo_start(summary)
    errors = ", ".join(f"{n} {e:.2f}" for n, e in done.angle_rms_deg.items())
    typer.echo(f"joint-angle RMS error vs ground truth (deg): {errors}")
    m = summary["motion"]
    typer.echo(f"fitted {summary['frames']['fitted']}/{summary['frames']['total']} frames; motion model "
               f"K = {m['harmonics']}, {m['status']}; sigma0 {summary['sigma0']:.3f}")  # fmt: skip
    for line in _outcome_lines(done.results):
        typer.echo(line)
    url = done.archive
    if done.added:
        typer.echo(f"archive: added as trial {done.trial_id} to {url} (gaitfit db list --db {url})")
    else:
        typer.echo(f"archive: already there as trial {done.trial_id} ({url})")
    typer.echo(f"synthetic trial: {done.trial.resolve()} (look at preview.png)")
    typer.echo(f"results: {done.results.resolve()}")
    typer.echo(f"report: {done.report.resolve()}")


from gaitfit.cli_batch import batch  # noqa: E402 - light (typer only); dask is imported per call
from gaitfit.cli_calibrate import calibrate  # noqa: E402 - light (typer only); the calibration is imported per call
from gaitfit.cli_db import db_app  # noqa: E402 - light (typer only); the archive is imported per command
from gaitfit.cli_report import report  # noqa: E402 - light (typer only); plotly is imported per call
from gaitfit.cli_synth_calibration import synth_calibration  # noqa: E402 - light (typer only)

app.command("report")(report)
app.command("batch")(batch)
app.command("synth-calibration")(synth_calibration)
app.command("calibrate")(calibrate)
app.add_typer(db_app, name="db")


def main() -> None:
    """Entry point of the ``gaitfit`` console script."""
    try:
        _main()
    except SystemExit as exc:
        _exit(exc.code)
    _exit(0)


def _exit(code: str | int | None) -> NoReturn:
    """End the process with ``code``, as ``sys.exit(code)`` does, but without the interpreter's teardown.

    The work is done and every file written is closed and in place: the exit handlers are run
    (logging, multiprocessing's children, weakref finalizers; :mod:`atexit`), the standard streams
    flushed, and the process ends. The interpreter's teardown would only free what is left —
    numba's compiled code, the models, the arrays — object by object, 0.15–0.2 s after an
    analysis (its garbage collection alone 0.06–0.11 s). Where another thread still runs, the
    normal exit waits for it.
    """
    main_thread = threading.main_thread()
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not main_thread):
        sys.exit(code)
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:  # sys.exit("message"): the message on stderr, status 1
        print(code, file=sys.stderr)
        status = 1
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (`gaitfit … | head`): as Python's own exit, 120
            status = status or 120
    os._exit(status)


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is among the causes of ``exc``.

    A SIGINT that lands while numba boxes a kernel's results comes out as ``SystemError:
    CPUDispatcher(...) returned a result with an exception set``, caused by a SystemError of
    ``_numba_unpickle``, caused by the KeyboardInterrupt.
    """
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _main() -> None:
    from gaitfit.errors import GaitfitError

    try:
        app()
    except GaitfitError as exc:
        print(f"gaitfit: error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        print("gaitfit: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:  # noqa: BLE001 - a case nobody foresaw: one line; -v shows the traceback
        if _caused_by_interrupt(exc):  # Ctrl-C inside a compiled (numba) kernel
            print("gaitfit: interrupted", file=sys.stderr)
            sys.exit(130)
        verbose = logging.getLogger().getEffectiveLevel() <= logging.DEBUG
        if verbose:
            import traceback

            traceback.print_exc()
        text = " ".join(str(exc).split())
        text = text if len(text) <= 300 else text[:300] + " …"
        hint = "" if verbose else " (run with -v for the traceback)"
        print(f"gaitfit: internal error: {type(exc).__name__}: {text}{hint}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
