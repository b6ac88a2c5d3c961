"""Rerun recordings of a run (``--rerun FILE.rrd`` on ``medic run``, ``medic demo`` and
``medic assist``; rerun-sdk, the ``rerun`` extra). Open one with ``rerun FILE.rrd``.

Entities (world frame, metres; timeline ``frame``, one per stereo pair the loop uses):

* ``camera/left``: the rectified left image, with ``camera/left/tissue`` and
  ``camera/left/marker``, the tissue and marker masks carried into it;
* ``world/cloud``: the frame's downsampled point cloud (registration's input);
* ``world/tissue``: the registered model's surface;
* ``world/aps``: the APS score on the surface at the request (one colour per face, grey where a
  face was excluded), and ``world/target``, the dissection line;
* ``world/tool/tip``: the end effector (the model's coupled point), and ``world/tool/path``,
  its path so far;
* ``curves/error_rms`` and ``curves/wedge_deg``: the servoing error and the mean wedge angle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from medic.perception import segment_marker

__all__ = ["ENTITIES", "RerunRecording"]

ENTITIES = (
    "camera/left",
    "camera/left/tissue",
    "camera/left/marker",
    "world/cloud",
    "world/tissue",
    "world/aps",
    "world/target",
    "world/tool/tip",
    "world/tool/path",
    "curves/error_rms",
    "curves/wedge_deg",
)
"""Every entity a run's recording holds."""


class RerunRecording:
    """A ``.rrd`` file that :meth:`frame` adds one stereo pair of a run to.

    Raises:
        ImportError: rerun-sdk is not installed (``pip install "medic[rerun]"``).
    """

    def __init__(self, path: str | Path, *, application: str = "medic") -> None:
        try:
            import rerun
        except ImportError as error:
            raise ImportError('--rerun needs rerun-sdk: pip install "medic[rerun]"') from error
        self.rr = rerun
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.stream = rerun.RecordingStream(application)
        self.stream.save(str(self.path))
        self.index = 0
        """The ``frame`` time of the next pair."""
        self.tip_path: list[np.ndarray] = []

    def request(self, assistant: Any) -> None:
        """The request's APS scores on the surface and the target line (static)."""
        rr = self.rr
        faces = assistant.simulator.mesh.surface_faces
        scores = np.asarray(assistant.selection.scores, dtype=np.float64)
        colours = np.full((len(faces), 3), 128, dtype=np.uint8)
        finite = np.isfinite(scores)
        if finite.any():
            from matplotlib import colormaps

            span = np.ptp(scores[finite]) or 1.0
            values = (scores[finite] - scores[finite].min()) / span
            colours[finite] = (colormaps["viridis"](values)[:, :3] * 255).astype(np.uint8)
        corners = assistant.x0[faces].reshape(-1, 3)
        self.stream.log(
            "world/aps",
            rr.Mesh3D(
                vertex_positions=corners,
                triangle_indices=np.arange(len(corners)).reshape(-1, 3),
                vertex_colors=np.repeat(colours, 3, axis=0),
            ),
            static=True,
        )
        ends = assistant.dissection.points(assistant.x0)
        self.stream.log("world/target", rr.LineStrips3D([ends]), static=True)

    def frame(self, assistant: Any, left: np.ndarray, right: np.ndarray) -> None:
        """One stereo pair and the loop's state after it (the last step record's curves)."""
        rr, stream = self.rr, self.stream
        stream.set_time("frame", sequence=self.index)
        self.index += 1
        stereo = assistant.stereo
        rectified, _ = stereo.rectify(left, right)
        stream.log("camera/left", rr.Image(rectified))
        for name, mask in (
            ("tissue", assistant.segmenter.tissue(left)),
            ("marker", segment_marker(left)),
        ):
            stream.log(
                f"camera/left/{name}",
                rr.SegmentationImage(stereo.rectify_mask(mask).astype(np.uint8)),
            )
        if assistant.cloud is not None:
            stream.log("world/cloud", rr.Points3D(assistant.cloud))
        faces = assistant.simulator.mesh.surface_faces
        stream.log("world/tissue", rr.Mesh3D(vertex_positions=assistant.x, triangle_indices=faces))
        if assistant.records:  # in contact: the model's end effector is defined
            tip = assistant.model_position()
            self.tip_path.append(tip)
            stream.log("world/tool/tip", rr.Points3D([tip]))
            stream.log("world/tool/path", rr.LineStrips3D([np.array(self.tip_path)]))
        record = assistant.records[-1] if assistant.records else None
        if record is not None and record.error_rms is not None:
            stream.log("curves/error_rms", rr.Scalars(record.error_rms))
        if record is not None and record.wedge_mean_deg is not None:
            stream.log("curves/wedge_deg", rr.Scalars(record.wedge_mean_deg))

    def close(self) -> None:
        """Writes out what is buffered."""
        self.stream.flush()
