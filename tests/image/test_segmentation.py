import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from gaitfit.errors import InputError
from gaitfit.image.background import BackgroundModel
from gaitfit.image.colour_segmenter import ColourSegmenter
from gaitfit.image.segmentation import Segmenter, ThresholdSegmenter, iou
from gaitfit.io.video import read_frames

GAITFIT = Path(sys.executable).parent / "gaitfit"


@pytest.fixture(scope="module")
def synth_trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("segsynth") / "trial"
    subprocess.run(
        [str(GAITFIT), "synth", str(out), "--frames", "12", "--seed", "1"], check=True, capture_output=True
    )
    cams = sorted(p.stem for p in (out / "video").glob("*.mp4"))
    data = {}
    for cam in cams:
        frames = list(read_frames(out / "video" / f"{cam}.mp4"))
        bg = cv2.cvtColor(cv2.imread(str(out / "background" / f"{cam}.png")), cv2.COLOR_BGR2RGB)
        masks = [
            cv2.imread(str(out / "ground_truth" / "masks" / cam / f"{k:06d}.png"), 0) > 0
            for k in range(len(frames))
        ]
        data[cam] = (frames, bg, masks)
    return data


def _scene(rng, shadow=True):
    """A textured background, a subject rectangle and a shadow beside it."""
    bg = np.clip(rng.normal(140, 25, (120, 160, 3)), 0, 255).astype(np.uint8)
    bg = cv2.GaussianBlur(bg, (7, 7), 2)
    img = bg.astype(np.float32)
    truth = np.zeros((120, 160), bool)
    truth[20:100, 60:90] = True
    img[truth] = (40, 90, 200)
    if shadow:
        img[85:100, 90:140] *= 0.6
    img += rng.normal(0, 2, img.shape)
    return bg, np.clip(img, 0, 255).astype(np.uint8), truth


def test_colour_segmenter_finds_subject_and_rejects_shadow():
    rng = np.random.default_rng(0)
    bg, img, truth = _scene(rng)
    seg = ColourSegmenter().segment(img, BackgroundModel.from_images(bg))
    assert seg is not None and isinstance(seg, Segmenter)
    assert seg.mask_.shape == truth.shape and seg.mask_.dtype == bool
    assert seg.score_.dtype == np.float32
    assert iou(seg.mask_, truth) > 0.97
    assert not seg.mask_[85:100, 95:140].any()  # the shadow is not subject


def test_largest_or_nearest_component_and_roi():
    rng = np.random.default_rng(1)
    bg, img, truth = _scene(rng, shadow=False)
    img[5:15, 5:15] = 250  # a small second object
    bm = BackgroundModel.from_images(bg)
    seg = ColourSegmenter().segment(img, bm)
    assert not seg.mask_[5:15, 5:15].any() and seg.n_components_ >= 2
    near = ColourSegmenter(keep="nearest").segment(img, bm, expected_xy=(10, 10))
    assert near.mask_[6:14, 6:14].all() and not near.mask_[truth].any()
    both = ColourSegmenter(min_component_fraction=0.01).segment(img, bm)
    assert both.mask_[6:14, 6:14].all() and both.mask_[truth].mean() > 0.95
    roi = ColourSegmenter().segment(img, bm, roi=(0, 0, 75, 120))
    assert not roi.mask_[:, 75:].any() and roi.roi_ == (0, 0, 75, 120)


def test_one_segmenter_for_several_cameras_and_rois():
    """The weights cached per background model give what a fresh segmenter gives, in any order."""
    scenes = [_scene(np.random.default_rng(k)) for k in (2, 3)]
    models = [BackgroundModel.from_images(bg) for bg, _, _ in scenes]
    shared = ColourSegmenter(edge_spread_px=0.5)
    for k, roi in [(0, None), (1, (40, 10, 120, 110)), (0, (50, 15, 100, 105)), (1, None)]:
        got = shared.segment(scenes[k][1], models[k], roi=roi)
        fresh = ColourSegmenter(edge_spread_px=0.5).segment(scenes[k][1], models[k], roi=roi)
        np.testing.assert_array_equal(got.mask_, fresh.mask_)
        np.testing.assert_array_equal(got.score_, fresh.score_)
        assert iou(got.mask_, scenes[k][2]) > 0.95


def test_small_holes_filled_large_kept():
    rng = np.random.default_rng(2)
    bg, img, truth = _scene(rng, shadow=False)
    img[50:53, 70:73] = bg[50:53, 70:73]  # a small hole of background colour
    seg = ColourSegmenter().segment(img, BackgroundModel.from_images(bg))
    assert seg.mask_[50:53, 70:73].all()
    seg = ColourSegmenter(fill_holes_max_fraction=0.0, close_px=0).segment(
        img, BackgroundModel.from_images(bg)
    )
    assert not seg.mask_[51, 71]


def test_background_model_robust_statistics():
    rng = np.random.default_rng(3)
    base = rng.uniform(20, 230, (30, 40, 3)).astype(np.float32)
    imgs = [np.clip(base + rng.normal(0, 3, base.shape), 0, 255).astype(np.uint8) for _ in range(20)]
    imgs[3][:10] = 255  # an outlier image part
    bm = BackgroundModel.from_images(imgs)
    assert bm.shape == (30, 40) and bm.n_images == 20
    assert np.abs(bm.mean - base).mean() < 1.5
    assert 2.0 < np.median(bm.spread) < 4.0
    with pytest.raises(ValueError):
        bm.mean[0, 0, 0] = 1.0  # read-only
    one = BackgroundModel.from_images(imgs[0])
    assert one.n_images == 1 and not one.spread.any()


def test_background_from_moving_subject_frames():
    rng = np.random.default_rng(4)
    bg = np.clip(rng.normal(120, 30, (60, 200, 3)), 0, 255).astype(np.uint8)
    frames, truths = [], []
    for k in range(15):
        f = bg.copy()
        t = np.zeros(bg.shape[:2], bool)
        t[10:50, 10 + 12 * k : 25 + 12 * k] = True
        f[t] = (30, 200, 60)
        frames.append(f)
        truths.append(t)
    bm = BackgroundModel.from_frames(iter(frames), n_samples=15, n_frames=15)
    assert np.abs(bm.mean - bg).max() < 1e-3
    assert BackgroundModel.from_frames(frames, n_samples=8).n_images == 8
    seg = ColourSegmenter()
    assert min(iou(seg.segment(f, bm).mask_, t) for f, t in zip(frames, truths, strict=True)) > 0.97


def test_threshold_segmenter_dark_background():
    img = np.full((80, 100), 8, np.uint8)
    img[10:70, 40:60] = 180
    img[0:5, 0:100] = 200  # a bright lamp outside the ROI
    seg = ThresholdSegmenter(threshold_dn=40, roi=(20, 8, 90, 80)).segment(img)
    truth = np.zeros_like(img, bool)
    truth[10:70, 40:60] = True
    assert iou(seg.mask_, truth) > 0.97 and not seg.mask_[:8].any()
    assert (seg.score_[truth] > 1).all()


def test_iou():
    a = np.zeros((4, 4), bool)
    b = a.copy()
    assert iou(a, b) == 1.0
    a[:2] = True
    b[1:3] = True
    assert iou(a, b) == pytest.approx(1 / 3)


def test_bad_input_names_argument():
    bm = BackgroundModel.from_images(np.zeros((20, 30, 3), np.uint8))
    with pytest.raises(InputError, match="background"):
        ColourSegmenter().segment(np.zeros((21, 30, 3), np.uint8), bm)
    with pytest.raises(InputError, match="background"):
        ColourSegmenter().segment(np.zeros((20, 30, 3), np.uint8))
    with pytest.raises(InputError, match="image"):
        ColourSegmenter().segment(np.zeros((20, 30, 4), np.uint8), bm)
    with pytest.raises(InputError, match="roi"):
        ColourSegmenter().segment(np.zeros((20, 30, 3), np.uint8), bm, roi=(40, 0, 50, 10))
    with pytest.raises(InputError, match=r"images\[1\]"):
        BackgroundModel.from_images([np.zeros((20, 30, 3)), np.zeros((20, 31, 3))])
    with pytest.raises(InputError, match="frames"):
        BackgroundModel.from_frames([])
    with pytest.raises(InputError, match="keep"):
        ColourSegmenter(keep="biggest")
    with pytest.raises(InputError, match="truth"):
        iou(np.zeros((3, 3)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="chroma_threshold"):
        ColourSegmenter(chroma_threshold=0)
    with pytest.raises(ValueError, match="refine_alpha_min"):
        ColourSegmenter(refine_alpha_min=2.0)


def test_synthetic_trial_iou_and_shadows(synth_trial):
    ious, fp = [], []
    seg = ColourSegmenter()
    for frames, bg, masks in synth_trial.values():
        bm = BackgroundModel.from_images(bg)
        for f, gt in zip(frames, masks, strict=True):
            seg.segment(f, bm)
            ious.append(iou(seg.mask_, gt))
            shadow = ~gt & (f.astype(np.float32).sum(2) < 0.85 * bg.astype(np.float32).sum(2))
            fp.append(np.count_nonzero(seg.mask_ & shadow) / max(np.count_nonzero(shadow), 1))
    print(f"synthetic median IoU {np.median(ious):.4f}, shadow FP rate {np.mean(fp):.4f}")
    # measured 0.955 (shadow FP 0.011) with the default settings (0.926 before the outline refinement
    # became the default); the acceptance target of issue 4 is 0.95
    assert np.median(ious) > 0.95
    assert np.mean(fp) < 0.03


def test_uu_real_video_one_main_component(shared_data):
    uu = shared_data / "multicam" / "uu_4cam"
    if not uu.is_dir():
        pytest.skip("uu_4cam not in shared data")
    for cam in ("cam1", "cam2", "cam3", "cam4"):
        bgs = [f for _, f in zip(range(10), read_frames(uu / cam / "background.avi"), strict=False)]
        frame = next(f for i, f in enumerate(read_frames(uu / cam / "video.avi")) if i == 100)
        seg = ColourSegmenter().segment(frame, BackgroundModel.from_images(bgs))
        n, _, stats, _ = cv2.connectedComponentsWithStats(seg.mask_.view(np.uint8))
        assert n == 2, cam  # exactly one silhouette
        assert 0.01 < seg.mask_.mean() < 0.15, cam


def _shoe_scene(floor_rgb):
    """A dark shoe on a floor with its soft shadow beside it, blurred as a lens and codec do."""
    H, W = 80, 120
    floor = np.zeros((H, W, 3), np.float32) + np.array(floor_rgb, np.float32)
    img = floor.copy()
    shadow = np.zeros((H, W), np.float32)
    shadow[40:60, 30:95] = 1.0
    shadow = cv2.GaussianBlur(shadow, (9, 9), 3.0)
    img *= (1.0 - 0.45 * shadow)[..., None]
    truth = np.zeros((H, W), bool)
    truth[35:55, 35:80] = True
    img[truth] = (60.0, 55.0, 62.0)  # a dark grey shoe
    img = cv2.GaussianBlur(img, (3, 3), 0.8)
    return np.clip(img, 0, 255).astype(np.uint8), BackgroundModel.from_images(floor.astype(np.uint8)), truth


def test_on_a_coloured_floor_the_shadow_beside_a_shoe_goes_to_the_background():
    img, bg, truth = _shoe_scene((40, 170, 140))  # the UU rig's green mat
    grey_rule = ColourSegmenter(refine_alpha_min_chromatic=1.0).segment(img, bg).mask_
    coloured = ColourSegmenter().segment(img, bg).mask_
    extra = lambda m: int(np.count_nonzero(m & ~truth))  # noqa: E731
    assert extra(coloured) < extra(grey_rule)
    assert iou(coloured, truth) >= iou(grey_rule, truth)


def test_on_a_grey_floor_the_chromatic_limit_changes_nothing():
    img, bg, _ = _shoe_scene((120, 118, 112))  # saturation 0.07, as the synthetic floor's 0.15
    a = ColourSegmenter(refine_alpha_min_chromatic=1.0).segment(img, bg).mask_
    b = ColourSegmenter().segment(img, bg).mask_
    np.testing.assert_array_equal(a, b)
