"""Errors raised by gaitfit; every message names the file, field or argument concerned."""

from __future__ import annotations

__all__ = [
    "GaitfitError",
    "InputError",
    "ModelFileError",
    "CalibrationError",
    "KeypointError",
    "MeasurementError",
]


class GaitfitError(Exception):
    """Base class of all gaitfit errors."""

    exit_code = 1


class InputError(GaitfitError, ValueError):
    """Bad usage or a bad input file (exit code 2)."""

    exit_code = 2


class ModelFileError(InputError):
    """A body model description file is malformed."""


class CalibrationError(InputError):
    """A camera calibration file is missing, malformed or inconsistent."""


class KeypointError(InputError):
    """A 2D keypoint file or folder is malformed."""


class MeasurementError(GaitfitError):
    """The measurement failed (rank defect, no person found, …) (exit code 1)."""
