"""Image input and processing: synchronised multi-camera frame streams."""

from gaitfit.image.streams import (
    IMAGE_SUFFIXES,
    VIDEO_SUFFIXES,
    CameraStream,
    SyncedStreams,
    open_stream,
    open_streams,
    open_trial_streams,
)

__all__ = [
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "CameraStream",
    "SyncedStreams",
    "open_stream",
    "open_streams",
    "open_trial_streams",
]
