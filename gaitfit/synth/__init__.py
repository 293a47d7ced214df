"""Synthetic trials with known truth for demos, tests and benchmarks."""

from gaitfit.synth.keypoints import (
    SyntheticKeypointTrial,
    standard_rig,
    walking_states,
    write_keypoint_trial,
)

__all__ = ["SyntheticKeypointTrial", "standard_rig", "walking_states", "write_keypoint_trial"]
