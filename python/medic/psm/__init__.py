"""The PSM command stream (DESIGN.md §5): crtk-style arm interface, simulated arm,
dVRK adapter, safety limits, recording and replay.

Poses are 4×4 numpy arrays in metres named by their frames (``base_from_tip``,
``base_from_world``); every component that waits takes an injectable clock.
"""

from __future__ import annotations

import importlib
from typing import Any

from medic.psm.clock import Clock, MonotonicClock, VirtualClock
from medic.psm.dvrk import DvrkMoveHandle, DvrkPSM
from medic.psm.limits import SafetyLimits, Violation
from medic.psm.pose import (
    as_pose,
    import_kdl,
    interpolate_rotation,
    invert_pose,
    make_pose,
    pose_from_kdl,
    pose_to_kdl,
    rotation_angle,
)
from medic.psm.protocol import PSM, MoveHandle
from medic.psm.recorder import Recorder, RecordLog, read_log
from medic.psm.simulated import SimulatedMoveHandle, SimulatedPSM
from medic.psm.stream import CommandStream

__all__ = [
    "PSM",
    "Clock",
    "CommandStream",
    "DvrkMoveHandle",
    "DvrkPSM",
    "MonotonicClock",
    "MoveHandle",
    "RecordLog",
    "Recorder",
    "ReplayReport",
    "SafetyLimits",
    "SimulatedMoveHandle",
    "SimulatedPSM",
    "Violation",
    "VirtualClock",
    "as_pose",
    "import_kdl",
    "interpolate_rotation",
    "invert_pose",
    "make_pose",
    "pose_from_kdl",
    "pose_to_kdl",
    "read_log",
    "replay_log",
    "rotation_angle",
]


def __getattr__(name: str) -> Any:
    # replay is imported on first use so that `python -m medic.psm.replay` runs it fresh
    if name in ("replay_log", "ReplayReport"):
        return getattr(importlib.import_module("medic.psm.replay"), name)
    raise AttributeError(f"module 'medic.psm' has no attribute {name!r}")
