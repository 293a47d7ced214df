"""Camera calibration by bundle adjustment in the floor frame (Calow 2005, app. G; SPEC §12).

Blinking-LED detection (``led``), the point list (``points``), starting cameras from control
points (``start``), board detection and intrinsics with OpenCV (``boards``), the bundle
adjustment of all cameras together (``bundle``), checks and quality figures (``quality``), the
HTML report (``report``) and ``gaitfit calibrate`` (``run``). See ``docs/calibration.md``.
"""

from gaitfit.calibration.bundle import BoardObservations, BundleResult, PointObservations, bundle_adjust
from gaitfit.calibration.led import LedDetections, LedPosition, detect_led, locate_led, sync_check
from gaitfit.calibration.points import LedPoints, read_observations_csv, read_points_csv
from gaitfit.calibration.run import CalibrateOptions, run_calibrate

__all__ = [
    "BoardObservations",
    "BundleResult",
    "CalibrateOptions",
    "LedDetections",
    "LedPoints",
    "LedPosition",
    "PointObservations",
    "bundle_adjust",
    "detect_led",
    "locate_led",
    "read_observations_csv",
    "read_points_csv",
    "run_calibrate",
    "sync_check",
]
