"""Replay a PSM log into a :class:`medic.psm.SimulatedPSM` and report how far it diverges.

The log's commands (``servo_cp``, ``move_cp``, ``hold``) are re-sent at their recorded times on a
:class:`medic.psm.VirtualClock`; at each recorded measurement the simulated arm's ``measured_cp``
is compared with the logged one (position error in m, rotation error in rad). The arm starts at
the log's first ``sync`` pose and, unless overridden, uses the simulated-arm parameters the log
recorded (a log from a real arm replays against an ideal arm: the divergence is its tracking).

Command line: ``python -m medic.psm.replay LOG`` (``medic replay LOG``); exit code 0 when the
divergence is within ``--tolerance``, 1 when it is not, 2 when the log cannot be read.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from medic._core import MedicError, ParameterError, RobotError
from medic.psm.clock import VirtualClock
from medic.psm.pose import as_pose, rotation_angle
from medic.psm.recorder import RecordLog, read_log
from medic.psm.simulated import SimulatedPSM

__all__ = ["ReplayReport", "add_arguments", "main", "replay_log", "run"]

_SIM_KEYS = (
    "tick",
    "latency",
    "tracking_gain",
    "tracking_offset",
    "max_servo_step",
    "move_speed",
    "move_angular_speed",
)


@dataclass
class ReplayReport:
    """Outcome of a replay; lengths in m, angles in rad, times in s on the log's clock."""

    records: int
    commands: int
    measurements: int
    refusals: int
    truncated: bool
    tolerance: float
    max_position_divergence: float = 0.0
    mean_position_divergence: float = 0.0
    max_rotation_divergence: float = 0.0
    worst_seq: int | None = None
    worst_t: float | None = None
    errors: list[str] = field(default_factory=list)
    """Commands the simulated arm rejected (e.g. a setpoint not reachable in one tick)."""
    arm: dict[str, Any] = field(default_factory=dict)
    """The simulated arm's parameters used."""

    @property
    def diverged(self) -> bool:
        """True when the position divergence exceeds the tolerance or a command was rejected."""
        return self.max_position_divergence > self.tolerance or bool(self.errors)

    def format(self) -> str:
        """A short human-readable table."""
        worst = (
            "-" if self.worst_seq is None else f"seq {self.worst_seq} at t = {self.worst_t:.4f} s"
        )
        lines = [
            f"records         {self.records}" + ("  (partial last line dropped)" * self.truncated),
            f"commands        {self.commands}",
            f"measurements    {self.measurements}",
            f"refusals        {self.refusals}",
            f"max |Δp|        {self.max_position_divergence * 1e3:.6f} mm  ({worst})",
            f"mean |Δp|       {self.mean_position_divergence * 1e3:.6f} mm",
            f"max |ΔR|        {math.degrees(self.max_rotation_divergence):.6f} deg",
            f"rejected        {len(self.errors)}",
            f"verdict         {'DIVERGED' if self.diverged else 'ok'} "
            f"(tolerance {self.tolerance * 1e3:g} mm)",
        ]
        lines += [f"  rejected: {e}" for e in self.errors[:10]]
        return "\n".join(lines)


def replay_log(
    log: str | os.PathLike[str] | RecordLog,
    *,
    tolerance: float = 1e-6,
    tick: float | None = None,
    latency: float | None = None,
    tracking_gain: float | None = None,
) -> ReplayReport:
    """Re-drive a fresh :class:`SimulatedPSM` from ``log`` (a path or a :class:`RecordLog`).

    ``tick``, ``latency`` and ``tracking_gain`` override the arm parameters recorded in the log.
    Raises ParameterError for an unreadable log or bad overrides.
    """
    records = log if isinstance(log, RecordLog) else read_log(log)
    if not records.records:
        raise ParameterError("the log has no complete records")
    params = _arm_parameters(records)
    for name, value in (("tick", tick), ("latency", latency), ("tracking_gain", tracking_gain)):
        if value is not None:
            params[name] = float(value)
    clock = VirtualClock(start=float(records[0]["t"]))
    psm = SimulatedPSM(base_from_tip=_initial_pose(records), clock=clock, **params)
    report = ReplayReport(
        records=len(records),
        commands=0,
        measurements=0,
        refusals=len(records.of_kind("refusal")),
        truncated=records.truncated,
        tolerance=float(tolerance),
        arm=psm.describe(),
    )
    total = 0.0
    for record in records:
        clock.advance_to(float(record["t"]))
        kind = record.get("kind")
        if kind == "command":
            report.commands += 1
            try:
                _send(psm, record)
            except (RobotError, ParameterError) as exc:
                report.errors.append(f"seq {record.get('seq')}: {exc}")
        elif kind == "measurement":
            logged = as_pose(record["pose"], f"measurement seq {record.get('seq')}")
            simulated = psm.measured_cp()
            error = float(np.linalg.norm(simulated[:3, 3] - logged[:3, 3]))
            angle = rotation_angle(logged[:3, :3].T @ simulated[:3, :3])
            report.measurements += 1
            total += error
            report.max_rotation_divergence = max(report.max_rotation_divergence, angle)
            if report.worst_seq is None or error > report.max_position_divergence:
                report.max_position_divergence = error
                report.worst_seq = record.get("seq")
                report.worst_t = float(record["t"])
    if report.measurements:
        report.mean_position_divergence = total / report.measurements
    return report


def _send(psm: SimulatedPSM, record: dict[str, Any]) -> None:
    op = record.get("op")
    if op == "servo_cp":
        psm.servo_cp(record["pose"])
    elif op == "move_cp":
        psm.move_cp(record["pose"])
    elif op == "hold":
        psm.hold()
    else:
        raise ParameterError(f"unknown command op {op!r}")


def _arm_parameters(records: RecordLog) -> dict[str, Any]:
    for record in records.of_kind("config"):
        description = record.get("psm") or {}
        if description.get("type") == "SimulatedPSM":
            return {k: description[k] for k in _SIM_KEYS if k in description}
    return {}


def _initial_pose(records: RecordLog) -> np.ndarray:
    for record in records:
        if record.get("kind") == "sync" or (record.get("kind") == "command" and "pose" in record):
            return as_pose(record["pose"], f"record seq {record.get('seq')}")
    return np.eye(4)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``replay`` arguments (LOG and the overrides) to ``parser``; returns it."""
    parser.add_argument("log", help="JSON-lines log written by medic.psm.Recorder")
    parser.add_argument(
        "--tolerance", type=float, default=1e-6, help="position divergence allowed (m)"
    )
    parser.add_argument("--tick", type=float, help="override the simulated arm's tick (s)")
    parser.add_argument("--latency", type=float, help="override the command latency (s)")
    parser.add_argument("--tracking-gain", type=float, help="override the tracking gain (0, 1]")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    return parser


def run(args: argparse.Namespace) -> int:
    """Run a replay from parsed arguments, print the report; returns the exit code."""
    try:
        report = replay_log(
            args.log,
            tolerance=args.tolerance,
            tick=args.tick,
            latency=args.latency,
            tracking_gain=args.tracking_gain,
        )
    except (OSError, MedicError) as exc:
        print(f"medic replay: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({**asdict(report), "diverged": report.diverged}, indent=2))
    else:
        print(report.format())
    return 1 if report.diverged else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``medic replay LOG [options]``; returns the exit code."""
    parser = argparse.ArgumentParser(prog="medic replay", description=__doc__.split("\n\n")[0])
    return run(add_arguments(parser).parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
