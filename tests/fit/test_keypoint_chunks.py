"""The keypoint fit's per-frame chain in chunks: the one chain's numbers, in any number of processes."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest
from conftest import compact_rig

from gaitfit.body import landmark_positions, lengths_from_height, load_model
from gaitfit.fit import keypoint_trial
from gaitfit.fit.keypoint_trial import WARM_UP_FRAMES, fit_trial
from gaitfit.fit.keypoints import FIT_JOINTS, KeypointFitSettings, KeypointObservations
from gaitfit.pipeline.forked import run_in_processes
from gaitfit.synth import mean_gait

LEGS = load_model("legs")
CAMS = compact_rig()
TRUE_L = lengths_from_height(LEGS, 1.75)
F, CHUNK = 30, 8  # chunks 0–7, 8–15, 16–23, 24–29
SETTINGS = KeypointFitSettings(sigma_px=0.5, estimate_lengths=("thigh", "shank", "foot"))


def _observations(seed: int = 4) -> KeypointObservations:
    rng = np.random.default_rng(seed)
    X = mean_gait(F, 50.0).x
    w = landmark_positions(LEGS, X, TRUE_L, FIT_JOINTS)  # (F, J, 3)
    xy = np.stack([c.project(w) for c in CAMS], axis=1) + rng.normal(0, 0.5, (F, 4, len(FIT_JOINTS), 2))
    xy[11, 2, 3] = np.nan  # a keypoint missing, a frame without keypoints: the chunks keep both
    xy[20] = np.nan
    conf = rng.uniform(0.5, 1.0, xy.shape[:3])
    return KeypointObservations(tuple(c.name for c in CAMS), FIT_JOINTS, np.arange(F) + 100, xy, conf)


OBS = _observations()
L0 = lengths_from_height(LEGS, 1.70)


def _in_processes(jobs: int):
    return lambda chunks, tick: run_in_processes(chunks, tick, jobs, "the test's chunks")


@pytest.fixture(scope="module")
def one_chain():
    return fit_trial(LEGS, CAMS, OBS, L0, SETTINGS)


def test_the_chunks_give_the_one_chains_fit(one_chain):
    """Every chunk's warm-up agrees with the chain before it: the same fits to far below a µm."""
    ticks: list[int] = []
    r = fit_trial(LEGS, CAMS, OBS, L0, SETTINGS, progress=ticks.append, chunk_frames=CHUNK)
    assert r.failed == one_chain.failed == {120: "hips not seen by two cameras"}
    assert r.swapped == one_chain.swapped
    np.testing.assert_array_equal(r.observations.xy, one_chain.observations.xy)
    assert np.array_equal(np.isnan(r.x), np.isnan(one_chain.x))
    w, w1 = (landmark_positions(LEGS, q.x, q.lengths, FIT_JOINTS) for q in (r, one_chain))
    assert np.nanmax(np.abs(w - w1)) < 1e-7
    np.testing.assert_allclose(r.lengths, one_chain.lengths, atol=1e-9)
    np.testing.assert_allclose(r.sd, one_chain.sd, rtol=1e-5)
    assert len(r.frame_results) == F and ticks == list(range(F))  # each frame counted once


@pytest.mark.parametrize("jobs", [2, 3])
def test_the_numbers_do_not_depend_on_the_number_of_processes(jobs):
    settings = replace(SETTINGS, estimate_lengths=())
    here = fit_trial(LEGS, CAMS, OBS, L0, settings, chunk_frames=CHUNK)
    forked = fit_trial(LEGS, CAMS, OBS, L0, settings, chunk_frames=CHUNK, run_chunks=_in_processes(jobs))
    np.testing.assert_array_equal(forked.x, here.x)
    np.testing.assert_array_equal(forked.sd, here.sd)
    assert forked.failed == here.failed
    assert [None if a is None else a.iterations for a in forked.frame_results] == [
        None if a is None else a.iterations for a in here.frame_results
    ]


def test_on_frame_sees_every_frame_once_in_order():
    seen: list[int] = []
    r = fit_trial(LEGS, CAMS, OBS, L0, SETTINGS, on_frame=lambda f, x, L: seen.append(f), chunk_frames=CHUNK)
    assert seen == list(range(F)) and r.trial_result is not None


@pytest.mark.parametrize("spoil", ["state", "keypoints"])
def test_a_chunk_whose_warm_up_disagrees_is_fitted_again_as_the_one_chain_fits_it(spoil, caplog):
    """The second chunk's warm-up ends elsewhere (1 cm off, or another person's keypoints)."""
    settings = replace(SETTINGS, estimate_lengths=())
    one = fit_trial(LEGS, CAMS, OBS, L0, settings)

    def spoiled(chunks, tick):
        parts = [chunk(tick) for chunk in chunks]
        last = CHUNK - 1 - parts[1].first  # the warm-up's last frame, in the second chunk
        if spoil == "state":
            parts[1].x[last, 0] += 0.01
        else:
            parts[1].xy[last, 1, 0] += 3.0
        return parts

    with caplog.at_level(logging.INFO, logger=keypoint_trial.__name__):
        r = fit_trial(LEGS, CAMS, OBS, L0, settings, chunk_frames=CHUNK, run_chunks=spoiled)
    again = [rec.getMessage() for rec in caplog.records if "fitted again" in rec.getMessage()]
    assert again == [
        "frames 108–115 fitted again after the fit of frame 107: their chunk's warm-up did not end as the "
        "frames before them"
    ]
    # the first two chunks are then exactly the one chain's; the later ones agree as before
    np.testing.assert_array_equal(r.x[: 2 * CHUNK], one.x[: 2 * CHUNK])
    assert np.nanmax(np.abs(r.x - one.x)) < 1e-6


def test_a_chunk_after_a_failed_frame_is_fitted_again_as_the_one_chain_fits_it(caplog):
    """The frame before the chunk failed: nothing to compare its warm-up with."""
    xy = OBS.xy.copy()
    xy[2 * CHUNK - 1] = np.nan
    obs = replace(OBS, xy=xy)
    settings = replace(SETTINGS, estimate_lengths=())
    one = fit_trial(LEGS, CAMS, obs, L0, settings)
    with caplog.at_level(logging.INFO, logger=keypoint_trial.__name__):
        r = fit_trial(LEGS, CAMS, obs, L0, settings, chunk_frames=CHUNK)
    again = [rec.getMessage() for rec in caplog.records if "fitted again" in rec.getMessage()]
    assert len(again) == 1 and again[0].startswith("frames 116–123 fitted again after the fit of frame 114:")
    np.testing.assert_allclose(r.x, one.x, atol=1e-12)
    assert r.failed == one.failed and 2 * CHUNK - 1 + 100 in r.failed


def test_a_trial_no_longer_than_a_chunk_is_the_one_chain():
    settings = replace(SETTINGS, estimate_lengths=())
    short = replace(OBS, frames=OBS.frames[:CHUNK], xy=OBS.xy[:CHUNK], confidence=OBS.confidence[:CHUNK])
    a = fit_trial(LEGS, CAMS, short, L0, settings)
    b = fit_trial(LEGS, CAMS, short, L0, settings, chunk_frames=CHUNK, run_chunks=_in_processes(2))
    np.testing.assert_array_equal(a.x, b.x)


def test_a_chunk_must_be_longer_than_its_warm_up():
    with pytest.raises(ValueError, match="chunk_frames"):
        fit_trial(LEGS, CAMS, OBS, L0, SETTINGS, chunk_frames=WARM_UP_FRAMES)
