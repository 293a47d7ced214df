"""Per-frame fits of ``analyze``: poor fits found by their σ̂0 and fitted again from their neighbours."""

from __future__ import annotations

import cv2
import numpy as np

from gaitfit.body import lengths_from_height, load_model
from gaitfit.camera import read_cameras
from gaitfit.fit.contour_model import FittingModel
from gaitfit.fit.contour_settings import ContourFitSettings
from gaitfit.io.results import read_angles_csv
from gaitfit.pipeline.workers import (
    FitContext,
    FrameResult,
    fit_frames,
    poor_fits,
    refit_poor_frames,
    worker_pool,
)
from gaitfit.shape import cones_from_model, templates_from_model


def _results(sigma0: list[float], failed: dict[int, str] | None = None) -> dict[int, FrameResult]:
    out = {f: FrameResult(x=np.zeros(12), sd=np.zeros(12), sigma0=s) for f, s in enumerate(sigma0)}
    for f, why in (failed or {}).items():
        out[f] = FrameResult(failure=why)
    return out


def test_poor_fits_stand_out_by_their_sigma0():
    rng = np.random.default_rng(0)
    s0 = list(0.8 + 0.06 * rng.standard_normal(20))
    assert poor_fits(_results(s0)) == []
    s0[13] = 1.34  # the collapsed leg of the failing encoding: 1.34 against 0.63–0.93
    assert poor_fits(_results(s0)) == [13]
    # failed frames are no fits; fewer than five fits give no verdict
    assert poor_fits(_results(s0, {13: "not converged after 8 rounds of edge search"})) == []
    assert poor_fits(_results([0.8, 0.8, 0.8, 2.0])) == []
    # a trial whose fits all agree closely (tiny MAD): a few per cent more is not poor
    assert poor_fits(_results([0.8] * 10 + [0.84])) == []


def test_a_collapsed_leg_is_found_and_fitted_again_from_its_neighbour(walk36):
    """Frame 35 of the shared walk started with the swinging left leg on the standing right one.

    The fit stays in that local minimum (knee 49° too straight, σ̂0 ≈ 1.0 against 0.65–0.75 for
    frames 30–34 started near the truth) — what one H.264 encoding of this walk did from the
    automatic start. Fitted again from frame 34's fit, it finds the swinging leg.
    """
    model = load_model("legs_cones")
    names = model.dof_names
    cameras = tuple(read_cameras(walk36 / "cameras.toml").values())
    truth = read_angles_csv(walk36 / "ground_truth" / "angles.csv", load_model("legs"))["x"]
    frames = list(range(30, 36))
    packed, shapes = [], [(c.height, c.width) for c in cameras]
    for f in range(36):
        masks = [cv2.imread(str(walk36 / "ground_truth" / "masks" / c.name / f"{f:06d}.png"), 0) > 127
                 for c in cameras] if f in frames else [np.zeros(s, bool) for s in shapes]  # fmt: skip
        packed.append([np.packbits(m) for m in masks])
    lengths = lengths_from_height(model, 1.75)
    cones, templates = cones_from_model(model, lengths, 1.75), templates_from_model(model, 1.75)
    starts = np.full_like(truth, np.nan)
    starts[frames] = truth[frames]
    left = [names.index(n) for n in ("hip_flex_l", "knee_flex_l", "ankle_flex_l")]
    right = [names.index(n) for n in ("hip_flex_r", "knee_flex_r", "ankle_flex_r")]
    starts[35, left] = truth[35, right]  # the left leg on the right one
    context = FitContext(model, cameras, ContourFitSettings(floor_sd_m=0.003), shapes, packed, [None] * 36)
    knee = names.index("knee_flex_l")
    with worker_pool(1, context) as pool:
        fitting = FittingModel(model, cones, templates, lengths)
        results = fit_frames(pool, fitting, frames, starts)
        assert all(results[f].failure is None for f in frames)
        assert abs(np.degrees(results[35].x[knee] - truth[35, knee])) > 30.0  # converged, wrongly
        assert poor_fits(results) == [35]
        again, report = refit_poor_frames(pool, fitting, results)
    assert list(report) == ["35"] and report["35"]["why"] == "poor fit"
    assert report["35"]["started_from_frame"] == 34  # the only neighbour: the trial ends here
    assert report["35"]["sigma0_after"] < 0.8 * report["35"]["sigma0_before"]
    assert abs(np.degrees(again[35].x[knee] - truth[35, knee])) < 5.0
    assert all(again[f] is results[f] for f in frames[:-1])  # the good fits are kept as they were


def test_the_sd_warnings_name_what_is_left_out():
    from types import SimpleNamespace

    from gaitfit.pipeline.uncertainty import uncertainty_warnings as _uncertainty_warnings

    (two,) = _uncertainty_warnings(SimpleNamespace(sd_jackknife=None), 2)
    assert two.startswith("no camera jackknife: it needs three cameras, this trial has 2")
    assert "disagreement with the motion model" in two
    assert _uncertainty_warnings(SimpleNamespace(sd_jackknife=np.zeros((3, 12))), 4) == []
    assert "per-frame fit" in _uncertainty_warnings(None, 4)[0]


def test_spawned_workers_give_the_forked_workers_results(walk36, tmp_path):
    """The workers' start method changes nothing: the context is inherited (fork) or pickled (spawn)."""
    import pytest

    from gaitfit.errors import InputError
    from gaitfit.pipeline.analyze import AnalyzeOptions, run_analyze

    texts = {}
    for method in ("fork", "spawn"):
        out = tmp_path / method
        options = AnalyzeOptions(motion_model="none", jobs=2, start_method=method, overlay_frames=0)
        summary = run_analyze(walk36, out, options)
        assert summary["jobs"] == 2
        texts[method] = (out / "angles.csv").read_text()
    assert texts["spawn"] == texts["fork"]
    with pytest.raises(InputError, match="start method: expected fork, spawn or forkserver, got 'thread'"):
        AnalyzeOptions(start_method="thread")


def _real_streams(_: int) -> bool:
    import sys

    return sys.stdout is sys.__stdout__ and sys.stderr is sys.__stderr__


def test_forked_workers_write_to_the_real_streams_not_the_parents_proxies(monkeypatch):
    """A progress bar wraps stdout/stderr in the parent; its drawing thread does not come along."""
    import io
    import sys

    from gaitfit.pipeline.workers import FitContext, worker_pool

    monkeypatch.setattr(sys, "stdout", io.StringIO())
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    context = FitContext(load_model("legs_cones"), (), ContourFitSettings(), [], [], [])
    with worker_pool(2, context, "fork") as pool:
        assert pool is not None and all(pool.map(_real_streams, range(4)))
