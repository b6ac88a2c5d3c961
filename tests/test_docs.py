"""docs/: the experiments and performance pages are what their generators write from the
committed result files, and those files are stamped."""

import importlib.util
import json
import re
from pathlib import Path

DOCS = Path(__file__).parents[1] / "docs"


def _generator(name: str):
    spec = importlib.util.spec_from_file_location(name, DOCS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_experiments_page_is_generated_from_the_committed_results():
    assert (DOCS / "experiments.md").read_text() == _generator("make_experiments").page()


def test_the_performance_page_is_generated_from_the_committed_bench_run():
    assert (DOCS / "performance.md").read_text() == _generator("make_performance").page()
    record = json.loads((DOCS / "results" / "bench" / "bench.json").read_text())
    assert record["command"].startswith("medic bench --repeats")  # the full run, not --quick
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?", record["commit"]), record["commit"]
    threads = {r["threads"] for r in record["rows"]}
    assert threads == {1, record["machine"]["cpus"]}
    for r in record["rows"]:
        if r["peer"] is not None and r["threads"] == 1:
            assert r["equal_threads"], r["what"]


def test_every_committed_result_is_stamped_and_on_the_reporting_seeds():
    tables = sorted((DOCS / "results").glob("*/table.json"))
    assert {t.parent.name for t in tables} == {"aps", "servo", "family"}
    for table in tables:
        run = json.loads((table.parent / "run.json").read_text())
        assert run["command"].startswith(f"medic experiment --table {table.parent.name} ")
        assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?", run["commit"]), run["commit"]
        assert run["date"] and run["machine"]["cpus"] >= 1
        rows = json.loads(table.read_text())["rows"]
        seeds = {int(seed) for row in rows for seed in row["rho_by_seed"]}
        assert min(seeds) >= 1000, f"{table} reports tuning seeds"
