"""Stereo calibration files (medic.perception.calibration): JSON and OpenCV FileStorage YAML /
XML round trips, files in OpenCV's own stereo_calib layout, and the errors."""

import json

import cv2
import numpy as np
import pytest

import medic
from medic.perception import StereoCamera, read_calibration, write_calibration

K1 = np.array([[552.0, 0.0, 321.0], [0.0, 553.5, 241.2], [0.0, 0.0, 1.0]])
K2 = np.array([[557.0, 0.0, 318.4], [0.0, 556.0, 238.9], [0.0, 0.0, 1.0]])
D1 = np.array([-0.11, 0.031, 0.0004, -0.0002, 0.0])
D2 = np.array([-0.09, 0.022, -0.0003, 0.0001, 0.0])
R = cv2.Rodrigues(np.array([0.002, -0.011, 0.001]))[0]
T = np.array([-0.00501, 0.00003, -0.00002])
POSE = np.array(
    [[1.0, 0.0, 0.0, 0.04], [0.0, -1.0, 0.0, 0.025], [0.0, 0.0, -1.0, 0.115], [0, 0, 0, 1.0]]
)


def camera(**kwargs):
    return StereoCamera(K1, D1, K2, D2, R, T, (640, 480), POSE, depth_range=(0.05, 0.2), **kwargs)


@pytest.mark.parametrize("extension", [".json", ".yaml", ".yml", ".xml"])
def test_round_trip(tmp_path, extension):
    original = camera()
    path = tmp_path / f"rig{extension}"
    original.save(path)
    loaded = StereoCamera.from_file(path)
    for name in ("K1", "D1", "K2", "D2", "R", "T", "world_from_left"):
        np.testing.assert_allclose(
            getattr(loaded.calibration, name),
            getattr(original.calibration, name),
            rtol=0,
            atol=1e-12,
            err_msg=name,
        )
    assert loaded.size == (640, 480) and loaded.depth_range == (0.05, 0.2)
    np.testing.assert_allclose(loaded.Q, original.Q, atol=1e-9)
    for (a, b), (c, d) in zip(loaded._maps, original._maps, strict=True):
        assert np.array_equal(a, c) and np.array_equal(b, d)
    # Keyword arguments override the file's depth range.
    assert StereoCamera.from_file(path, depth_range=(0.04, 0.3)).depth_range == (0.04, 0.3)


def test_opencv_stereo_calib_layout(tmp_path):
    """Intrinsics as M1/M2 and distCoeffs as 1x5 rows, the size as image_width/image_height,
    no pose or depth range (identity, the default range)."""
    path = str(tmp_path / "opencv.yml")
    storage = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    storage.write("M1", K1)
    storage.write("distCoeffs1", D1.reshape(1, 5))
    storage.write("M2", K2)
    storage.write("distCoeffs2", D2.reshape(1, 5))
    storage.write("R", R)
    storage.write("T", T.reshape(3, 1))
    storage.write("image_width", 640)
    storage.write("image_height", 480)
    storage.release()
    calibration = read_calibration(path)
    np.testing.assert_allclose(calibration.K1, K1)
    np.testing.assert_allclose(calibration.D2, D2)
    np.testing.assert_allclose(calibration.T, T)
    np.testing.assert_array_equal(calibration.world_from_left, np.eye(4))
    assert calibration.size == (640, 480) and calibration.depth_range == (0.03, 0.30)
    assert calibration.baseline == pytest.approx(np.linalg.norm(T))
    rig = StereoCamera.from_file(path)
    np.testing.assert_allclose(rig.P2, camera().P2, atol=1e-9)


def test_json_with_nested_lists_and_a_rodrigues_vector(tmp_path):
    path = tmp_path / "rig.json"
    entries = dict(K1=K1.tolist(), D1=[], K2=K2.tolist(), D2=None, R=[0.0, -0.011, 0.0])
    path.write_text(json.dumps({**entries, "T": [-0.005, 0, 0], "imageSize": [800, 600]}))
    calibration = read_calibration(path)
    np.testing.assert_allclose(calibration.R, cv2.Rodrigues(np.array([0.0, -0.011, 0.0]))[0])
    np.testing.assert_array_equal(calibration.D1, np.zeros(5))
    assert calibration.size == (800, 600)
    write_calibration(tmp_path / "again.json", calibration)
    np.testing.assert_allclose(read_calibration(tmp_path / "again.json").R, calibration.R)


def test_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_calibration(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(medic.ParameterError, match="cannot parse"):
        read_calibration(broken)
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    with pytest.raises(medic.ParameterError, match="JSON object"):
        read_calibration(listed)
    base = dict(K1=K1.tolist(), D1=[], K2=K2.tolist(), D2=[], R=[0, 0, 0])
    no_t = tmp_path / "no_t.json"
    no_t.write_text(json.dumps({**base, "size": [640, 480]}))
    with pytest.raises(medic.ParameterError, match="no T"):
        read_calibration(no_t)
    no_size = tmp_path / "no_size.json"
    no_size.write_text(json.dumps({**base, "T": [-1, 0, 0]}))
    with pytest.raises(medic.ParameterError, match="no size"):
        read_calibration(no_size)
    bad_k = tmp_path / "bad_k.json"
    bad_k.write_text(json.dumps({**base, "K1": [[1, 2], [3, 4]], "T": [-1, 0, 0], "size": [8, 8]}))
    with pytest.raises(medic.GeometryError, match="3x3"):
        read_calibration(bad_k)
    with pytest.raises(medic.ParameterError, match="extension"):
        write_calibration(tmp_path / "rig.txt", camera().calibration)
