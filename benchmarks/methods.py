"""ρ of the full method and the baselines on P1–P3 (issue 9): paired seeds, mean ± std, the
paired difference with its 95 % t-interval. Prints a Markdown table; ``--json FILE`` keeps the
per-trial results.

    python benchmarks/methods.py --seeds 5
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from scipy import stats

from medic.demo import builtin_scene
from medic.trial import run_trial

ROWS = [
    ("p1", "medic"),
    ("p1", "hinge"),
    ("p1", "no-aps"),
    ("p2", "medic"),
    ("p2", "hinge"),
    ("p3", "medic"),
    ("p3", "hinge"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    results = {}
    for phantom, method in ROWS:
        scene = builtin_scene(phantom).with_overrides({"method.name": method})
        for seed in range(args.seeds):
            start = time.perf_counter()
            r = run_trial(scene, seed=seed)
            r.pop("records")
            results[(phantom, method, seed)] = r
            print(
                f"{phantom} {method} seed {seed}: rho {r['rho']:.3f} {r['status']} "
                f"steps {r['steps']} ({time.perf_counter() - start:.0f} s)",
                file=sys.stderr,
            )
    print("| phantom | method | n | ρ mean ± std | success | ρ − ρ(medic), 95 % CI |")
    print("|---|---|---|---|---|---|")
    for phantom, method in ROWS:
        rows = [results[(phantom, method, s)] for s in range(args.seeds)]
        valid = [r for r in rows if r["valid"]]
        rho = np.array([r["rho"] for r in valid])
        success = np.mean([r["success"] for r in valid]) if valid else float("nan")
        paired = ""
        if method != "medic":
            ours = [results[(phantom, "medic", s)] for s in range(args.seeds)]
            d = np.array(
                [
                    o["rho"] - r["rho"]
                    for o, r in zip(ours, rows, strict=True)
                    if o["valid"] and r["valid"]
                ]
            )
            half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
            paired = f"{-d.mean():+.3f} [{-d.mean() - half:+.3f}, {-d.mean() + half:+.3f}]"
        print(
            f"| {phantom.upper()} | {method} | {len(valid)} | {rho.mean():.3f} ± "
            f"{rho.std(ddof=1):.3f} | {success:.0%} | {paired} |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                [{"phantom": k[0], "method": k[1], "seed": k[2], **v} for k, v in results.items()],
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
