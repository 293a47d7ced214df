"""``fit.json`` of ``gaitfit analyze`` as one frozen record (DESIGN §5), built when the analysis is done.

The fields are the file's keys in its order; :meth:`AnalysisRecord.as_json` gives the content.
``inputs`` holds the SHA-256 of every input file and of the options that change the results, as
``fit-keypoints`` records its inputs: two results folders with the same ``inputs`` were made from
the same bytes the same way.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import gaitfit
from gaitfit.io.checksums import files_sha256, folder_sha256, values_sha256
from gaitfit.pipeline.analyze_inputs import AnalyzeInputs
from gaitfit.pipeline.options import AnalyzeOptions

__all__ = ["AnalysisRecord", "input_checksums"]

#: Options left out of ``options_sha256``: those that do not change the results (how, not what),
#: and the input paths, whose files' contents are checksummed themselves.
_UNHASHED = ("force", "jobs", "start_method", "overlay_frames", "keypoints_dir", "masks_dir", "init")


@dataclass(frozen=True)
class AnalysisRecord:
    """What ``fit.json`` says of an analysis; see docs/formats.md for every key."""

    method: str
    sigma0: float | None
    redundancy: int
    iterations: int
    rank_defect: int
    residual_rms_px: dict[str, float | None]
    observations_per_camera: dict[str, int]
    frames: dict[str, Any]
    motion: dict[str, Any] | None
    per_frame_failed: dict[str, str]
    per_frame_refitted: Any
    fps: float
    observations: str
    silhouettes: str
    motion_model: str
    starting_values: str
    initialisation: dict[str, Any] | None
    segment_lengths_m: dict[str, Any]
    shape_fit: dict[str, Any] | None
    floor_contact_sd_m: float | None
    uncertainty: dict[str, Any]
    views: dict[str, Any]
    warnings: list[str]
    jobs: int
    timings_s: dict[str, float]
    trial: dict[str, str]
    inputs: dict[str, Any]

    def as_json(self) -> dict[str, Any]:
        """The ``fit.json`` content: the software and its version, then the fields in order."""
        out: dict[str, Any] = {"software": "gaitfit", "software_version": gaitfit.__version__}
        out.update((f.name, getattr(self, f.name)) for f in fields(self))
        return out


def input_checksums(inputs: AnalyzeInputs, options: AnalyzeOptions, model_source: str) -> dict[str, Any]:
    """``fit.json`` ``inputs``: the SHA-256 of the trial's files that were read, and of the options.

    The trial file, the calibration, the videos (or image folders), the empty-scene images, the
    keypoints where they were used, given masks, the ``--init`` file, and the options that change
    the results (not ``--force``, ``--jobs``, the workers' start method or the overlays).
    """
    trial = inputs.trial
    out: dict[str, Any] = {
        "trial_sha256": files_sha256([trial / "trial.toml"]) if (trial / "trial.toml").is_file() else None,
        "cameras": str(inputs.cameras_path),
        "cameras_sha256": files_sha256([inputs.cameras_path]),
        "video_sha256": folder_sha256(trial / "video"),
        "background_sha256": folder_sha256(trial / "background", "*.png"),
        "model": model_source,
        "start": inputs.start,
    }
    used_keypoints = inputs.start == "keypoints" or "keypoints" in options.observations
    if used_keypoints or (inputs.start == "file" and inputs.keypoints_dir.is_dir()):
        out.update(
            keypoints_dir=str(inputs.keypoints_dir),
            keypoints_sha256=folder_sha256(inputs.keypoints_dir, "*.json"),
        )
    if inputs.given is not None:
        out.update(masks_dir=str(inputs.given.root), masks_sha256=folder_sha256(inputs.given.root))
    if inputs.start in ("file", "manual"):
        out.update(init=str(options.init), init_sha256=files_sha256([Path(str(options.init))]))
    settings = {k: v for k, v in asdict(options).items() if k not in _UNHASHED}
    out["options_sha256"] = values_sha256(settings)
    return out
