"""The control iteration's cost per stage (DESIGN.md §4 budget; issue 9): mean and max (ms) of
visibility, registered solve, J_d, J_O and control over a 40-step push in the simulated P1
world, on the default model phantom and on the reconstructed model (medic.bench's push).

    python benchmarks/control_iteration.py
"""

from __future__ import annotations

from medic.bench.control_iteration import MODELS, per_stage_ms, push


def main() -> None:
    print("| model | stage | mean ms | max ms |")
    print("|---|---|---|---|")
    for model_name in MODELS:
        assistant, records = push(model_name)
        for stage, t in per_stage_ms(records).items():
            print(f"| {model_name} | {stage} | {t.mean():.1f} | {t.max():.1f} |")
        fallbacks = sum(bool(r.fallbacks) for r in records)
        print(f"| {model_name} | steps (with a fallback) | {len(records)} ({fallbacks}) | |")


if __name__ == "__main__":
    main()
