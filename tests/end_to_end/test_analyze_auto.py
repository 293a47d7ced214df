"""``gaitfit analyze`` started from the images alone (``--init auto``, ch. 9) on small synthetic trials."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import WALK36, copy_trial, gaitfit_cli

from gaitfit.body import load_model
from gaitfit.camera import Camera, read_cameras
from gaitfit.camera.formats import write_cameras_toml
from gaitfit.image import open_trial_streams
from gaitfit.io.results import read_angles_csv, read_events_csv

JOINTS = slice(4, 12)


def gaitfit(*args: str) -> subprocess.CompletedProcess:
    return gaitfit_cli(*args)


def synth(out: Path, *extra: str) -> Path:
    """A trial like the shared walk (``WALK36``) with other options, without keypoints."""
    proc = gaitfit("synth", str(out), *WALK36, *extra)
    assert proc.returncode == 0, proc.stderr
    shutil.rmtree(out / "keypoints")  # the images alone
    return out


@pytest.fixture(scope="module")
def walk(walk36, tmp_path_factory) -> Path:
    """The shared walk without its keypoints: the images alone."""
    return copy_trial(walk36, tmp_path_factory.mktemp("auto") / "walk", keypoints=False)


def truth_theta(trial: Path, n: int) -> np.ndarray:
    hs = np.array(sorted(e[2] for e in read_events_csv(trial / "ground_truth" / "events.csv")
                         if e[0] == "r" and e[1] == "heel_strike"))  # fmt: skip
    slope = 1.0 / np.mean(np.diff(hs)) if hs.size > 1 else 1.0 / 27.0
    return (np.arange(n) - hs[0]) * slope  # a steady walk: θ linear between the heel strikes


def test_without_keypoints_the_analysis_starts_from_the_images(walk, tmp_path):
    out = tmp_path / "res"
    proc = gaitfit("analyze", str(walk), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "started from the images" in proc.stdout
    fit = json.loads((out / "fit.json").read_text())
    assert fit["starting_values"].startswith("automatic from the images")
    init = fit["initialisation"]
    assert fit["frames"]["fitted"] == 36
    assert init["cameras_per_frame"] == [4] * 36 and init["frames_not_seen"] == {}
    assert init["leading_leg"]["relative_margin"] > 0.2
    assert abs(init["heading_start_deg"]) < 5.0
    for stage in ("track_s", "phase_s", "offset_s", "leading_leg_s"):
        assert init["timings_s"][stage] >= 0.0
    assert {"segmentation_s", "heads_s", "init_s"} <= set(fit["timings_s"])
    # the Gabor cadence and the one measured after the fit agree within 10 %
    assert abs(init["cadence_start_steps_per_min"] / init["cadence_after_fit_steps_per_min"] - 1) < 0.1
    legs = load_model("legs")
    truth = read_angles_csv(walk / "ground_truth" / "angles.csv", legs)["x"]
    got = read_angles_csv(out / "angles.csv", legs)
    # a wrong leading leg or a phase 0.1 cycles off makes 10–30°; 36 frames at 320×240 vary by
    # ±1.5° between encodings of the same synthetic trial
    rmse = np.degrees(np.sqrt(np.mean((got["x"][:, JOINTS] - truth[:, JOINTS]) ** 2, axis=0)))
    assert np.all(rmse < 5.0), rmse
    # pelvis height, m: 27 mm here, the shape fit's shank 15–25 mm long (docs/contour-fit.md)
    assert np.sqrt(np.mean((got["x"][:, 2] - truth[:, 2]) ** 2)) < 0.035
    d = (got["phase"] - truth_theta(walk, 36) + 0.5) % 1.0 - 0.5  # which leg leads, and when
    assert np.max(np.abs(d - np.median(d))) < 0.06 and abs(np.median(d)) < 0.1


def test_init_auto_is_chosen_explicitly_and_bad_init_values_are_refused(walk, tmp_path):
    proc = gaitfit("analyze", str(walk), "--out", str(tmp_path / "r"), "--init", "nowhere.csv")
    assert proc.returncode == 2 and "nowhere.csv" in proc.stderr and "Traceback" not in proc.stderr
    proc = gaitfit("analyze", str(walk), "--out", str(tmp_path / "r"), "--init", "auto",
                   "--observations", "contours+keypoints")  # fmt: skip
    assert proc.returncode == 2 and "needs keypoints" in proc.stderr
    # a --keypoints folder that does not exist is an error, not a silent start from the images
    proc = gaitfit("analyze", str(walk), "--out", str(tmp_path / "r"), "--keypoints", str(tmp_path / "nokp"))
    assert proc.returncode == 2 and "nokp: --keypoints: no such folder" in proc.stderr
    bad = tmp_path / "badheight"
    shutil.copytree(walk, bad)
    toml = (bad / "trial.toml").read_text().replace("subject_height_m = 1.75", 'subject_height_m = "tall"')
    (bad / "trial.toml").write_text(toml)
    proc = gaitfit("analyze", str(bad), "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "subject_height_m must be a body height" in proc.stderr
    assert "trial.toml" in proc.stderr and "Traceback" not in proc.stderr


def test_heel_strikes_marked_by_hand_give_the_phase(walk, tmp_path):
    hs = read_events_csv(walk / "ground_truth" / "events.csv")
    right = [round(e[2], 1) for e in hs if e[0] == "r" and e[1] == "heel_strike"]
    left = [round(e[2], 1) for e in hs if e[0] == "l" and e[1] == "heel_strike"]
    marks = tmp_path / "marks.toml"
    marks.write_text(f"[phase]\nright_heel_strikes = {right}\nleft_heel_strikes = {left}\n", encoding="utf-8")
    out = tmp_path / "res"
    proc = gaitfit("analyze", str(walk), "--out", str(out), "--init", str(marks))
    assert proc.returncode == 0, proc.stderr
    fit = json.loads((out / "fit.json").read_text())
    assert str(marks) in fit["starting_values"]
    init = fit["initialisation"]
    assert init["phase_from"] == "heel strikes given" and init["gabor_centre_hz"] is None
    assert init["leading_leg"]["decided_by"] == "the given gait phase"
    assert init["leading_leg"]["relative_margin"] > 0  # the marks agree with the silhouettes
    legs = load_model("legs")
    got = read_angles_csv(out / "angles.csv", legs)
    d = (got["phase"] - truth_theta(walk, 36) + 0.5) % 1.0 - 0.5
    assert abs(np.median(d)) < 0.1
    bad = tmp_path / "bad.toml"
    bad.write_text("[phase]\nright_heel_strikes = [3, 300]\n", encoding="utf-8")
    proc = gaitfit("analyze", str(walk), "--out", str(tmp_path / "r2"), "--init", str(bad))
    assert proc.returncode == 2 and "bad.toml" in proc.stderr and "outside the frames 0–35" in proc.stderr


def test_walking_out_of_two_cameras_view_is_flagged(walk, tmp_path):
    """cam2 and cam3 turned away from the walk's end: the subject leaves them half way."""
    cams = read_cameras(walk / "cameras.toml")
    legs = load_model("legs")
    x = read_angles_csv(walk / "ground_truth" / "angles.csv", legs)["x"]
    target = np.array([x[0, 0] - 0.5, x[0, 1], 0.9])  # behind the start: the end is out of view
    for name in ("cam2", "cam3"):
        c = cams[name]
        cams[name] = Camera.looking_at(name, c.position, target, abs(c.c), c.width, c.height)
    write_cameras_toml(tmp_path / "rig.toml", cams)
    trial = synth(tmp_path / "half", "--rig", str(tmp_path / "rig.toml"))
    out = tmp_path / "res"
    proc = gaitfit("analyze", str(trial), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "cam2 does not see the subject's head in frames" in proc.stderr
    fit = json.loads((out / "fit.json").read_text())
    init = fit["initialisation"]
    assert set(init["frames_not_seen"]) == {"cam2", "cam3"}
    per = np.array(init["cameras_per_frame"])
    assert np.all(per[:15] == 4) and np.all(per[-8:] == 2)
    assert fit["frames"]["fitted"] == 36
    truth = read_angles_csv(trial / "ground_truth" / "angles.csv", legs)["x"]
    got = read_angles_csv(out / "angles.csv", legs)["x"]
    late = slice(28, 36)  # seen by the two side cameras only
    assert np.degrees(np.sqrt(np.mean((got[late, JOINTS] - truth[late, JOINTS]) ** 2))) < 5.0


def _write_frames(trial: Path, frames: dict[str, list[np.ndarray]]) -> None:
    """Replace the trial's videos by image folders video/<id>/000000.png … (DESIGN §4)."""
    for cam, images in frames.items():
        (trial / "video" / f"{cam}.mp4").unlink(missing_ok=True)
        folder = trial / "video" / cam
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir()
        for f, img in enumerate(images):
            cv2.imwrite(str(folder / f"{f:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def _frames(trial: Path) -> dict[str, list[np.ndarray]]:
    streams = open_trial_streams(trial)
    out: dict[str, list[np.ndarray]] = {c: [] for c in streams.cameras}
    for _, images in streams.frames():
        for c in streams.cameras:
            out[c].append(images[c])
    return out


def _background(trial: Path, cam: str) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(trial / "background" / f"{cam}.png")), cv2.COLOR_BGR2RGB)


def _refused(trial: Path, out: Path, fragment: str) -> None:
    """analyze ends with exit 1, a one-line message holding ``fragment``, and writes no results."""
    proc = gaitfit("analyze", str(trial), "--out", str(out))
    assert proc.returncode == 1, proc.stderr
    assert fragment in proc.stderr and "Traceback" not in proc.stderr
    assert not (out / "angles.csv").exists()


def test_nobody_in_the_trial_is_a_measurement_error(walk, tmp_path):
    trial = tmp_path / "empty"
    shutil.copytree(walk, trial)
    rng = np.random.default_rng(0)
    frames = {}
    for cam in read_cameras(trial / "cameras.toml"):
        bg = _background(trial, cam).astype(float)
        frames[cam] = [np.clip(bg + rng.normal(0, 2.0, bg.shape), 0, 255).astype(np.uint8) for _ in range(36)]
    _write_frames(trial, frames)
    _refused(trial, tmp_path / "res", "no person")


def test_two_people_are_a_measurement_error(walk, tmp_path):
    """A second walker: the subject's pixels pasted a third of the image further on."""
    trial = tmp_path / "two"
    shutil.copytree(walk, trial)
    frames = _frames(trial)
    for cam, images in frames.items():
        bg = _background(trial, cam).astype(int)
        dx = images[0].shape[1] // 3
        for img in images:
            person = np.abs(img.astype(int) - bg).max(axis=2) > 40
            person = cv2.morphologyEx(person.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
            shifted = np.zeros_like(person)
            shifted[:, dx:] = person[:, :-dx]
            src = np.zeros_like(img)
            src[:, dx:] = img[:, :-dx]
            img[shifted] = src[shifted]
    _write_frames(trial, frames)
    _refused(trial, tmp_path / "res", "two or more people")
