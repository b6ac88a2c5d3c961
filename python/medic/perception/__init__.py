"""Perception (DESIGN.md §5): the calibrated stereo endoscope (rectification, disparity, point
cloud in the world frame) and tissue / marker segmentation.

Images are numpy uint8 (H, W, 3) RGB; sizes are (width, height); lengths are metres; poses are
4×4 arrays named by their frames (``world_from_left``).
"""

from medic.perception.calibration import (
    StereoCalibration,
    read_calibration,
    read_hand_eye,
    write_calibration,
    write_hand_eye,
)
from medic.perception.cloud import voxel_downsample
from medic.perception.matching import DisparityMatcher, SGBMMatcher, SGBMParams
from medic.perception.segmentation import (
    MARKER_HUES,
    CallableSegmenter,
    ColorSegmenter,
    MarkerParams,
    Segmenter,
    TissueParams,
    check_mask,
    segment_marker,
    segment_tissue,
    segment_tool,
)
from medic.perception.stereo import StereoCamera

__all__ = [
    "MARKER_HUES",
    "CallableSegmenter",
    "ColorSegmenter",
    "DisparityMatcher",
    "MarkerParams",
    "SGBMMatcher",
    "SGBMParams",
    "Segmenter",
    "StereoCalibration",
    "StereoCamera",
    "TissueParams",
    "check_mask",
    "read_calibration",
    "read_hand_eye",
    "segment_marker",
    "segment_tissue",
    "segment_tool",
    "voxel_downsample",
    "write_calibration",
    "write_hand_eye",
]
