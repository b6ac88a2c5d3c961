"""Tissue and marker segmentation (medic.perception.segmentation) against the renderer's ground
truth (tissue = pixels that see a face, marker and tool masks), the Segmenter protocol, and
the errors."""

import numpy as np
import pytest

import medic
from medic.perception import (
    CallableSegmenter,
    ColorSegmenter,
    Segmenter,
    TissueParams,
    segment_marker,
    segment_tissue,
    segment_tool,
)
from medic.world import endoscope


@pytest.fixture(scope="module")
def frame():
    """P1 at rest with the marker band and a tool crossing the left block (the §7 scene)."""
    phantom = medic.mesh.groove_phantom(45.0)
    c = phantom.crease[0]
    band = np.array([[c[0], 0.010, c[2]], [c[0], 0.040, c[2]]])
    left = endoscope(phantom.crease.mean(axis=0))
    tip = np.array([0.025, 0.02, 0.032])
    tool = medic.Cylinder(tip, tip + np.array([-0.06, 0.03, 0.05]), 0.0025)
    renderer = medic.StereoRenderer(marker=band, seed=3)
    scene = medic.RaycastScene(phantom.mesh)
    return renderer.render(scene, left, left.stereo_right(0.005), tools=[tool])


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_tissue_mask_matches_the_ground_truth_and_excludes_the_tool(frame):
    mask = segment_tissue(frame.left)
    truth = frame.face >= 0
    assert mask.dtype == np.bool_ and mask.shape == (480, 640)
    assert frame.tool_mask.sum() > 5000
    score = iou(mask, truth)
    print(
        f"tissue IoU {score:.4f}, false positives {(mask & ~truth).sum()}, "
        f"tool pixels in the mask {(mask & frame.tool_mask).sum()}"
    )
    assert score >= 0.98
    assert not (mask & frame.tool_mask).any()
    assert (mask & frame.marker_mask).sum() == frame.marker_mask.sum()  # paint is tissue
    # The tool's own segmentation covers it (with a margin) and little else.
    tool = segment_tool(frame.left)
    assert tool[frame.tool_mask].mean() > 0.99
    assert (tool & truth).sum() < 0.02 * truth.sum()


def test_marker_mask_matches_the_painted_band(frame):
    marker = segment_marker(frame.left)
    score = iou(marker, frame.marker_mask)
    print(f"marker IoU {score:.4f}: {marker.sum()} pixels, truth {frame.marker_mask.sum()}")
    assert score >= 0.95
    assert frame.marker_mask.sum() > 200
    # No green paint in the image.
    assert not segment_marker(frame.left, "green").any()


def test_parameters_as_keywords_or_dataclass(frame):
    with pytest.raises(medic.PerceptionError, match="no tissue"):
        segment_tissue(frame.left, params=TissueParams(min_value=1.0))
    narrower = segment_tissue(frame.left, hue_deg=(0.0, 10.0))
    assert narrower.sum() < segment_tissue(frame.left).sum()
    with pytest.raises(medic.ParameterError, match="unknown TissueParams"):
        segment_tissue(frame.left, saturation=0.5)
    with pytest.raises(medic.ParameterError, match="unknown marker colour"):
        segment_marker(frame.left, "purple")
    with pytest.raises(medic.ParameterError, match="hue_deg"):
        TissueParams(hue_deg=(0.0, 400.0))
    # A custom hue range needs no colour name.
    assert segment_marker(frame.left, "none", hue_deg=(190.0, 260.0)).sum() > 200


def test_largest_component_and_exclusion(frame):
    image = frame.left.copy()
    image[5:25, 5:25] = (200, 90, 80)  # a tissue-coloured blob in the dark corner
    assert not segment_tissue(image)[5:25, 5:25].any()
    both = segment_tissue(image, largest_only=False)
    assert both[8:22, 8:22].all()
    exclude = np.zeros((480, 640), dtype=bool)
    exclude[200:260, 400:460] = True
    assert not segment_tissue(frame.left, exclude=exclude)[exclude].any()
    marker = frame.left.copy()
    marker[400:410, 100:110] = (20, 60, 220)  # a second, smaller blue spot
    assert not segment_marker(marker)[400:410, 100:110].any()
    assert segment_marker(marker, largest_only=False)[402:408, 102:108].all()


def test_segmenter_protocol_and_callables(frame):
    default = ColorSegmenter()
    assert isinstance(default, Segmenter)
    assert np.array_equal(default.tissue(frame.left), segment_tissue(frame.left))
    assert np.array_equal(default.marker(frame.left), segment_marker(frame.left))

    class Learned:
        """Stands in for a learned model (e.g. a prompted SAM predictor)."""

        def tissue(self, image):
            return frame.face >= 0

        def marker(self, image):
            return frame.marker_mask

    assert isinstance(Learned(), Segmenter)
    wrapped = CallableSegmenter(lambda image: frame.face >= 0, tool=lambda image: frame.tool_mask)
    assert isinstance(wrapped, Segmenter)
    assert np.array_equal(wrapped.tissue(frame.left), frame.face >= 0)
    assert np.array_equal(wrapped.marker(frame.left), segment_marker(frame.left))
    tooled = CallableSegmenter(
        lambda image: np.ones((480, 640)), tool=lambda image: frame.tool_mask
    )
    assert not tooled.tissue(frame.left)[frame.tool_mask].any()
    with pytest.raises(medic.PerceptionError, match="shape"):
        CallableSegmenter(lambda image: np.ones((4, 4), dtype=bool)).tissue(frame.left)
    with pytest.raises(medic.PerceptionError, match="no tissue"):
        CallableSegmenter(lambda image: np.zeros((480, 640), dtype=bool)).tissue(frame.left)


def test_bad_images(frame):
    black = np.zeros((480, 640, 3), dtype=np.uint8)
    with pytest.raises(medic.PerceptionError, match="no tissue"):
        segment_tissue(black)
    assert not segment_marker(black).any()
    with pytest.raises(medic.PerceptionError, match="uint8"):
        segment_tissue(frame.left.astype(np.float64))
    with pytest.raises(medic.PerceptionError, match="uint8"):
        segment_marker(frame.left[:, :, 0])
    with pytest.raises(medic.PerceptionError, match="exclude"):
        segment_tissue(frame.left, exclude=np.zeros((3, 3), dtype=bool))
