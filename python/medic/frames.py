"""Frame sources: where a loop's stereo pairs come from (``medic assist``).

A :class:`FrameSource` returns the next stereo pair, (left, right) uint8 (H, W, 3) RGB, each
time it is asked, or raises :class:`medic.PerceptionError`. Two read recorded or live files:

* :class:`FolderFrames`: a folder of PNG pairs ``left_000000.png`` / ``right_000000.png``, …,
  read in index order; a pair not there yet is waited for (a camera writing the folder live),
  up to ``timeout`` seconds.
* :class:`VideoFrames`: a left and a right video file, one frame of each per call.
* :class:`RosFrames`: two ROS image topics (``sensor_msgs/Image``), subscribed through crtk's
  ROS abstraction layer (``ral.subscriber``; ROS 1 and 2 alike), paired by their stamps.

:class:`WorldFrames` drives the simulated world through the same folder: each call renders the
next frame of a :class:`medic.world.PhantomWorld`, writes it with :func:`write_pair` and returns
what :class:`FolderFrames` reads back, so a simulated run exercises the file path a recorded one
takes (PNG is lossless: the pixels are the world's).
"""

from __future__ import annotations

import importlib
import threading
import time
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from medic._core import ParameterError, PerceptionError

__all__ = [
    "FolderFrames",
    "FrameSource",
    "RosFrames",
    "VideoFrames",
    "WorldFrames",
    "image_from_message",
    "pair_paths",
    "write_pair",
]


class FrameSource(Protocol):
    """Anything that hands out stereo pairs."""

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        """The next (left, right) pair, uint8 (H, W, 3) RGB."""
        ...


def pair_paths(folder: Path, index: int) -> tuple[Path, Path]:
    """The left and right PNG of pair ``index`` in ``folder``."""
    return folder / f"left_{index:06d}.png", folder / f"right_{index:06d}.png"


def write_pair(folder: Path, index: int, left: np.ndarray, right: np.ndarray) -> None:
    """Writes pair ``index`` (uint8 RGB) as PNGs; the right image last, so a reader that sees
    it finds the left one complete."""
    folder.mkdir(parents=True, exist_ok=True)
    for path, image in zip(pair_paths(folder, index), (left, right), strict=True):
        partial = path.with_suffix(".partial.png")
        if not cv2.imwrite(str(partial), cv2.cvtColor(np.asarray(image), cv2.COLOR_RGB2BGR)):
            raise PerceptionError(f"could not write {partial}")
        partial.replace(path)


class FolderFrames:
    """Stereo pairs from ``folder`` (module docstring), from pair ``start`` on.

    Args:
        folder: the folder of ``left_%06d.png`` / ``right_%06d.png`` pairs.
        start: index of the first pair returned.
        timeout: how long (s) to wait for a pair that is not there yet; 0 for a finished
            recording.
        poll: how often (s) to look for it while waiting.
    """

    def __init__(
        self, folder: str | Path, *, start: int = 0, timeout: float = 5.0, poll: float = 0.005
    ) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise PerceptionError(f"no frame folder {self.folder}")
        if timeout < 0 or poll <= 0:
            raise ParameterError(f"timeout must be ≥ 0 and poll > 0 (s), got {timeout}, {poll}")
        self.index = int(start)
        """The index of the next pair."""
        self.timeout = float(timeout)
        self.poll = float(poll)

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        left_path, right_path = pair_paths(self.folder, self.index)
        deadline = time.monotonic() + self.timeout
        while not right_path.exists():
            if time.monotonic() >= deadline:
                raise PerceptionError(
                    f"no stereo pair {self.index} in {self.folder} after {self.timeout:g} s"
                )
            time.sleep(self.poll)
        left, right = (_read_rgb(path) for path in (left_path, right_path))
        if left.shape != right.shape:
            raise PerceptionError(
                f"pair {self.index}: left is {left.shape[1]}x{left.shape[0]}, right "
                f"{right.shape[1]}x{right.shape[0]}"
            )
        self.index += 1
        return left, right


class VideoFrames:
    """Stereo pairs from two video files (anything OpenCV's FFmpeg back end reads), one frame
    of each per call."""

    def __init__(self, left: str | Path, right: str | Path) -> None:
        self.captures = []
        for path in (left, right):
            capture = cv2.VideoCapture(str(path))
            if not capture.isOpened():
                raise PerceptionError(f"cannot open the video {path}")
            self.captures.append(capture)
        self.index = 0
        """The index of the next pair."""

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        images = []
        for capture in self.captures:
            ok, bgr = capture.read()
            if not ok:
                raise PerceptionError(f"the videos end before pair {self.index}")
            images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        self.index += 1
        return images[0], images[1]

    def close(self) -> None:
        for capture in self.captures:
            capture.release()


class RosFrames:
    """Stereo pairs from two ROS image topics through crtk's ROS abstraction layer.

    Args:
        ral: ``crtk.ral("node_name")`` (it is spun here: ROS 2 delivers nothing before).
        left_topic, right_topic: the ``sensor_msgs/Image`` topics of the two eyes.
        image_type: the message class (default ``sensor_msgs.msg.Image``, imported here).
        timeout: how long (s) :meth:`frame` waits for a new pair.
        max_skew: the largest difference (s) between the two images' stamps in a pair.

    Raises:
        PerceptionError: no ``sensor_msgs`` (ROS is not sourced) and no ``image_type``.
    """

    def __init__(
        self,
        ral: Any,
        left_topic: str,
        right_topic: str,
        *,
        image_type: Any = None,
        timeout: float = 1.0,
        max_skew: float = 0.02,
    ) -> None:
        if image_type is None:
            try:
                image_type = importlib.import_module("sensor_msgs.msg").Image
            except ImportError as error:
                raise PerceptionError(
                    "ROS image topics need sensor_msgs (source a ROS workspace)"
                ) from error
        self.ral = ral
        self.timeout = float(timeout)
        self.max_skew = float(max_skew)
        self._latest: list[Any] = [None, None]
        self._used = -np.inf
        self._arrived = threading.Condition()
        for side, topic in enumerate((left_topic, right_topic)):
            ral.subscriber(topic, image_type, self._receiver(side), queue_size=1)
        ral.spin()

    def _receiver(self, side: int) -> Any:
        def receive(message: Any) -> None:
            with self._arrived:
                self._latest[side] = message
                self._arrived.notify_all()

        return receive

    def _stamp(self, message: Any) -> float:
        return float(self.ral.to_sec(message.header.stamp))

    def _pair(self) -> tuple[Any, Any] | None:
        left, right = self._latest
        if left is None or right is None:
            return None
        t_left, t_right = self._stamp(left), self._stamp(right)
        if min(t_left, t_right) <= self._used or abs(t_left - t_right) > self.max_skew:
            return None
        return left, right

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        with self._arrived:
            if not self._arrived.wait_for(self._pair, timeout=self.timeout):
                raise PerceptionError(
                    f"no new stereo pair (stamps within {self.max_skew:g} s) after "
                    f"{self.timeout:g} s"
                )
            left, right = self._pair()  # type: ignore[misc]
            self._used = max(self._stamp(left), self._stamp(right))
        return image_from_message(left), image_from_message(right)


_ENCODINGS = {"rgb8": (3, None), "bgr8": (3, cv2.COLOR_BGR2RGB), "rgba8": (4, cv2.COLOR_RGBA2RGB)}
_ENCODINGS |= {"bgra8": (4, cv2.COLOR_BGRA2RGB), "mono8": (1, cv2.COLOR_GRAY2RGB)}


def image_from_message(message: Any) -> np.ndarray:
    """A ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8 or mono8) as uint8 (H, W, 3) RGB.

    Raises:
        PerceptionError: another encoding, or data that does not fit its size.
    """
    encoding = str(message.encoding)
    if encoding not in _ENCODINGS:
        raise PerceptionError(f"image encoding {encoding!r} is not one of {sorted(_ENCODINGS)}")
    channels, conversion = _ENCODINGS[encoding]
    height, width, step = int(message.height), int(message.width), int(message.step)
    data = np.frombuffer(bytes(message.data), dtype=np.uint8)
    if step < width * channels or data.size != height * step:
        raise PerceptionError(
            f"a {width}x{height} {encoding} image needs {height} rows of at least "
            f"{width * channels} bytes, got {data.size} bytes with step {step}"
        )
    image = data.reshape(height, step)[:, : width * channels].reshape(height, width, channels)
    if conversion is None:
        return image.copy()
    return cv2.cvtColor(image, conversion)


class WorldFrames:
    """The simulated world's frames through ``folder`` (module docstring)."""

    def __init__(self, world: Any, folder: str | Path) -> None:
        self.world = world
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.reader = FolderFrames(self.folder, timeout=0.0)

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        write_pair(self.folder, self.reader.index, *self.world.frame())
        return self.reader.frame()


def _read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise PerceptionError(f"cannot read the image {path}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
