"""The ``medic`` command line (DESIGN.md §1)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from medic.assist import add_arguments as add_assist_arguments
from medic.assist import run as run_assist
from medic.psm.replay import add_arguments as add_replay_arguments
from medic.psm.replay import run as run_replay


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``medic``; returns the process exit code."""
    parser = argparse.ArgumentParser(prog="medic", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="Algorithm 1 on the built-in P1 phantom")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    demo.add_argument("--seed", type=int, default=0, help="the world's seed")
    demo.add_argument("--rerun", type=Path, default=None, help="also record it to this .rrd")
    run = commands.add_parser("run", help="one trial of a scene file's method")
    run.add_argument("scene", type=Path, help="scene TOML (e.g. scenes/p1.toml)")
    run.add_argument("--out", type=Path, required=True, help="output folder")
    run.add_argument("--seed", type=int, default=0, help="the world's seed")
    run.add_argument("--rerun", type=Path, default=None, help="also record it to this .rrd")
    session = commands.add_parser("session", help="consecutive requests on one tissue")
    session.add_argument("scene", type=Path, help="scene TOML with [session] targets")
    session.add_argument("--requests", type=int, default=3, help="how many requests (K)")
    session.add_argument("--out", type=Path, default=Path("out/session"), help="output folder")
    session.add_argument("--seed", type=int, default=0, help="the world's seed")
    experiment = commands.add_parser(
        "experiment", help="the paper's Table I (aps) or II (servo), or the phantom family's"
    )
    experiment.add_argument("--table", choices=["aps", "servo", "family"], required=True)
    experiment.add_argument(
        "--seeds",
        default="1000:1010",
        help="the worlds' seeds, first:end (default: the reporting seeds; tune below 1000)",
    )
    experiment.add_argument("--out", type=Path, required=True, help="output folder (resumable)")
    experiment.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    experiment.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the trials as Ray tasks ('local' starts a local instance)",
    )
    experiment.add_argument(
        "--sweep",
        default=None,
        metavar="KEY=V1,V2",
        help="rows for each value of a [params] key, e.g. alpha=0.01,0.1,1",
    )
    experiment.add_argument("--quiet", action="store_true", help="no progress bar")
    bench = commands.add_parser("bench", help="every hot path next to its peers, one table")
    bench.add_argument(
        "--quick",
        action="store_true",
        help="built-in peers and Embree only; no Newton, CHOLMOD, control iteration, scaling",
    )
    bench.add_argument("--json", type=Path, default=None, help="also write the rows here")
    bench.add_argument("--repeats", type=int, default=5, help="timed calls per median")
    bench.add_argument(
        "--threads",
        type=_thread_counts,
        default=_thread_counts(f"1,{os.cpu_count() or 1}"),
        help="comma-separated thread counts, one child process each (default: 1 and all cores)",
    )
    assist = commands.add_parser(
        "assist", help="one request on a set-up given by files: dVRK, frames, calibrations"
    )
    add_assist_arguments(assist)
    replay = commands.add_parser(
        "replay", help="re-drive a SimulatedPSM from a PSM log and report divergence"
    )
    add_replay_arguments(replay)
    args = parser.parse_args(argv)

    if args.command == "demo":
        from medic.demo import run_demo

        run_demo(args.out, seed=args.seed, rerun=args.rerun)
    elif args.command == "run":
        from medic.demo import summary
        from medic.scene import load_scene
        from medic.trial import run_trial

        result = run_trial(load_scene(args.scene), seed=args.seed, out=args.out, rerun=args.rerun)
        print(summary(result))
    elif args.command == "session":
        from medic.demo import summary
        from medic.scene import load_scene
        from medic.trial import run_session

        results = run_session(
            load_scene(args.scene), requests=args.requests, seed=args.seed, out=args.out
        )
        for result in results:
            print(f"request {result['request']} (cut {result['cut_tets']} tets after it)")
            print(summary(result))
    elif args.command == "experiment":
        from medic.experiment import parse_seeds, parse_sweep, run_experiment

        run_experiment(
            args.table,
            parse_seeds(args.seeds),
            args.out,
            workers=args.workers,
            ray_address=args.ray,
            sweep=parse_sweep(args.sweep),
            progress=not args.quiet,
        )
    elif args.command == "bench":
        from medic.bench import write_bench

        write_bench(
            quick=args.quick, repeats=args.repeats, json_path=args.json, threads=args.threads
        )
    elif args.command == "assist":
        return run_assist(args)
    elif args.command == "replay":
        return run_replay(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())


def _thread_counts(text: str) -> list[int]:
    """ "1,2" → [1, 2]: distinct positive thread counts, in the order given."""
    try:
        counts = list(dict.fromkeys(int(part) for part in text.split(",")))
    except ValueError:
        raise argparse.ArgumentTypeError(f"thread counts must be integers, got {text!r}") from None
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"thread counts must be ≥ 1, got {text!r}")
    return counts
