"""docs/: the experiments page is what its generator writes from the committed result files."""

import importlib.util
import json
import re
from pathlib import Path

DOCS = Path(__file__).parents[1] / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location("make_experiments", DOCS / "make_experiments.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_experiments_page_is_generated_from_the_committed_results():
    assert (DOCS / "experiments.md").read_text() == _generator().page()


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
