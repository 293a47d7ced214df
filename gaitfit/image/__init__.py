"""Image input and processing: synchronised multi-camera frame streams, silhouette segmentation."""

from gaitfit.image.segmentation import (
    BackgroundModel,
    ColourSegmenter,
    Segmenter,
    ThresholdSegmenter,
    iou,
)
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
    "BackgroundModel",
    "CameraStream",
    "ColourSegmenter",
    "Segmenter",
    "SyncedStreams",
    "ThresholdSegmenter",
    "iou",
    "open_stream",
    "open_streams",
    "open_trial_streams",
]
