"""The ``medic`` command line (DESIGN.md §1)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from medic.psm.replay import add_arguments as add_replay_arguments
from medic.psm.replay import run as run_replay


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``medic``; returns the process exit code."""
    parser = argparse.ArgumentParser(prog="medic", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser(
        "demo", help="push the built-in groove phantom with the tissue model (preview)"
    )
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    replay = commands.add_parser(
        "replay", help="re-drive a SimulatedPSM from a PSM log and report divergence"
    )
    add_replay_arguments(replay)
    args = parser.parse_args(argv)

    if args.command == "demo":
        from medic.demo import run_demo

        run_demo(args.out)
    elif args.command == "replay":
        return run_replay(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
