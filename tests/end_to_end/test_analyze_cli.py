"""``gaitfit analyze`` on a small synthetic trial: silhouettes → contour fit → results folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaitfit.body import load_model
from gaitfit.io.results import read_angles_csv

REPO = Path(__file__).resolve().parents[2]


def gaitfit(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True, timeout=900
    )


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("an") / "walk"
    proc = gaitfit(
        "synth", str(out), "--frames", "5", "--fps", "25", "--width", "320", "--height", "240", "--seed", "5"
    )
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="module")
def trial_640(tmp_path_factory):
    """The same walk at the default 640×480. At 320×240 the contours' lead over the keypoints is
    within what the machine's floating point moves (on an AMD EPYC they lost by 0.005°: 3.458 against
    3.452°); here they lead by 1.8° (2.07 against 3.88°)."""
    out = tmp_path_factory.mktemp("an640") / "walk"
    proc = gaitfit("synth", str(out), "--frames", "5", "--fps", "25", "--seed", "5")
    assert proc.returncode == 0, proc.stderr
    return out


def test_analyze_writes_results_and_beats_the_keypoint_start(trial_640, tmp_path):
    trial = trial_640
    out = tmp_path / "res"
    proc = gaitfit("analyze", str(trial), "--out", str(out), "--motion-model", "none")
    assert proc.returncode == 0, proc.stderr
    assert f"results: {out.resolve()}" in proc.stdout
    legs = load_model("legs")
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    got = read_angles_csv(out / "angles.csv", legs)
    assert np.all(np.isfinite(got["x"])) and np.all(np.isfinite(got["sd"][:, 4:]))
    fit = json.loads((out / "fit.json").read_text())
    assert fit["frames"]["fitted"] == 5 and fit["observations"] == "contours"
    # the per-frame fits' camera jackknife: in every frame's σ̂, so no warning that it is missing
    jk = fit["uncertainty"]["camera_jackknife"]
    assert fit["uncertainty"]["camera_jackknife_frames"] == 5 and jk["knee_flex_l"]["jackknife_sd_deg"] > 0
    assert not any("jackknife" in w for w in fit["warnings"])
    assert all(v is not None and v < 3.0 for v in fit["residual_rms_px"].values())
    assert len(list((out / "overlays").glob("*.png"))) == 3 * 4
    kp = tmp_path / "kp"
    assert gaitfit("analyze", str(trial), "--out", str(kp), "--observations", "keypoints").returncode == 0
    kp_x = read_angles_csv(kp / "angles.csv", legs)["x"]
    rmse = lambda x: np.sqrt(np.mean(np.degrees(x[:, 4:] - truth[:, 4:]) ** 2))  # noqa: E731
    assert rmse(got["x"]) < rmse(kp_x)
    checker = REPO.parent / "shared" / "tools" / "check_folder.py"
    if checker.exists():
        check = subprocess.run(
            [sys.executable, str(checker), "results", str(out)], capture_output=True, text=True
        )
        assert check.returncode == 0, check.stdout


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("--motion-model", "kalman"), "--motion-model"),
        (("--observations", "edges"), "--observations"),
        (("--timing", "daily"), "--timing"),
        (("--harmonics", "0"), "--harmonics"),
        (("--phase-smoothness", "0"), "--phase-smoothness"),
        (("--cyclic", "knee_flex_l,knee_bend"), "--cyclic"),
    ],
)
def test_bad_options(trial, tmp_path, args, fragment):
    proc = gaitfit("analyze", str(trial), "--out", str(tmp_path / "r"), *args)
    assert proc.returncode == 2 and fragment in proc.stderr and "Traceback" not in proc.stderr


def test_not_a_trial_and_a_missing_video(trial, tmp_path):
    proc = gaitfit("analyze", str(tmp_path), "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "not a trial folder" in proc.stderr
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(trial, broken)
    (broken / "video" / "cam2.mp4").unlink()
    proc = gaitfit("analyze", str(broken), "--out", str(tmp_path / "r2"))
    assert proc.returncode == 2 and "cam2" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "r2" / "angles.csv").exists()


def test_worker_processes_give_the_same_results(trial, tmp_path):
    from gaitfit.pipeline.analyze import AnalyzeOptions, run_analyze

    one = run_analyze(trial, tmp_path / "one", AnalyzeOptions(motion_model="none", jobs=1, overlay_frames=0))
    two = run_analyze(trial, tmp_path / "two", AnalyzeOptions(motion_model="none", jobs=2, overlay_frames=0))
    assert one["jobs"] == 1 and two["jobs"] == 2
    legs = load_model("legs")
    a = read_angles_csv(tmp_path / "one" / "angles.csv", legs)
    b = read_angles_csv(tmp_path / "two" / "angles.csv", legs)
    np.testing.assert_array_equal(a["x"], b["x"])
    np.testing.assert_array_equal(a["sd"], b["sd"])
    # five frames (0.2 s) of one pose do not determine the thigh length: reported, kept as given
    shape = one["shape_fit"]
    assert shape["frames"] == [0, 1, 2, 3, 4] and shape["status"] == "estimated"
    assert shape["not_determined"] == ["thigh"]
    assert one["segment_lengths_m"]["thigh"]["estimated_in"] == "keypoint fit"
    assert one["segment_lengths_m"]["hip_half_width"]["estimated_in"] == "shape fit"


def test_subject_boxes_hold_the_whole_silhouette(trial):
    import cv2

    from gaitfit.body import lengths_from_height
    from gaitfit.camera import read_cameras
    from gaitfit.pipeline.frame_observations import subject_boxes

    legs = load_model("legs")
    cams = list(read_cameras(trial / "cameras.toml").values())
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    area = []
    for f in range(len(truth)):
        boxes = subject_boxes(legs, cams, truth[f], lengths_from_height(legs, 1.75), 1.75)
        for cam, box in zip(cams, boxes, strict=True):
            mask = cv2.imread(str(trial / "ground_truth" / "masks" / cam.name / f"{f:06d}.png"), 0) > 0
            ys, xs = np.nonzero(mask)
            x0, y0, x1, y1 = box
            assert x0 <= xs.min() and xs.max() < x1 and y0 <= ys.min() and ys.max() < y1
            area.append((x1 - x0) * (y1 - y0) / mask.size)
    assert np.mean(area) < 0.7  # and fewer pixels to segment (the near cameras see the subject large)


def test_contours_and_keypoints_take_the_subject_not_a_bystander(trial, tmp_path):
    """A bystander listed first in every keypoint file (surer, 150 px aside) is not the one fitted."""
    import shutil

    from gaitfit.body import lengths_from_height
    from gaitfit.camera import read_cameras
    from gaitfit.pipeline.frame_observations import subject_keypoints

    crowd = tmp_path / "crowd"
    shutil.copytree(trial, crowd)
    for path in (crowd / "keypoints").rglob("*_keypoints.json"):
        doc = json.loads(path.read_text())
        kp = np.array(doc["people"][0]["pose_keypoints_2d"], float).reshape(-1, 3)
        other = kp.copy()
        other[:, 0] += 150.0
        other[:, 2] = np.where(kp[:, 2] > 0, 1.0, 0.0)
        doc["people"].insert(0, {"person_id": [-1], "pose_keypoints_2d": other.ravel().tolist()})
        path.write_text(json.dumps(doc))
    legs = load_model("legs")
    cams = list(read_cameras(trial / "cameras.toml").values())
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    L = lengths_from_height(legs, 1.75)
    plain = subject_keypoints(trial / "keypoints", cams, len(truth), legs, truth, L, 0.3)
    picked = subject_keypoints(crowd / "keypoints", cams, len(truth), legs, truth, L, 0.3)
    for (xy0, c0), (xy1, c1) in zip(plain, picked, strict=True):
        np.testing.assert_array_equal(xy1, xy0)
        np.testing.assert_array_equal(c1, c0)
    # a view with its left and right swapped (as BlazePose does facing the subject) is corrected
    from gaitfit.io.keypoints import BODY_25

    mirror = tmp_path / "mirror"
    shutil.copytree(trial, mirror)
    pairs = [(BODY_25[f"{j}_l"], BODY_25[f"{j}_r"]) for j in ("hip", "knee", "ankle", "heel", "toe")]
    for path in sorted((mirror / "keypoints" / cams[1].name).glob("*_keypoints.json"))[2::3]:
        doc = json.loads(path.read_text())
        kp = np.array(doc["people"][0]["pose_keypoints_2d"], float).reshape(-1, 3)
        for a, b in pairs:
            kp[[a, b]] = kp[[b, a]]
        doc["people"][0]["pose_keypoints_2d"] = kp.ravel().tolist()
        path.write_text(json.dumps(doc))
    corrected = subject_keypoints(mirror / "keypoints", cams, len(truth), legs, truth, L, 0.3)
    for (xy0, c0), (xy1, c1) in zip(plain, corrected, strict=True):
        np.testing.assert_array_equal(xy1, xy0)
        np.testing.assert_array_equal(c1, c0)
    out = tmp_path / "both"
    proc = gaitfit(
        "analyze",
        str(crowd),
        "--out",
        str(out),
        "--observations",
        "contours+keypoints",
        "--motion-model",
        "none",
    )
    assert proc.returncode == 0, proc.stderr
    got = read_angles_csv(out / "angles.csv", legs)["x"]
    assert np.all(np.isfinite(got))
    assert np.degrees(np.sqrt(np.mean((got[:, 4:] - truth[:, 4:]) ** 2))) < 4.0


def test_motion_model_needs_a_stride(trial, tmp_path):
    """Five frames (0.2 s) hold no gait cycle: a clear error, nothing written."""
    proc = gaitfit("analyze", str(trial), "--out", str(tmp_path / "r"))
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "motion model" in proc.stderr and "--motion-model none" in proc.stderr
    assert not (tmp_path / "r" / "angles.csv").exists()


def test_given_masks_are_used_instead_of_the_segmentation(trial, tmp_path):
    import shutil

    import cv2

    masks = tmp_path / "masks"
    shutil.copytree(trial / "ground_truth" / "masks", masks)
    for png in (masks / "cam3").glob("*.png"):  # a camera whose silhouettes are empty sees nothing
        cv2.imwrite(str(png), np.zeros((240, 320), np.uint8))
    out = tmp_path / "res"
    proc = gaitfit("analyze", str(trial), "--out", str(out), "--motion-model", "none", "--masks", str(masks))
    assert proc.returncode == 0, proc.stderr
    fit = json.loads((out / "fit.json").read_text())
    assert fit["silhouettes"] == f"given: {masks}"
    obs = fit["observations_per_camera"]
    assert obs["cam3"] == 0 and min(obs["cam0"], obs["cam1"], obs["cam2"]) > 0
    # a frame missing: refused before anything is written, naming the file
    (masks / "cam1" / "000004.png").unlink()
    bad = tmp_path / "bad"
    proc = gaitfit("analyze", str(trial), "--out", str(bad), "--motion-model", "none", "--masks", str(masks))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"{masks / 'cam1' / '000004.png'}: --masks: missing (1 of 5 frames of camera cam1" in proc.stderr
    assert not bad.exists()
