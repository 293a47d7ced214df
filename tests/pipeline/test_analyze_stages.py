"""The stages of ``analyze`` on their own: keypoint start in memory, measurement, fit.json's inputs."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import copy_trial

from gaitfit.body import load_model
from gaitfit.io.results import read_angles_csv
from gaitfit.pipeline.analyze_inputs import read_inputs
from gaitfit.pipeline.fit_keypoints import FitKeypointsOptions, fit_keypoints, run_fit_keypoints
from gaitfit.pipeline.fit_record import AnalysisRecord, input_checksums
from gaitfit.pipeline.measurement import measurement
from gaitfit.pipeline.options import AnalyzeOptions
from gaitfit.pipeline.workers import FrameResult


def test_the_keypoint_fit_in_memory_is_what_fit_keypoints_writes(walk36, tmp_path):
    options = FitKeypointsOptions(fps=25.0, height_m=1.75)
    run = fit_keypoints(walk36 / "keypoints", walk36 / "cameras.toml", options)
    written = run_fit_keypoints(walk36 / "keypoints", walk36 / "cameras.toml", tmp_path / "r", options)
    legs = load_model("legs")
    on_disk = read_angles_csv(tmp_path / "r" / "angles.csv", legs)
    ok = np.all(np.isfinite(run.result.x), axis=1)
    assert ok.sum() >= 30
    # the file rounds (angles to 1e-4 deg, positions to 1e-6 m): memory is the unrounded same
    scale = np.where([d.kind == "rotation" for d in legs.dofs], math.degrees(1.0), 1.0)
    assert np.max(np.abs((on_disk["x"][ok] - run.result.x[ok]) * scale)) < 1e-3
    assert np.array_equal(np.isfinite(on_disk["x"]), np.isfinite(run.result.x))
    strip = lambda s: {k: v for k, v in s.items() if k != "timings_s"}  # noqa: E731
    assert json.dumps(strip(written), default=str) == json.dumps(strip(run.summary), default=str)
    lengths, sd, source = run.lengths_start()
    assert lengths.tolist() == [run.summary["segment_lengths_m"][n]["value"] for n in legs.length_names]
    assert np.all(sd[[legs.length_index(n) for n in ("thigh", "shank")]] > 0)
    assert set(source.values()) == {"keypoint fit"}


def test_the_cameras_segmented_at_once_give_the_same_masks(walk36):
    from gaitfit.pipeline.frame_observations import frame_observations
    from gaitfit.pipeline.start_values import pending_start

    options = AnalyzeOptions(keypoints_dir=str(walk36 / "keypoints"))
    inputs = read_inputs(walk36, options)
    overlay_at = {0, 7}
    start = pending_start(inputs, options, overlay_at, None)
    calls: list[tuple[int, int]] = []
    one = frame_observations(inputs, start, overlay_at, None, threads=1)
    three = frame_observations(inputs, start, overlay_at, None, lambda d, t: calls.append((d, t)), threads=3)
    F, K = inputs.n_frames, len(inputs.cameras)
    assert len(one.packed) == len(three.packed) == F and all(len(row) == K for row in three.packed)
    for a, b in zip(one.packed, three.packed, strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert sorted(three.overlay_images) == sorted(overlay_at)
    for f in overlay_at:
        assert list(three.overlay_images[f]) == list(inputs.streams.cameras)
        for c in inputs.streams.cameras:
            np.testing.assert_array_equal(one.overlay_images[f][c], three.overlay_images[f][c])
    # the first half of the progress: every frame once all cameras have it, in order
    assert calls == [(f, 2 * F) for f in range(1, F + 1)]
    assert all(np.unpackbits(m).any() for m in three.packed[F // 2])  # the subject is segmented


def test_the_keypoint_start_in_a_child_gives_the_same_boxes_start_and_masks(walk36):
    """Forked while this process segments, or computed first: the same boxes, states and masks."""
    from gaitfit.pipeline.frame_observations import frame_observations, tracking_boxes
    from gaitfit.pipeline.start_process import StartProcess
    from gaitfit.pipeline.start_values import pending_start

    options = AnalyzeOptions(keypoints_dir=str(walk36 / "keypoints"))
    inputs = read_inputs(walk36, options)
    here = pending_start(inputs, options, set(), None, fork=False)
    child = pending_start(inputs, options, set(), None, fork=True)
    assert isinstance(child, StartProcess)
    try:
        F = inputs.n_frames
        # the boxes come as the child tracks the subject; frames it could not fit have none
        assert [child.boxes(f) for f in range(F)] == [here.boxes(f) for f in range(F)]
        a, b = here.result(), child.result()
        obs_child = frame_observations(inputs, child, set(), None, threads=2)
    finally:
        child.close()
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    assert a.lengths_source == b.lengths_source
    obs_here = frame_observations(inputs, here, set(), None, threads=2)
    for p, q in zip(obs_here.packed, obs_child.packed, strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(p, q, strict=True))
    # the boxes are those of the per-frame fits' states, before the joint adjustment moved them
    from gaitfit.body import lengths_from_height

    kp_options = FitKeypointsOptions(fps=25.0, height_m=a.height_m)
    run = fit_keypoints(walk36 / "keypoints", walk36 / "cameras.toml", kp_options)
    at = tracking_boxes(inputs.cameras, a.height_m)
    L0 = lengths_from_height(load_model("legs"), a.height_m)
    results = run.result.frame_results
    fitted = [f for f, r in enumerate(results) if r is not None and f not in run.result.failed]
    assert len(fitted) >= F - 2
    assert all(here.boxes(f) == at(np.asarray(results[f].x), L0) for f in fitted)
    assert not np.array_equal(run.result.x[fitted], np.array([run.result.frame_results[f].x for f in fitted]))


def _frame(x: float, s0: float, rms: float) -> FrameResult:
    x, sd, rms_px, found = np.full(12, x), np.full(12, 0.01), np.array([rms, 2 * rms]), np.array([40, 50])
    return FrameResult(x, sd, s0, 100, 3, rms_px, found, serial=(0.0, 1.0, 10))


def test_the_per_frame_measurement_keeps_what_was_fitted_and_says_why_not():
    model = load_model("legs_cones")
    results = {
        0: _frame(0.1, 0.9, 1.0),
        1: FrameResult(failure="rank defect (knee_flex_l)"),
        2: _frame(0.2, 1.1, 2.0),
    }
    lengths = (np.ones(len(model.length_names)), np.zeros(len(model.length_names)), {})
    m = measurement(model, results, (3, 2), lengths)
    assert np.all(m.x[0] == 0.1) and np.all(np.isnan(m.x[1])) and np.all(m.x[2] == 0.2)
    assert m.failed == m.per_frame_failed == {1: "rank defect (knee_flex_l)"}
    assert m.rank_defect == 1 and m.redundancy == 200 and m.iterations == 3
    assert m.sigma0 == [0.9, 1.1] and m.phase is None
    assert m.rms[2].tolist() == [2.0, 4.0] and m.n_obs.sum() == 180 and np.all(np.isnan(m.rms[1]))
    # the σ̂ grow with the contour model's error (not below the rows' σ̂), and are recorded
    assert np.all(m.sd[[0, 2]] >= 0.01) and "model_error_sd" in m.uncertainty


def test_fit_json_inputs_change_with_the_inputs_not_with_how_it_ran(walk36, tmp_path):
    trial = copy_trial(walk36, tmp_path / "t")
    options = AnalyzeOptions()
    model = load_model("legs_cones")
    first = input_checksums(read_inputs(trial, options), options, model.source)
    assert first["start"] == "keypoints" and len(first["keypoints_sha256"]) == 64
    faster = replace(options, jobs=1, force=True, start_method="spawn")
    assert input_checksums(read_inputs(trial, faster), faster, model.source) == first
    other = replace(options, floor_sd_m=0.01)
    assert (
        input_checksums(read_inputs(trial, other), other, model.source)["options_sha256"]
        != first["options_sha256"]
    )
    # the same files elsewhere: the same checksums
    moved = input_checksums(read_inputs(copy_trial(trial, tmp_path / "u"), options), options, model.source)
    sums = [k for k in first if k.endswith("_sha256")]
    assert len(sums) == 6 and all(moved[k] == first[k] for k in sums)
    with open(trial / "trial.toml", "a") as f:
        f.write("# checked by hand\n")
    changed = input_checksums(read_inputs(trial, options), options, model.source)
    assert {k for k in first if first[k] != changed[k]} == {"trial_sha256"}


def test_the_fit_record_is_fit_json_in_its_order():
    names = [f for f in AnalysisRecord.__dataclass_fields__]
    record = AnalysisRecord(**{n: n for n in names}).as_json()
    assert list(record)[:2] == ["software", "software_version"] and list(record)[2:] == names
    assert names[0] == "method" and names[-2:] == ["trial", "inputs"]


def test_the_analysis_runs_blas_on_one_thread(walk36, tmp_path, monkeypatch):
    """BLAS's threads only spin against the camera threads and workers: one thread throughout."""
    from threadpoolctl import threadpool_info

    from gaitfit.pipeline import analyze

    seen: list[list[int]] = []

    class Stop(Exception):
        pass

    def record(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        seen.append([p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"])
        raise Stop

    monkeypatch.setattr(analyze, "read_inputs", record)
    with pytest.raises(Stop):
        analyze.run_analyze(walk36, tmp_path / "r", AnalyzeOptions(keypoints_dir=str(walk36 / "keypoints")))
    assert seen and seen[0] and all(n == 1 for n in seen[0])


def test_the_analysis_freezes_the_collector_while_it_runs(walk36, tmp_path, monkeypatch):
    """While it runs, what was alive before is frozen (gc.freeze); after it, even on an error, nothing is."""
    import gc

    from gaitfit.pipeline import analyze

    frozen: list[int] = []

    class Stop(Exception):
        pass

    def record(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        frozen.append(gc.get_freeze_count())
        raise Stop

    monkeypatch.setattr(analyze, "read_inputs", record)
    assert gc.get_freeze_count() == 0
    with pytest.raises(Stop):
        analyze.run_analyze(walk36, tmp_path / "r", AnalyzeOptions(keypoints_dir=str(walk36 / "keypoints")))
    assert frozen and frozen[0] > 1000
    assert gc.get_freeze_count() == 0


def test_a_frozen_collector_within_another_leaves_it_to_the_outer_one():
    import gc

    from gaitfit.pipeline.forked import frozen_collector

    with frozen_collector():
        outer = gc.get_freeze_count()
        with frozen_collector():
            pass
        assert outer > 0 and gc.get_freeze_count() == outer  # the inner block did not unfreeze
    assert gc.get_freeze_count() == 0
