"""The options of ``gaitfit analyze`` that ``gaitfit batch`` shares, declared once (typer).

Light (typer only). :func:`analyze_options` turns the values into :class:`~gaitfit.pipeline.options.
AnalyzeOptions`, which checks them before the pipeline is imported.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from gaitfit.pipeline.options import AnalyzeOptions

__all__ = [
    "Cyclic", "EstimateShape", "FloorSd", "Harmonics", "Jobs", "MotionModel", "Observations",
    "PeriodMultiple", "PhaseSmoothness", "SequenceLengths", "Symmetric", "Timing", "WindowStrides",
    "analyze_options",
]  # fmt: skip

MotionModel = Annotated[
    str, typer.Option(help="fourier (all frames with the gait-cycle model, ch. 8) or none (per frame).")
]
Observations = Annotated[str, typer.Option(help="contours, keypoints or contours+keypoints.")]
EstimateShape = Annotated[
    bool, typer.Option(help="First estimate hip width, thigh, shank, cone radii, foot outline (4.12).")
]
FloorSd = Annotated[
    float | None, typer.Option(help="σ (m) of 'the lowest sole point is on the floor'; 0 = off.")
]
Jobs = Annotated[
    int, typer.Option(help="Worker processes for the fits, cameras segmented at once (0 = one per core).")
]
Harmonics = Annotated[
    int | None, typer.Option(help="Fourier harmonics K per cyclic DOF (default: chosen by BIC).")
]
Timing = Annotated[
    str, typer.Option(help="phase (θ per frame, 8.25), period (one T, 8.16) or fixed (θ = t/T).")
]
PhaseSmoothness = Annotated[
    float, typer.Option(help="σ of θ's second difference (cycles/s², 8.28); smaller = steadier cadence.")
]
Symmetric = Annotated[
    bool, typer.Option(help="Left and right flexion share one curve, half a cycle apart (R8.3).")
]
PeriodMultiple = Annotated[
    int, typer.Option(help="Fourier series over this many strides (8.22), for stride-to-stride change.")
]
Cyclic = Annotated[
    str | None,
    typer.Option(help="Comma-separated DOFs that are Fourier series (default: pelvis_tz and the flexions)."),
]
WindowStrides = Annotated[
    int, typer.Option(help="Long trials in overlapping windows of this many strides (8.2.2); 0 = off.")
]
SequenceLengths = Annotated[
    str | None,
    typer.Option(
        help="Comma-separated segment lengths the motion model estimates (e.g. thigh,shank); none = "
        "hold the shape fit's. Default: see MotionModelOptions.estimate_lengths."
    ),
]


def _names(text: str, empty: tuple[str, ...] = ("",)) -> tuple[str, ...]:
    return tuple(c.strip() for c in text.split(",") if c.strip() not in empty)


def analyze_options(
    *,
    harmonics: int | None,
    timing: str,
    phase_smoothness: float,
    symmetric: bool,
    period_multiple: int,
    cyclic: str | None,
    window_strides: int,
    sequence_lengths: str | None,
    floor_sd: float | None,
    **given: Any,
) -> AnalyzeOptions:
    """:class:`AnalyzeOptions` from the command line's values; ``given`` its fields as they are."""
    from gaitfit.pipeline.options import AnalyzeOptions, MotionModelOptions  # light: checked first

    lists: dict[str, Any] = {}  # the lists given; the others keep MotionModelOptions' defaults
    if cyclic:
        lists["cyclic"] = _names(cyclic)
    if sequence_lengths is not None:
        lists["estimate_lengths"] = _names(sequence_lengths, ("", "none"))
    motion = MotionModelOptions(harmonics=harmonics, timing=timing, phase_sd=phase_smoothness,
                                symmetric=symmetric, period_multiple=period_multiple,
                                window_strides=window_strides or None, **lists)  # fmt: skip
    return AnalyzeOptions(floor_sd_m=floor_sd or None, motion=motion, **given)
