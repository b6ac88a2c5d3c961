"""The ``medic`` command line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from medic.cli import main


def test_run_writes_the_result_and_figures(tmp_path, capsys):
    scene = tmp_path / "short.toml"
    text = (Path(__file__).parents[1] / "scenes" / "p1.toml").read_text()
    scene.write_text(text.replace("steps = 40", "steps = 3"))
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--seed", "1"]) == 0
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    for key in [
        "rho",
        "success",
        "valid",
        "method",
        "assist_point",
        "assist_face",
        "steps",
        "wedge_deg_initial",
        "wedge_deg_final",
        "timings_ms",
        "converged",
        "events",
    ]:
        assert key in result
    assert result["method"] == "medic" and result["seed"] == 1 and result["steps"] == 3
    assert result["valid"] and np.isfinite(result["rho"])
    assert result["rho"] == result["marker_pixels_final"] / result["marker_pixels_initial"]
    totals = [r["timings_ms"]["total"] for r in result["records"]]
    assert result["step_ms"]["mean"] == pytest.approx(np.mean(totals))
    assert result["step_ms"]["p95"] == pytest.approx(np.percentile(totals, 95))
    assert result["events"][0]["kind"] == "contact"
    for name in ["before.png", "after.png", "aps_heatmap.png", "curves.png", "psm.jsonl"]:
        assert (tmp_path / "out" / name).stat().st_size > 0
    printed = capsys.readouterr().out
    assert "rho =" in printed and "per step, perception included: mean" in printed


def test_unknown_command_exits_with_usage(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["frobnicate"])
    assert exit_info.value.code == 2


def test_replay_is_wired_into_the_cli(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing.jsonl")]) == 2
    assert "medic replay" in capsys.readouterr().err


def test_the_teleop_example_runs_against_the_simulated_world():
    example = Path(__file__).parents[1] / "examples" / "teleop_loop.py"
    assert len(example.read_text().splitlines()) <= 40
    done = subprocess.run(
        [sys.executable, str(example), "--steps", "2"], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert "final status: out of steps" in done.stdout or "final status: stalled" in done.stdout


def test_session_runs_consecutive_requests_with_cuts(tmp_path, capsys):
    scene = tmp_path / "short.toml"
    text = (Path(__file__).parents[1] / "scenes" / "p1.toml").read_text()
    scene.write_text(text.replace("steps = 40", "steps = 3"))
    out = tmp_path / "session"
    assert main(["session", str(scene), "--requests", "3", "--out", str(out)]) == 0
    results = json.loads((out / "session.json").read_text())
    assert [r["request"] for r in results] == [1, 2, 3]
    for k, r in enumerate(results, start=1):
        assert r["cut_tets"] > 0
        assert (out / f"request_{k}" / "result.json").exists()
        assert r["events"][0]["kind"] == "contact"
    # Each request's target is a third of P1's crease: its own reconstruction and APS choice.
    assert len({tuple(r["assist_point"]) for r in results}) == 3
    assert "request 3" in capsys.readouterr().out
