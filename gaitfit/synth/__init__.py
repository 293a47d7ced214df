"""Synthetic trials with known truth for demos, tests and benchmarks."""

from gaitfit.synth.keypoints import SyntheticKeypointTrial, write_keypoint_trial
from gaitfit.synth.mean_gait import mean_gait
from gaitfit.synth.scene import default_rig

__all__ = ["SyntheticKeypointTrial", "default_rig", "mean_gait", "write_keypoint_trial"]
