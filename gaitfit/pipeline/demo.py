"""``gaitfit demo``: the main job on a synthetic trial — synth → analyze → report → archive.

A 4-camera mean-gait trial at 25 Hz is rendered into ``OUT/trial``, analysed with the motion
model from the images alone (ch. 9) into ``OUT/results``, its report written and the trial added
to the archive; the joint-angle RMS error against the trial's truth says how well it went.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaitfit.body import load_model
from gaitfit.errors import InputError
from gaitfit.io.atomic import prepare_output_dir
from gaitfit.io.results import read_angles_csv
from gaitfit.pipeline.analyze import AnalyzeOptions, run_analyze
from gaitfit.synth.trial import SynthOptions, synthesize

__all__ = ["DemoResult", "run_demo"]

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class DemoResult:
    """What :func:`run_demo` made.

    Attributes
    ----------
    trial, results, report : pathlib.Path
        The synthetic trial, the results folder and its report.
    summary : dict
        The analysis's ``fit.json`` content.
    angle_rms_deg : dict of str to float
        RMS error against the truth per joint angle (deg).
    archive : str
        The archive's URL.
    trial_id : int
        The trial's id in the archive.
    added : bool
        False when the archive held these results already.
    """

    trial: Path
    results: Path
    report: Path
    summary: dict[str, Any]
    angle_rms_deg: dict[str, float]
    archive: str
    trial_id: int
    added: bool


def run_demo(
    out: str | Path,
    force: bool = False,
    frames: int = 120,
    db: str | None = None,
    on_synth: Progress | None = None,
    on_analyze: Progress | None = None,
) -> DemoResult:
    """Synthesise, analyse, report and archive the demo trial into ``out``.

    Raises
    ------
    InputError
        Fewer than 40 frames, or a trial or results in ``out`` without ``force`` (checked before
        anything is written).
    """
    from gaitfit.report import write_report
    from gaitfit.store import Archive, DuplicateTrialError

    if frames < 40:
        raise InputError(f"--frames: the demo needs at least 40 (1.6 s, more than a stride), got {frames}")
    root = Path(out)
    results = root / "results"
    if (root / "trial").is_dir() and any((root / "trial").iterdir()) and not force:  # as synth refuses
        raise InputError(f"{root / 'trial'}: holds a trial; use --force to overwrite")
    prepare_output_dir(results, force)
    options = SynthOptions(frames=frames, fps=25.0, seed=1, force=True)
    trial = synthesize(root / "trial", options, progress=on_synth)
    summary = run_analyze(trial.folder, results, AnalyzeOptions(init="auto", force=True), progress=on_analyze)
    legs = load_model("legs")
    got = read_angles_csv(results / "angles.csv", legs)["x"]
    err = np.degrees(np.sqrt(np.nanmean((got - trial.x)[:, 4:] ** 2, axis=0)))
    report = write_report([results], None, True)
    url = db if db is not None else str(root / "archive.sqlite")
    with Archive(url) as archive:
        try:
            trial_id = archive.add(results, subject="demo", session="synthetic", tags=["demo", "mean-gait"])
            added = True
        except DuplicateTrialError as exc:
            trial_id, added = exc.existing_id, False
    rms = {n: float(e) for n, e in zip(legs.dof_names[4:], err, strict=True)}
    return DemoResult(trial.folder, results, report, summary, rms, url, trial_id, added)
