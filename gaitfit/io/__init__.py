"""File readers and writers: 2D keypoints (OpenPose JSON), TRC marker files, atomic writes."""

from gaitfit.io.atomic import (
    RESULT_FILES,
    atomic_write_bytes,
    atomic_write_text,
    prepare_output_dir,
)
from gaitfit.io.keypoints import (
    BODY_25,
    BODY_25B,
    LAYOUTS,
    N_KEYPOINTS,
    KeypointSequence,
    choose_person,
    detect_layout,
    frame_number,
    layout_indices,
    match_cameras,
    read_keypoints_dir,
    read_openpose_folder,
    write_openpose_folder,
)
from gaitfit.io.trc import TrcData, read_trc, trc_to_z_up, write_trc, z_up_to_trc

__all__ = [
    "BODY_25",
    "BODY_25B",
    "LAYOUTS",
    "N_KEYPOINTS",
    "RESULT_FILES",
    "KeypointSequence",
    "TrcData",
    "atomic_write_bytes",
    "atomic_write_text",
    "choose_person",
    "detect_layout",
    "frame_number",
    "layout_indices",
    "match_cameras",
    "prepare_output_dir",
    "read_keypoints_dir",
    "read_openpose_folder",
    "read_trc",
    "trc_to_z_up",
    "write_openpose_folder",
    "write_trc",
    "z_up_to_trc",
]
