"""medic bench: the rows, the growth-exponent fit, the quick run end to end through
the CLI, and that the built-in peers do the same work as the paths they are timed against."""

import json

import numpy as np
import pytest

import medic
from medic.bench import Row, Timing, format_claims, format_scaling, growth_exponent
from medic.bench.case import default_model
from medic.bench.claims import CLAIMS, verdicts
from medic.bench.peers import Embree, camera_rays, naive_candidate_jacobian
from medic.bench.stages import VISIBILITY_STRIDE
from medic.bench.table import STAGES
from medic.cli import main


def test_growth_exponent_recovers_a_power_law():
    sizes = np.array([1e3, 4e3, 16e3, 64e3])
    assert growth_exponent(sizes, 3.0 * sizes**1.5) == pytest.approx(1.5, abs=1e-12)
    assert growth_exponent(sizes[:2], 0.1 * sizes[:2]) == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(ValueError, match="two sizes"):
        growth_exponent([1e3], [1.0])


def ms(median, low=None, high=None):
    return Timing(median, median if low is None else low, median if high is None else high)


def test_timings_rows_ratio_and_stage_names():
    assert Timing.of([0.003, 0.001, 0.002]) == Timing(2.0, 1.0, 3.0)
    assert Timing.of([0.001, 0.001, 0.004], "mean") == Timing(2.0, 1.0, 4.0, "mean")
    with pytest.raises(ValueError, match="at least one"):
        Timing.of([])
    with pytest.raises(ValueError, match="statistic"):
        Timing.of([0.001], "max")
    row = Row("aps", "m", "all", ms(2.0, 1.5, 3.0), "naive", ms(10.0), tets=10, threads=2)
    assert row.ratio == 5.0 and row.equal_threads
    assert Row("registration", "m", "step", ms(2.0)).ratio is None
    record = row.to_dict()
    assert record["ours_range_ms"] == [1.5, 3.0] and record["peer_ms"] == 10.0
    assert Row.from_dict(record) == row
    amortized = Row("jacobian", "m", "push", Timing(3.0, 1.0, 9.0, "mean"))
    assert Row.from_dict(amortized.to_dict()) == amortized
    assert not Row(
        "solve", "m", "x", ms(1.0), "p", ms(1.0), threads=2, peer_threads=1
    ).equal_threads
    with pytest.raises(ValueError, match="stage must be one of"):
        Row("factorization", "m", "x", ms(1.0))


def test_scaling_table_prints_the_fitted_exponent():
    rows = [
        Row("solve", "block", "step", ms(float(n) ** 2 / 1e6), tets=n) for n in (1000, 4000, 16000)
    ]
    table = format_scaling(rows)
    assert "| solve: step, 1 thread(s) |" in table and table.rstrip().endswith("| 2.00 |")


def test_quick_bench_writes_every_stage_with_its_peer_at_each_thread_count(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--repeats", "1", "--threads", "1,2", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["command"].startswith("medic bench --quick") and record["machine"]["cpus"] > 0
    assert record["build"] == {"debug_assertions": medic._core.DEBUG_ASSERTIONS}
    rows = record["rows"]
    stages = {r["stage"] for r in rows}
    assert stages == set(STAGES) - {"control_iteration"}  # that one needs the full run
    by_work: dict[tuple[str, str], set[int]] = {}
    for r in rows:
        by_work.setdefault((r["stage"], r["what"]), set()).add(r["threads"])
        low, high = r["ours_range_ms"]
        assert 0 < low <= r["ours_ms"] <= high and np.isfinite(high)
        if r["peer"] is not None:
            assert r["equal_threads"]
            assert r["ratio"] == pytest.approx(r["peer_ms"] / r["ours_ms"])
    assert all(threads == {1, 2} for threads in by_work.values())
    peers = {r["stage"]: r["peer"] for r in rows if r["peer"]}
    assert peers["jacobian"].startswith("finite differences")
    assert peers["aps"].startswith("naive")
    assert peers["exposure"] == "NumPy"
    assert peers["raycast"] == peers["visibility"] == "Embree"


def test_claims_are_judged_at_equal_threads_only():
    factor = CLAIMS[1]
    rows = [
        Row("jacobian", "m", factor.what, ms(5.0, 4.0, 6.0), "CHOLMOD", ms(5.5, 5.0, 7.0)),
        Row("jacobian", "m", factor.what, ms(5.0), "CHOLMOD", ms(3.0), threads=2),
        Row("solve", "m", "XPBD iteration", ms(1.0), "Newton", ms(2.0), threads=2, peer_threads=1),
    ]
    found = verdicts(rows)
    assert [(v.row.threads, v.holds) for v in found] == [(1, True), (2, False)]
    assert found[0].low == pytest.approx(5.0 / 6.0) and found[0].high == pytest.approx(7.0 / 4.0)
    table = format_claims(rows)
    assert "| 1 | 1.10 (0.83–1.75) | ≥ 0.83 | yes |" in table
    assert "| 2 | 0.60 (0.60–0.60) | ≥ 0.83 | no |" in table
    assert "| XPBD iteration faster than Newton's | — | — | not measured |" in table


@pytest.fixture(scope="module")
def case():
    return default_model()


def test_naive_aps_peer_gives_the_selection_jacobians(case):
    """The naive per-candidate refactorization computes what APS computes from one
    factorization: the candidates' J_avg agree to 1e-5 relative, the accuracy of the peer's
    J_d (CG on a fresh single-precision factor to a relative residual of 1e-6; APS itself is
    checked against direct solves to 1e-8 in test_aps.py)."""
    rest = case.mesh.vertices
    objective = case.objective()
    sim = medic.Simulator(case.mesh, case.fixed)
    visible = np.ones(len(case.mesh.surface_faces), dtype=bool)
    selection = medic.select_assistance_position(sim, rest, objective, visible)
    rows = objective.average_jacobian(rest)
    reference = medic.Simulator(case.mesh, case.fixed)
    candidates = np.flatnonzero(np.isfinite(selection.scores))
    for face in np.random.default_rng(0).choice(candidates, size=3, replace=False):
        naive = naive_candidate_jacobian(reference, rest, rows, int(face))
        shared = selection.jacobians[face]
        assert np.linalg.norm(shared - naive) <= 1e-5 * np.linalg.norm(naive)


def test_embree_visibility_peer_sees_the_same_faces(case):
    """Embree's first hits on the stride-4 rays give the same M^vis as ours (rays through a
    shared edge may pick either neighbour: at most 1 % of the faces differ)."""
    scene = medic.RaycastScene(case.mesh, case.x)
    ours = scene.visible_faces(case.camera, stride=VISIBILITY_STRIDE)
    origins, directions = camera_rays(case.camera, VISIBILITY_STRIDE)
    with Embree(case.mesh, case.x, origins, directions) as embree:
        theirs = embree.visible()
    assert ours.sum() > 100
    assert np.count_nonzero(ours != theirs) <= 0.01 * ours.sum()


def test_table_prints_each_note_as_a_footnote():
    from medic.bench import format_table

    rows = [
        Row("raycast", "m", "frame", ms(2.0, 1.5, 2.5), "Embree", ms(4.0), "same rays"),
        Row("raycast", "m", "frame", ms(1.0), "Embree", ms(4.0), "same rays", threads=2),
        Row("solve", "m", "x", ms(0.5), "Newton", ms(1.0), "one", threads=2, peer_threads=1),
        Row("aps", "m", "a", Timing(1.0, 0.5, 3.0, "mean")),
    ]
    table = format_table(rows)
    assert (
        "| raycast | m | frame | 1 | 2.0 (1.5–2.5) | Embree | 4.0 (4.0–4.0) | 2.00 | — | [1] |"
        in table
    )
    assert "| raycast | m | frame | 2 | 1.0 (1.0–1.0) | Embree |" in table
    assert "| solve | m | x | 2 (peer 1) | 0.500 (0.500–0.500) |" in table
    assert "| aps | m | a | 1 | mean 1.0 (0.500–3.0) |" in table
    assert table.endswith("[1] same rays\n[2] one")
