"""``gaitfit synth --motion`` with real recordings: the truth follows the recording (issue 3)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gaitfit.body import load_model
from gaitfit.io.mocap import read_joints
from gaitfit.io.results import JOINT_NAMES, read_angles_csv, read_joints_csv
from gaitfit.synth.motion import load_motion

CASES = {
    "c3d": ("mocap/test_small.c3d", ("LKneeAngles", "RKneeAngles")),
    "cmu": ("mocap/cmu_02_01/02_01.amc", ("knee_l", "knee_r")),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rendered_truth_follows_the_recording(shared_data, tmp_path, case):
    rel, knee_channels = CASES[case]
    motion = shared_data / rel
    out = tmp_path / case
    start, frames = 10, 120  # long enough for the lag test at 120 Hz
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "gaitfit.cli",
            "synth",
            str(out),
            "--motion",
            str(motion),
            "--start",
            str(start),
            "--frames",
            str(frames),
            "--width",
            "160",
            "--height",
            "120",
            "--seed",
            "3",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    truth = read_joints_csv(out / "ground_truth" / "joints.csv")
    assert truth["frame"][0] == 0 and len(truth["frame"]) == frames
    track = load_motion(motion, start=start, n_frames=frames)
    recorded = track.recorded_joints  # the recording's joint centres in the trial's frame
    idx = [JOINT_NAMES.index(n) for n in ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")]
    err = np.linalg.norm(truth["joints"][:, idx] - recorded[:, idx], axis=-1)
    assert np.sqrt(np.mean(err**2)) < 0.015
    angles = read_angles_csv(out / "ground_truth" / "angles.csv", load_model("legs"))
    rec = read_joints(motion).angles
    for side, channel in zip("lr", knee_channels, strict=True):
        ours = np.degrees(angles["x"][:, load_model("legs").dof_index(f"knee_flex_{side}")])
        theirs = rec[channel][start : start + frames, 0]
        assert np.corrcoef(ours, theirs)[0, 1] > 0.95
        # frame 0 of the trial is recording frame --start: the correlation peaks at lag 0
        lags = range(-3, 4)
        r = [
            np.corrcoef(ours[5:-5], rec[channel][start + 5 + k : start + frames - 5 + k, 0])[0, 1]
            for k in lags
        ]
        assert int(np.argmax(r)) == 3, r
    # the contract frame: walking along +x with the left hip at +y
    hip_l, hip_r = (
        truth["joints"][:, JOINT_NAMES.index("hip_l")],
        truth["joints"][:, JOINT_NAMES.index("hip_r")],
    )
    assert np.mean(hip_l[:, 1] - hip_r[:, 1]) > 0.1
    pelvis = 0.5 * (hip_l + hip_r)
    assert pelvis[-1, 0] - pelvis[0, 0] > 0.3


def test_c3d_without_the_needed_markers(shared_data, tmp_path):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("LKNE", "RKNE")
    c["data"]["points"] = np.random.default_rng(0).normal(size=(4, 2, 30))
    bad = tmp_path / "few.c3d"
    c.write(str(bad))
    proc = subprocess.run(
        [sys.executable, "-m", "gaitfit.cli", "synth", str(tmp_path / "t"), "--motion", str(bad)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert str(bad) in proc.stderr and "LHEE" in proc.stderr


def test_treadmill_recording_is_rendered_on_a_treadmill(shared_data, tmp_path):
    import tomllib

    out = tmp_path / "tm"
    motion = shared_data / "mocap" / "treadmill_events.c3d"
    args = ["--motion", str(motion), "--frames", "20", "--width", "160", "--height", "120"]
    cmd = [sys.executable, "-m", "gaitfit.cli", "synth", str(out), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    synth = tomllib.loads((out / "trial.toml").read_text())["synth"]
    assert synth["treadmill"] is True and 0.5 < synth["belt_speed_m_s"] < 2.0
    pelvis = read_joints_csv(out / "ground_truth" / "joints.csv")["joints"][:, [0, 5]].mean(axis=1)
    assert np.ptp(pelvis[:, 0]) < 0.3  # walking on the spot
