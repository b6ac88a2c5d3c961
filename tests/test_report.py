"""medic.report.aps_heatmap: the APS scores on the surface as the camera sees it, with the chosen
point and the target marked (paper Fig. 4)."""

import matplotlib.image
import numpy as np
import pytest

import medic
from medic.report import aps_heatmap
from medic.world import endoscope


@pytest.fixture(scope="module")
def request_state():
    phantom = medic.mesh.groove_phantom(45.0)
    mesh, x = phantom.mesh, phantom.mesh.vertices
    camera = endoscope([0.04, 0.025, 0.015])
    sim = medic.Simulator(mesh, phantom.fixed)
    dissection = medic.Dissection(mesh, x, [0.04, 0.01, 0.015], [0.04, 0.04, 0.015])
    objective = medic.ExposureObjective(dissection, x)
    visible = medic.RaycastScene(mesh, x).visible_faces(camera, stride=4)
    selection = medic.select_assistance_position(sim, x, objective, visible)
    return mesh, x, camera, dissection, selection


def test_heatmap_png_shows_scores_point_and_target(tmp_path, request_state):
    mesh, x, camera, dissection, selection = request_state
    out = aps_heatmap(
        tmp_path / "aps.png", selection, mesh, x, camera, target=dissection, title="APS"
    )
    assert out.path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png = matplotlib.image.imread(out.path)
    assert png.shape == (480, 800, 4)
    # The pixel image: every sampled pixel that sees a candidate carries its score.
    assert out.scores.shape == out.face.shape == (480, 640)
    seen = out.face >= 0
    assert seen.mean() > 0.5
    np.testing.assert_array_equal(out.scores[seen], selection.scores[out.face[seen]])
    assert np.all(np.isnan(out.scores[~seen]))
    assert np.nanmax(out.scores) == selection.score
    # The chosen point projects onto its own face, inside the image.
    u, v = out.point_pixel
    assert 0 <= u < 640 and 0 <= v < 480
    row, col = int(round(v)), int(round(u))
    assert out.face[row, col] == selection.face
    assert out.scores[row, col] == selection.score
    # The star is drawn there in lime; the target's ends project onto the crease.
    r, g, b = png[row, col, :3]
    assert g > 0.8 and r < 0.3 and b < 0.3
    np.testing.assert_allclose(out.target_pixels, camera.project(dissection.points(x)))
    mid_u, mid_v = out.target_pixels.mean(axis=0)
    tr, tg, tb = png[int(round(mid_v)), int(round(mid_u)), :3]
    assert tg > 0.8 and tb > 0.8 and tr < 0.3


def test_stride_and_plain_target_points(tmp_path, request_state):
    mesh, x, camera, dissection, selection = request_state
    out = aps_heatmap(
        tmp_path / "coarse.png", selection, mesh, x, camera, target=dissection.points(x), stride=4
    )
    assert out.scores.shape == (120, 160)
    assert out.stride == 4
    assert out.path.exists()
    none = aps_heatmap(tmp_path / "plain.png", selection, mesh, x, camera)
    assert none.target_pixels is None


def test_bad_arguments(tmp_path, request_state):
    mesh, x, camera, dissection, selection = request_state
    with pytest.raises(medic.ParameterError, match="target"):
        aps_heatmap(tmp_path / "a.png", selection, mesh, x, camera, target=np.zeros(3))
    with pytest.raises(medic.ParameterError, match="stride"):
        aps_heatmap(tmp_path / "a.png", selection, mesh, x, camera, stride=0)
    other = medic.mesh.box([0.02, 0.02, 0.01], cell=0.005)
    with pytest.raises(medic.ParameterError, match="surface faces"):
        aps_heatmap(tmp_path / "a.png", selection, other, other.vertices, camera)
