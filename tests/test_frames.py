"""medic.frames: stereo pairs from a folder of PNGs (written live or recorded), from video
files and from ROS image topics (through the fake crtk ral of tests/dvrk_clients.py, which takes
the real ``ral.subscriber`` signature), read back as they were written."""

import threading
import time
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from medic import ParameterError, PerceptionError
from medic.frames import (
    FolderFrames,
    RosFrames,
    VideoFrames,
    image_from_message,
    pair_paths,
    write_pair,
)


def pair(k: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(k)
    return tuple(rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8) for _ in range(2))


def test_a_recorded_folder_reads_back_every_pixel_in_order(tmp_path):
    written = [pair(k) for k in range(3)]
    for k, (left, right) in enumerate(written):
        write_pair(tmp_path, k, left, right)
    assert not list(tmp_path.glob("*.partial.png"))
    frames = FolderFrames(tmp_path, timeout=0.0)
    for left, right in written:
        got = frames.frame()
        assert np.array_equal(got[0], left) and np.array_equal(got[1], right)
    with pytest.raises(PerceptionError, match="no stereo pair 3"):
        frames.frame()
    assert FolderFrames(tmp_path, start=2).frame()[0].tobytes() == written[2][0].tobytes()


def test_a_live_folder_waits_for_the_next_pair(tmp_path):
    frames = FolderFrames(tmp_path, timeout=5.0)
    left, right = pair(7)
    writer = threading.Timer(0.2, write_pair, (tmp_path, 0, left, right))
    start = time.monotonic()
    writer.start()
    got = frames.frame()
    assert time.monotonic() - start >= 0.2
    assert np.array_equal(got[1], right)


def test_bad_folders_and_pairs_raise(tmp_path):
    with pytest.raises(PerceptionError, match="no frame folder"):
        FolderFrames(tmp_path / "missing")
    with pytest.raises(ParameterError):
        FolderFrames(tmp_path, timeout=-1.0)
    left_path, right_path = pair_paths(tmp_path, 0)
    left_path.write_bytes(b"not a png")
    right_path.write_bytes(b"not a png")
    with pytest.raises(PerceptionError, match="cannot read"):
        FolderFrames(tmp_path, timeout=0.0).frame()
    left, _ = pair(1)
    write_pair(tmp_path, 1, left, left[:40])
    with pytest.raises(PerceptionError, match="left is 64x48, right 64x40"):
        FolderFrames(tmp_path, start=1, timeout=0.0).frame()


def test_videos_give_one_frame_of_each_per_call(tmp_path):
    paths = [tmp_path / "left.avi", tmp_path / "right.avi"]
    shades = [(40, 200), (90, 250)]
    for path, (first, second) in zip(paths, shades, strict=True):
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
        assert writer.isOpened()
        for shade in (first, second):
            writer.write(np.full((48, 64, 3), shade, dtype=np.uint8))
        writer.release()
    frames = VideoFrames(*paths)
    for k in range(2):
        left, right = frames.frame()
        assert left.shape == right.shape == (48, 64, 3)
        # MJPG is lossy: each frame is its uniform shade to within a few levels.
        assert abs(float(left.mean()) - shades[0][k]) < 3
        assert abs(float(right.mean()) - shades[1][k]) < 3
    with pytest.raises(PerceptionError, match="end before pair 2"):
        frames.frame()
    frames.close()
    with pytest.raises(PerceptionError, match="cannot open"):
        VideoFrames(tmp_path / "none.avi", paths[1])


class Image:
    """A ``sensor_msgs/Image`` as the ROS clients deliver it."""

    def __init__(self, image: np.ndarray, stamp: float, encoding: str = "rgb8", pad: int = 0):
        self.header = SimpleNamespace(stamp=stamp)
        self.height, self.width = image.shape[:2]
        channels = 1 if image.ndim == 2 else image.shape[2]
        self.step = self.width * channels + pad
        rows = image.reshape(self.height, -1)
        self.data = np.hstack([rows, np.zeros((self.height, pad), np.uint8)]).tobytes()
        self.encoding = encoding


@pytest.mark.parametrize("ros2", [False, True])
def test_ros_topics_give_pairs_matched_by_stamp(ros2):
    from dvrk_clients import Ral

    ral = Ral(ros2=ros2)
    frames = RosFrames(ral, "/left/image", "/right/image", image_type=Image, timeout=0.05)
    assert [(t, m) for t, m, _ in ral.subscriptions] == [
        ("/left/image", Image),
        ("/right/image", Image),
    ]
    assert ral.spun  # ROS 2 delivers nothing before
    (left, right), other = pair(1), pair(2)
    ral.publish("/left/image", Image(left, 10.0))
    with pytest.raises(PerceptionError, match="no new stereo pair"):
        frames.frame()  # one eye only
    ral.publish("/right/image", Image(cv2.cvtColor(right, cv2.COLOR_RGB2BGR), 10.001, "bgr8"))
    got = frames.frame()
    assert np.array_equal(got[0], left) and np.array_equal(got[1], right)
    with pytest.raises(PerceptionError):
        frames.frame()  # the same pair is not handed out twice
    ral.publish("/left/image", Image(other[0], 10.1))
    ral.publish("/right/image", Image(other[1], 10.2))  # 0.1 s apart: not a pair
    with pytest.raises(PerceptionError):
        frames.frame()
    ral.publish("/left/image", Image(other[0], 10.2))
    assert np.array_equal(frames.frame()[1], other[1])


def test_ros_images_convert_from_each_encoding():
    rgb = pair(3)[0]
    gray = rgb[..., 0].copy()
    cases = [
        (rgb, "rgb8", rgb),
        (cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), "bgr8", rgb),
        (cv2.cvtColor(rgb, cv2.COLOR_RGB2RGBA), "rgba8", rgb),
        (cv2.cvtColor(rgb, cv2.COLOR_RGB2BGRA), "bgra8", rgb),
        (gray, "mono8", np.repeat(gray[..., None], 3, axis=2)),
    ]
    for data, encoding, expected in cases:
        assert np.array_equal(image_from_message(Image(data, 1.0, encoding, pad=4)), expected)
    with pytest.raises(PerceptionError, match="encoding"):
        image_from_message(Image(rgb, 1.0, "16UC1"))
    short = Image(rgb, 1.0)
    short.data = short.data[:-1]
    with pytest.raises(PerceptionError, match="rows of at least"):
        image_from_message(short)
