"""The ``medic`` command line."""

import json

import numpy as np
import pytest

from medic.cli import main
from medic.mesh import load


def test_demo_writes_an_honest_preview(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "PREVIEW" in printed
    summary = json.loads((tmp_path / "summary.json").read_text())
    steps = summary["steps"]
    assert [s["step"] for s in steps] == [1, 2, 3, 4, 5]
    assert all(s["converged"] and s["residual"] <= 1e-10 for s in steps)
    assert all(s["inverted_tets"] == 0 for s in steps)
    # Pulling the wall away from the crease opens the groove, monotonically.
    openings = [summary["initial_opening_deg"]] + [s["opening_deg"] for s in steps]
    assert summary["initial_opening_deg"] == pytest.approx(45.0, abs=1e-9)
    assert np.all(np.diff(openings) > 0)
    pushed = load(tmp_path / "pushed.vtu")
    assert pushed.n_vertices == summary["mesh"]["vertices"]


def test_unknown_command_exits_with_usage(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["frobnicate"])
    assert exit_info.value.code == 2


def test_replay_is_wired_into_the_cli(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing.jsonl")]) == 2
    assert "medic replay" in capsys.readouterr().err
