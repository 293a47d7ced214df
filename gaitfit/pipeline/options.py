"""The options of ``gaitfit analyze`` and of its motion model, checked when they are made.

Light on purpose (numpy and gaitfit's errors only): the command line builds and checks these before
it imports the pipeline, so a bad option is refused at once, before any file is read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaitfit.errors import InputError

__all__ = ["CYCLIC", "OBSERVATIONS", "SYMMETRIC_PAIRS", "AnalyzeOptions", "MotionModelOptions"]

#: What ``--observations`` may name.
OBSERVATIONS = ("contours", "keypoints", "contours+keypoints")
#: The source's split (ch. 8.1.1): these DOFs are Fourier series, the others one value per frame.
CYCLIC = (
    "pelvis_tz",
    "hip_flex_l",
    "knee_flex_l",
    "ankle_flex_l",
    "hip_flex_r",
    "knee_flex_r",
    "ankle_flex_r",
)
#: Left/right pairs of the symmetric variant (R8.3): right(θ) = left(θ + ½).
SYMMETRIC_PAIRS = (
    ("hip_flex_l", "hip_flex_r"),
    ("knee_flex_l", "knee_flex_r"),
    ("ankle_flex_l", "ankle_flex_r"),
)


@dataclass(frozen=True)
class MotionModelOptions:
    """Options of the motion model (``gaitfit analyze --motion-model fourier``).

    Attributes
    ----------
    harmonics : int or None
        K of every cyclic DOF; None chooses it by BIC on the per-frame fits (at most ``max_harmonics``).
    max_harmonics : int
    timing : {"phase", "period", "fixed"}
        A gait phase θ_t per frame (8.25), one period T (8.16), or θ = t/T fixed.
    symmetric : bool
        Left and right flexion share coefficients half a cycle apart (R8.3).
    cyclic : tuple of str
        Cyclic DOFs; the others are sequence-variable.
    phase_sd : float
        σ of θ's second difference (cycles/s², 8.28–8.30); smaller is smoother.
    variable_sd : (float, float) or None
        σ of the second difference of sequence-variable translations (m/s²) and rotations
        (rad/s²), a weak smoothness condition; None: none.
    period_range_s : (float, float)
        Range of the period search (s).
    period_multiple : int
        Fourier series over this many strides (8.22): sub-harmonics for stride-to-stride variation.
    aperiodic_sd : (float, float) or None
        Per-frame corrections of the cyclic DOFs (ch. 8.2.1) held small with this σ for rotations
        (rad) and translations (m) — by default 2° and 10 mm, about the stride-to-stride variation
        of healthy gait; None: purely periodic.
    window_strides : int or None
        Trials longer than 1.5 × this many strides are processed in overlapping windows of it
        (ch. 8.2.2), each with its own motion model; None: one model for the whole trial.
    window_overlap_strides : float
        Overlap of neighbouring windows (strides).
    max_rounds, max_iterations : int
        Correspondence searches, and Gauss–Newton steps per search.
    converge_sd : float
        Rounds stop when no state moves more than the per-frame tolerance or this many σ̂ (or
        only ≤ 1 % of the values, by less than three times that).
    estimate_lengths : tuple of str
        Segment lengths estimated as global unknowns of the sequence adjustment (e.g. ``thigh``,
        ``shank``), each with a weak prior at its starting value (the shape fit's); empty: all
        lengths held. Trials in several windows keep them held.
    length_prior_sd_rel : float or None
        σ of those priors as a fraction of each length; None: the σ̂ the lengths come with (the
        shape fit's), 10 % of the length where there is none.
    """

    harmonics: int | None = None
    max_harmonics: int = 6
    timing: str = "phase"
    symmetric: bool = False
    cyclic: tuple[str, ...] = CYCLIC
    phase_sd: float = 0.05
    variable_sd: tuple[float, float] | None = (5.0, 10.0)
    period_range_s: tuple[float, float] = (0.6, 2.0)
    period_multiple: int = 1
    aperiodic_sd: tuple[float, float] | None = (float(np.radians(2.0)), 0.01)
    window_strides: int | None = 5
    window_overlap_strides: float = 1.0
    max_rounds: int = 6
    max_iterations: int = 2
    converge_sd: float = 1.0
    estimate_lengths: tuple[str, ...] = ()
    length_prior_sd_rel: float | None = None

    def __post_init__(self) -> None:
        if self.harmonics is not None and not 1 <= self.harmonics <= 20:
            raise InputError(f"--harmonics: expected 1 … 20, got {self.harmonics}")
        if self.timing not in ("phase", "period", "fixed"):
            raise InputError(f"--timing: expected phase, period or fixed, got {self.timing!r}")
        if not self.phase_sd > 0:
            raise InputError(f"--phase-smoothness: expected a σ > 0 (cycles/s²), got {self.phase_sd}")
        if not 1 <= self.period_multiple <= 4:
            raise InputError(f"--period-multiple: expected 1 … 4, got {self.period_multiple}")
        if self.window_strides is not None and self.window_strides < 2:
            raise InputError(f"--window-strides: expected 2 or more, got {self.window_strides}")
        if self.window_strides is not None and not 0 < self.window_overlap_strides <= self.window_strides - 1:
            raise InputError(
                f"window overlap: expected (0, window_strides − 1] strides, got {self.window_overlap_strides}"
            )
        if len(set(self.cyclic)) != len(self.cyclic) or not self.cyclic:
            raise InputError(f"--cyclic: expected distinct DOF names, got {', '.join(self.cyclic) or 'none'}")
        if self.symmetric:
            missing = [d for pair in SYMMETRIC_PAIRS for d in pair if d not in self.cyclic]
            if missing:
                raise InputError(f"--symmetric: {missing[0]} must be cyclic (see --cyclic)")
        object.__setattr__(self, "estimate_lengths", tuple(self.estimate_lengths))
        if len(set(self.estimate_lengths)) != len(self.estimate_lengths):
            raise InputError(
                f"--estimate-lengths: expected distinct names, got {', '.join(self.estimate_lengths)}"
            )
        if self.length_prior_sd_rel is not None and not self.length_prior_sd_rel > 0:
            raise InputError(f"length prior: expected a relative σ > 0, got {self.length_prior_sd_rel}")
        lo, hi = self.period_range_s
        if not 0 < lo < hi:
            raise InputError(f"period range must be 0 < min < max, got {self.period_range_s}")


@dataclass(frozen=True)
class AnalyzeOptions:
    """Options of ``gaitfit analyze`` (DESIGN §1)."""

    motion_model: str = "fourier"
    observations: str = "contours"
    keypoints_dir: str | Path | None = None
    init: str | Path | None = None
    overlay_frames: int = 3
    estimate_shape: bool = True
    shape_frames: int = 12
    floor_sd_m: float | None = 0.003
    masks_dir: str | Path | None = None
    jobs: int = 0
    motion: MotionModelOptions = field(default_factory=MotionModelOptions)
    force: bool = False
    start_method: str = "fork"  # the worker processes': fork, spawn or forkserver (same results)

    def __post_init__(self) -> None:
        if self.motion_model not in ("none", "fourier"):
            raise InputError(f"--motion-model: expected none or fourier, got {self.motion_model!r}")
        if self.observations not in OBSERVATIONS:
            raise InputError(
                f"--observations: expected one of {', '.join(OBSERVATIONS)}, got {self.observations!r}"
            )
        if self.jobs < 0:
            raise InputError(f"--jobs: expected 0 (automatic) or more, got {self.jobs}")
        if self.start_method not in ("fork", "spawn", "forkserver"):
            raise InputError(f"start method: expected fork, spawn or forkserver, got {self.start_method!r}")
        if self.floor_sd_m is not None and not self.floor_sd_m > 0:
            raise InputError(f"--floor-sd: expected a σ > 0 in metres, got {self.floor_sd_m}")
