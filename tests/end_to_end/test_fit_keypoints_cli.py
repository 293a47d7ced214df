"""``gaitfit fit-keypoints`` and ``gaitfit demo`` driven as a user would, on small synthetic trials."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaitfit.body import load_model
from gaitfit.io.results import read_angles_csv, read_joints_csv
from gaitfit.synth import write_keypoint_trial

REPO = Path(__file__).resolve().parents[2]


def gaitfit(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    return write_keypoint_trial(tmp_path_factory.mktemp("trial") / "walk", n_frames=8, noise_px=0.5, seed=3)


def fit_args(trial, out: Path, *extra: str) -> list[str]:
    return [
        "fit-keypoints",
        str(trial.folder / "keypoints"),
        "--cameras",
        str(trial.folder / "cameras.toml"),
        "--out",
        str(out),
        *extra,
    ]


def assert_one_line_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("gaitfit: error:")]
    assert len(lines) == 1, proc.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def test_fit_keypoints_writes_the_results_contract(trial, tmp_path):
    out = tmp_path / "results"
    proc = gaitfit(*fit_args(trial, out))
    assert proc.returncode == 0, proc.stderr
    assert f"results: {out.resolve()}" in proc.stdout
    model = load_model("legs")
    angles = read_angles_csv(out / "angles.csv", model)
    assert angles["x"].shape == (8, 12)
    np.testing.assert_allclose(angles["time_s"], np.arange(8) / trial.fps)
    assert np.all(np.abs(angles["x"][:, 4:] - trial.x[:, 4:]) < np.radians(2.0))
    assert np.all(np.isfinite(angles["sd"])) and np.all(angles["sd"] > 0)
    joints = read_joints_csv(out / "joints.csv")
    truth = read_joints_csv(trial.folder / "ground_truth" / "joints.csv")
    assert np.max(np.linalg.norm(joints["joints"] - truth["joints"], axis=-1)) < 0.02
    fit = json.loads((out / "fit.json").read_text())
    for key in (
        "sigma0",
        "redundancy",
        "iterations",
        "rank_defect",
        "residual_rms_px",
        "observations_per_camera",
        "timings_s",
        "software_version",
    ):
        assert key in fit
    assert fit["reprojection_px"]["median"] < 1.5
    assert set(fit["reprojection_px"]["per_camera"]) == {c.name for c in trial.cameras}
    assert fit["frames"]["fitted"] == 8
    checker = REPO.parent / "shared" / "tools" / "check_folder.py"
    if checker.exists():  # the project's contract checker, when the shared folder is beside us
        check = subprocess.run(
            [sys.executable, str(checker), "results", str(out)], capture_output=True, text=True
        )
        assert check.returncode == 0, check.stdout


def test_existing_results_are_kept_without_force(trial, tmp_path):
    out = tmp_path / "results"
    assert gaitfit(*fit_args(trial, out)).returncode == 0
    before = (out / "angles.csv").read_bytes()
    assert_one_line_error(gaitfit(*fit_args(trial, out)), str(out), "--force")
    assert (out / "angles.csv").read_bytes() == before
    assert gaitfit(*fit_args(trial, out, "--force")).returncode == 0


def test_missing_cameras_file(trial, tmp_path):
    missing = tmp_path / "nope.toml"
    proc = gaitfit(
        "fit-keypoints",
        str(trial.folder / "keypoints"),
        "--cameras",
        str(missing),
        "--out",
        str(tmp_path / "r"),
    )
    assert_one_line_error(proc, str(missing))


def test_malformed_cameras_toml(trial, tmp_path):
    bad = tmp_path / "cameras.toml"
    bad.write_text((trial.folder / "cameras.toml").read_text().replace("s_y", "s_why", 1))
    proc = gaitfit(
        "fit-keypoints", str(trial.folder / "keypoints"), "--cameras", str(bad), "--out", str(tmp_path / "r")
    )
    assert_one_line_error(proc, str(bad), "s_why")
    broken = tmp_path / "broken.toml"
    broken.write_text("[cam0\nwidth = 3")
    proc = gaitfit(
        "fit-keypoints",
        str(trial.folder / "keypoints"),
        "--cameras",
        str(broken),
        "--out",
        str(tmp_path / "r"),
    )
    assert_one_line_error(proc, str(broken))


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda t: t.replace('name = "pelvis"', 'name = "pelvis"\nmass = 10.0', 1), "unknown key 'mass'"),
        (
            lambda t: t.replace('name = "pelvis"', 'name = "pelvis"\nparent = "foot_l"', 1),
            "cycle in the bone tree",
        ),
    ],
    ids=["unknown-key", "cycle"],
)
def test_bad_model_file(trial, tmp_path, edit, fragment):
    model = tmp_path / "my_legs.toml"
    model.write_text(edit((REPO / "gaitfit" / "body" / "models" / "legs.toml").read_text()))
    proc = gaitfit(*fit_args(trial, tmp_path / "r", "--model", str(model)))
    assert_one_line_error(proc, str(model), fragment)


def test_truncated_keypoint_json(trial, tmp_path):
    import shutil

    kp = tmp_path / "keypoints"
    shutil.copytree(trial.folder / "keypoints", kp)
    victim = sorted((kp / "cam1").glob("*.json"))[3]
    victim.write_text(victim.read_text()[:57])
    proc = gaitfit(
        "fit-keypoints",
        str(kp),
        "--cameras",
        str(trial.folder / "cameras.toml"),
        "--out",
        str(tmp_path / "r"),
        "--fps",
        "50",
    )
    assert_one_line_error(proc, str(victim))
    assert not (tmp_path / "r" / "angles.csv").exists()


def test_unknown_frame_rate_is_asked_for(trial, tmp_path):
    import shutil

    kp = tmp_path / "kp"
    shutil.copytree(trial.folder / "keypoints", kp)  # no trial.toml next to it
    proc = gaitfit(
        "fit-keypoints",
        str(kp),
        "--cameras",
        str(trial.folder / "cameras.toml"),
        "--out",
        str(tmp_path / "r"),
    )
    assert_one_line_error(proc, "--fps")


def test_bad_usage_exits_2(tmp_path):
    proc = gaitfit("fit-keypoints", str(tmp_path))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_segment_lengths_from_a_static_trial(trial, tmp_path):
    """--static: lengths estimated on another trial of the subject, then held fixed."""
    static = write_keypoint_trial(tmp_path / "static", n_frames=5, noise_px=0.5, seed=11)
    out = tmp_path / "r"
    proc = gaitfit(*fit_args(trial, out, "--static", str(static.folder / "keypoints"), "--height", "1.55"))
    assert proc.returncode == 0, proc.stderr
    fit = json.loads((out / "fit.json").read_text())
    assert fit["static_trial"]["frames_fitted"] == 5
    model = load_model("legs")
    for name in ("thigh", "shank", "foot", "hip_half_width"):
        entry = fit["segment_lengths_m"][name]
        assert entry["estimated_in"] == "static trial" and not entry["estimated"]
        truth = trial.lengths[model.length_index(name)]  # 1.75 m subject, started from 1.55 m
        assert abs(entry["value"] - truth) < max(5 * entry["sd"], 2e-3), name


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (("--height", "-1.7"), "--height"),
        (("--height", "nan"), "--height"),
        (("--fps", "nan"), "--fps"),
        (("--fps", "0"), "--fps"),
        (("--sigma-px", "0"), "--sigma-px"),
        (("--min-confidence", "-1"), "--min-confidence"),
        (("--model", "full_body"), "moves none of the fitted leg joints"),
        (("--model", "robot"), "no built-in model 'robot'"),
        (("--robust", "cauchy"), "--robust"),
        (("--jobs", "-1"), "--jobs"),
    ],
)
def test_bad_options_exit_2_and_write_nothing(trial, tmp_path, extra, fragment):
    out = tmp_path / "r"
    assert_one_line_error(gaitfit(*fit_args(trial, out, *extra)), fragment)
    assert not out.exists()


def test_bad_trial_toml_values(trial, tmp_path):
    import shutil

    root = tmp_path / "t"
    shutil.copytree(trial.folder, root)
    (root / "trial.toml").write_text('[trial]\nfps = "fifty"\n')
    proc = gaitfit(
        "fit-keypoints",
        str(root / "keypoints"),
        "--cameras",
        str(root / "cameras.toml"),
        "--out",
        str(tmp_path / "r"),
    )
    assert_one_line_error(proc, str(root / "trial.toml"), "fps")


def test_a_failed_forced_run_keeps_the_earlier_results(trial, tmp_path):
    import shutil

    out = tmp_path / "r"
    assert gaitfit(*fit_args(trial, out)).returncode == 0
    before = {n: (out / n).read_bytes() for n in ("angles.csv", "joints.csv", "fit.json")}
    kp = tmp_path / "keypoints"
    shutil.copytree(trial.folder / "keypoints", kp)
    victim = sorted((kp / "cam2").glob("*.json"))[0]
    victim.write_text("{")
    proc = gaitfit(
        "fit-keypoints",
        str(kp),
        "--cameras",
        str(trial.folder / "cameras.toml"),
        "--out",
        str(out),
        "--fps",
        "50",
        "--force",
    )
    assert_one_line_error(proc, str(victim))
    assert {n: (out / n).read_bytes() for n in before} == before
    assert sorted(p.name for p in out.iterdir()) == ["angles.csv", "fit.json", "joints.csv"]


def test_a_trial_longer_than_a_chunk_gives_the_same_files_in_one_or_two_processes(tmp_path):
    """61 frames: two chunks of the per-frame chain (and one frame), fitted here or in a child."""
    from gaitfit.pipeline.fit_keypoints import CHUNK_FRAMES

    long = write_keypoint_trial(tmp_path / "long", n_frames=CHUNK_FRAMES + 11, noise_px=0.5, seed=5)
    outs = {}
    for jobs in ("1", "2"):
        outs[jobs] = tmp_path / f"r{jobs}"
        proc = gaitfit(*fit_args(long, outs[jobs], "--jobs", jobs))
        assert proc.returncode == 0, proc.stderr
    for name in ("angles.csv", "joints.csv"):
        assert (outs["1"] / name).read_bytes() == (outs["2"] / name).read_bytes(), name
    fits = {j: json.loads((o / "fit.json").read_text()) for j, o in outs.items()}
    assert (fits["1"]["jobs"], fits["2"]["jobs"]) == (1, 2)
    assert fits["1"]["chunk_frames"] == fits["2"]["chunk_frames"] == CHUNK_FRAMES
    assert fits["1"]["frames"] == fits["2"]["frames"] and fits["2"]["frames"]["fitted"] == CHUNK_FRAMES + 11
