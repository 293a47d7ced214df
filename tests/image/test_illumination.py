"""The background model follows slow illumination changes (IlluminationTracker)."""

from __future__ import annotations

import gc

import cv2
import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.image import BackgroundModel, ColourSegmenter, IlluminationTracker, iou

H, W = 240, 320


def _scene(seed: int = 0) -> np.ndarray:
    """A textured, coloured empty scene (a floor and a wall of smooth colour patches)."""
    rng = np.random.default_rng(seed)
    small = rng.uniform(60, 170, (6, 8, 3)).astype(np.float32)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)


def _frame(empty: np.ndarray, k: int, gain: np.ndarray, rng: np.random.Generator) -> tuple:
    """The scene at illumination ``gain`` with a walking subject and its shadow; image and true mask."""
    img = empty * gain
    x0 = 40 + 3 * k
    truth = np.zeros((H, W), bool)
    truth[60:200, x0 : x0 + 30] = True
    img[200:215, x0 - 10 : x0 + 45] *= 0.7  # its shadow on the floor
    img[truth] = np.array([30.0, 160.0, 200.0], np.float32) * gain[truth]  # lit as the scene
    img += rng.normal(0.0, 1.5, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), truth


def _ramp(k: int, n: int, top: float) -> np.ndarray:
    """Brighter over the trial, more on the left than on the right (a window)."""
    left = 1.0 + (top - 1.0) * k / (n - 1)
    right = 1.0 + 0.5 * (top - 1.0) * k / (n - 1)
    g = np.linspace(left, right, W, dtype=np.float32)
    return np.broadcast_to(g[None, :, None], (H, W, 3))


def _run(n: int, top: float, track: bool) -> tuple[list[float], IlluminationTracker]:
    rng = np.random.default_rng(1)
    empty = _scene()
    bg = BackgroundModel.from_images(np.clip(empty, 0, 255).astype(np.uint8))
    tracker = IlluminationTracker(bg)
    seg = ColourSegmenter()
    out = []
    for k in range(n):
        img, truth = _frame(empty, k, _ramp(k, n, top), rng)
        mask = seg.segment(img, tracker.model if track else bg).mask_
        if track:
            tracker.update(img, mask)
        out.append(iou(mask, truth))
    return out, tracker


def test_constant_light_keeps_the_empty_scene_model():
    ious, tracker = _run(40, 1.0, track=True)
    assert tracker.model is tracker.empty and tracker.updates_ == 0
    static, _ = _run(40, 1.0, track=False)
    assert ious == static  # segmented exactly as without the tracker
    assert min(ious) > 0.9


def test_a_slow_brightening_is_followed():
    # 60 frames, the left of the scene 40 % brighter at the end: beyond the highlight limit (1.25)
    static, _ = _run(60, 1.4, track=False)
    tracked, tracker = _run(60, 1.4, track=True)
    assert min(static[-10:]) < 0.5  # the floor turned foreground without the tracker
    assert min(tracked) > 0.9, tracked
    assert tracker.updates_ >= 5
    # the gain field it found: brighter on the left than on the right, as the light
    g = tracker.gain_[..., 0]
    assert g[:, 0].mean() > g[:, -1].mean() + 0.1


def test_a_darkening_is_followed():
    tracked, tracker = _run(60, 0.55, track=True)
    assert min(tracked) > 0.9, tracked
    assert tracker.gain_.min() < 0.7


def test_a_subject_standing_still_is_not_absorbed():
    empty = _scene()
    bg = BackgroundModel.from_images(np.clip(empty, 0, 255).astype(np.uint8))
    tracker = IlluminationTracker(bg, every=1)
    seg = ColourSegmenter()
    rng = np.random.default_rng(2)
    ones = np.ones((H, W, 3), np.float32)
    for _ in range(50):
        img, truth = _frame(empty, 10, ones, rng)  # the same place in every frame
        mask = seg.segment(img, tracker.model).mask_
        tracker.update(img, mask)
    assert tracker.model is tracker.empty
    assert iou(mask, truth) > 0.9


def test_the_segmenter_keeps_no_weights_of_models_gone():
    empty = _scene()
    bg = BackgroundModel.from_images(np.clip(empty, 0, 255).astype(np.uint8))
    seg = ColourSegmenter()
    img = np.clip(empty, 0, 255).astype(np.uint8)
    for k in range(30):
        model = BackgroundModel(bg.mean * (1.0 + 0.01 * k), bg.spread, 1)
        seg.segment(img, model)
    del model
    gc.collect()
    assert len(seg._cache) == 0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"every": 0}, "every: must be >= 1"), ({"grid": (0, 3)}, "grid:"), ({"smoothing": 0.0}, "smoothing:")],
)
def test_bad_settings_are_refused(kwargs, message):
    bg = BackgroundModel.from_images(np.zeros((H, W, 3), np.uint8))
    with pytest.raises(InputError, match=message):
        IlluminationTracker(bg, **kwargs)


def test_an_image_of_another_size_is_refused():
    tracker = IlluminationTracker(BackgroundModel.from_images(np.zeros((H, W, 3), np.uint8)))
    with pytest.raises(InputError, match="image: size 10x10 differs from the background's 320x240"):
        tracker.update(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10), bool))


def test_an_offset_the_trial_starts_with_is_left_as_it_is():
    # empty-scene images brighter than the whole trial (no vignetting in them, say): no change
    # during the recording, so nothing to follow
    rng = np.random.default_rng(3)
    empty = _scene()
    bg = BackgroundModel.from_images(np.clip(empty, 0, 255).astype(np.uint8))
    tracker = IlluminationTracker(bg)
    seg = ColourSegmenter()
    yy, xx = np.mgrid[0:H, 0:W]
    vignette = (1.0 - 0.12 * (((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)))
    gain = np.repeat(vignette[..., None], 3, axis=2).astype(np.float32)
    for k in range(40):
        img, _ = _frame(empty, k, gain, rng)
        tracker.update(img, seg.segment(img, tracker.model).mask_)
    assert tracker.updates_ == 0 and tracker.model is tracker.empty
