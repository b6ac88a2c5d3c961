"""One thread count's share of ``medic bench`` (:func:`medic.bench.bench_at_threads` starts it
with the thread counts set): ``python -m medic.bench --out FILE [--quick] [--extended]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from medic.bench import run_bench

parser = argparse.ArgumentParser(prog="python -m medic.bench")
parser.add_argument("--out", type=Path, required=True, help="the rows' JSON file")
parser.add_argument("--repeats", type=int, default=5)
parser.add_argument("--quick", action="store_true")
parser.add_argument("--extended", action="store_true", help="the control iteration and scaling")
args = parser.parse_args()
rows, scaling = run_bench(
    quick=args.quick,
    repeats=args.repeats,
    extended=args.extended,
    progress=lambda s: print(f"  timing {s}", file=sys.stderr),
)
record = {"rows": [r.to_dict() for r in rows], "scaling": [r.to_dict() for r in scaling]}
args.out.write_text(json.dumps(record))
