"""``medic experiment`` (medic.experiment): paired seeds, the summary's statistics against a
hand computation, identical table.json across worker counts, Ray and resumption, crashed
trials kept."""

import json
import os

import numpy as np
import pytest

import medic
from medic.cli import main
from medic.experiment import (
    REPORTING_SEEDS,
    TrialSpec,
    parse_seeds,
    parse_sweep,
    run_experiment,
    run_spec,
    summarise,
    trial_scene,
    trial_specs,
)

SHORT = ("steps", [2])  # two control steps per trial: the machinery, not the physics


def test_trial_specs_pair_rows_on_seeds_and_sweep():
    specs = trial_specs("servo", range(3), ("alpha", [0.1, 1.0]))
    assert len(specs) == 2 * 9 * 3
    assert {s.seed for s in specs} == {0, 1, 2}
    assert specs[0].row == "P1 medic alpha=0.1"
    assert parse_sweep("alpha=0.01,0.1,1") == ("alpha", [0.01, 0.1, 1])
    for bad in ["alpha", "=1", "alpha=x"]:
        with pytest.raises(medic.ParameterError):
            parse_sweep(bad)
    with pytest.raises(medic.ParameterError):
        trial_specs("nope", range(3))
    with pytest.raises(medic.ParameterError, match=">= 2 seeds"):
        trial_specs("aps", range(1000, 1001))


def test_seeds_parse_as_half_open_ranges_and_default_to_the_reporting_seeds():
    assert parse_seeds("1000:1010") == range(1000, 1010) == REPORTING_SEEDS
    for bad in ["1000", "10:5", "-1:3", "a:b", "5:5"]:
        with pytest.raises(medic.ParameterError, match="--seeds"):
            parse_seeds(bad)


def test_summary_statistics_match_a_hand_computation():
    rho = {"medic": [1.8, 1.6, 1.2, 1.9], "no-aps": [1.2, 1.3, 1.0, float("nan")]}
    results = []
    for method, values in rho.items():
        for seed, r in enumerate(values):
            spec = TrialSpec("p1", method, seed)
            valid = np.isfinite(r)
            results.append(
                {
                    "row": spec.row,
                    "seed": seed,
                    "phantom": "p1",
                    "method": method,
                    "overrides": (),
                    "rho": r if valid else None,
                    "valid": bool(valid),
                    "success": bool(valid and r > 1.25),
                    "status": "stalled",
                    "crashed": False,
                }
            )
    summary = summarise("aps", results)
    rows = {r["row"]: r for r in summary["rows"]}
    ours, theirs = rows["P1 medic"], rows["P1 no-aps"]
    assert ours["rho_mean"] == pytest.approx(1.625) and ours["success_rate"] == 0.75
    # 3 of 4 and 1 of 3 valid trials above 1.25: neither method reaches 80 % on P1.
    assert summary["methods"]["medic"] == {
        "trials": 4,
        "successes": 3,
        "success_rate": 0.75,
        "phantoms": 1,
        "at_80": 0,
    }
    assert summary["methods"]["no-aps"]["successes"] == 1
    assert theirs["n"] == 3 and theirs["invalid"] == 1
    d = np.array([1.2 - 1.8, 1.3 - 1.6, 1.0 - 1.2])
    half = 4.303 * d.std(ddof=1) / np.sqrt(3)  # t(0.975, 2)
    paired = theirs["paired_difference"]
    assert paired["mean"] == pytest.approx(d.mean())
    assert paired["ci95"] == pytest.approx([d.mean() - half, d.mean() + half])


def test_table_json_is_identical_across_workers_ray_and_resumption(tmp_path, capsys):
    one = run_experiment("aps", range(2), tmp_path / "one", workers=1, sweep=SHORT, progress=False)
    two = run_experiment("aps", range(2), tmp_path / "two", workers=2, sweep=SHORT, progress=False)
    ray = run_experiment(
        "aps", range(2), tmp_path / "ray", ray_address="local", sweep=SHORT, progress=False
    )
    files = [(tmp_path / d / "table.json").read_bytes() for d in ("one", "two", "ray")]
    assert files[0] == files[1] == files[2]
    assert one == two == ray
    assert all(r["n"] == 2 and not r["crashed"] for r in one["rows"])
    # Resume: a deleted trial is rerun, the others are read back; the table is unchanged.
    trials = sorted((tmp_path / "one" / "trials").iterdir())
    trials[0].unlink()
    assert (
        run_experiment("aps", range(2), tmp_path / "one", workers=1, sweep=SHORT, progress=False)
        == one
    )
    for name in ["table.md", "rho.png"]:
        assert (tmp_path / "one" / name).stat().st_size > 0
    stamp = json.loads((tmp_path / "two" / "run.json").read_text())
    assert stamp["command"] == "medic experiment --table aps --seeds 0:2 --sweep steps=2"
    assert stamp["machine"]["cpus"] == os.cpu_count()
    medic_time = stamp["methods"]["medic"]
    assert (
        0.0
        < medic_time["seconds_per_step"]
        < medic_time["trial_seconds"]
        <= stamp["elapsed_seconds"] * 2
    )
    assert "| medic steps=2 | P1 | 2 |" in capsys.readouterr().out


def test_a_crashed_trial_is_reported_not_dropped(tmp_path):
    # A sweep value the scene refuses makes every trial of the row crash with its error.
    summary = run_experiment(
        "aps", range(2), tmp_path, workers=1, sweep=("kp", [-1.0]), progress=False
    )
    for row in summary["rows"]:
        assert row["n"] == 0 and len(row["crashed"]) == 2
        assert "SceneError" in row["crashed"][0]["error"]
    saved = json.loads((tmp_path / "table.json").read_text())
    assert saved == summary


def test_cli_runs_an_experiment(tmp_path, capsys):
    assert (
        main(
            [
                "experiment",
                "--table",
                "aps",
                "--seeds",
                "1000:1002",
                "--out",
                str(tmp_path),
                "--workers",
                "1",
                "--sweep",
                "steps=1",
                "--quiet",
            ]
        )
        == 0
    )
    assert "Success" in capsys.readouterr().out


def test_the_family_table_runs_every_member_with_the_baselines_on_fewer_seeds():
    specs = trial_specs("family", range(1000, 1010))
    members = {s.phantom for s in specs}
    assert len(members) == 23 and "angle-40" in members and "lobes-60" in members
    for member in members:
        seeds = {
            m: [s.seed for s in specs if s.phantom == member and s.method == m]
            for m in ("medic", "no-aps", "hinge")
        }
        assert seeds["medic"] == list(range(1000, 1010))
        assert seeds["no-aps"] == seeds["hinge"] == list(range(1000, 1005))
    assert trial_scene("lobes-60").phantom.kind == "file"
    assert trial_scene("p2").phantom.angle_deg == 65.0


@pytest.mark.parametrize("member", ["lobes-60", "walls-30-10"])
def test_a_family_trial_on_a_mesh_file_runs_through(member):
    result = run_spec(TrialSpec(member, "medic", 1000, (("steps", 2),)))
    assert not result["crashed"], result.get("error")
    assert result["valid"] and result["steps"] == 2
