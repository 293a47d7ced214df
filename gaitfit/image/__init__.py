"""Image input and processing: synchronised camera streams, silhouette segmentation, search rays."""

from gaitfit.image.background import BackgroundModel
from gaitfit.image.camera_stream import CameraStream, open_stream
from gaitfit.image.colour_segmenter import ColourSegmenter
from gaitfit.image.illumination import IlluminationTracker
from gaitfit.image.image_files import IMAGE_SUFFIXES
from gaitfit.image.search_rays import EdgeMatches, search_edges
from gaitfit.image.segmentation import Segmenter, ThresholdSegmenter, iou
from gaitfit.image.streams import VIDEO_SUFFIXES, SyncedStreams, open_streams, open_trial_streams

__all__ = [
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "BackgroundModel",
    "CameraStream",
    "ColourSegmenter",
    "EdgeMatches",
    "IlluminationTracker",
    "Segmenter",
    "SyncedStreams",
    "ThresholdSegmenter",
    "iou",
    "open_stream",
    "open_streams",
    "open_trial_streams",
    "search_edges",
]
