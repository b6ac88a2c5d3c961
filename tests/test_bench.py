"""medic bench: the rows, the growth-exponent fit, the quick run end to end through
the CLI, and that the built-in peers do the same work as the paths they are timed against."""

import json

import numpy as np
import pytest

import medic
from medic.bench import Row, format_scaling, growth_exponent
from medic.bench.case import default_model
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


def test_rows_ratio_and_stage_names():
    row = Row("aps", "m", "all", 2.0, "naive", 10.0, tets=10)
    assert row.ratio == 5.0
    assert Row("registration", "m", "step", 2.0).ratio is None
    assert set(row.to_dict()) >= {"stage", "mesh", "ours_ms", "peer", "peer_ms", "ratio"}
    with pytest.raises(ValueError, match="stage must be one of"):
        Row("factorization", "m", "x", 1.0)


def test_scaling_table_prints_the_fitted_exponent():
    rows = [Row("solve", "block", "step", float(n) ** 2 / 1e6, tets=n) for n in (1000, 4000, 16000)]
    table = format_scaling(rows)
    assert "| solve: step |" in table and table.rstrip().endswith("| 2.00 |")


def test_quick_bench_writes_every_stage_with_its_peer(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--repeats", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    stages = {r["stage"] for r in rows}
    assert stages == set(STAGES) - {"control_iteration"}  # that one needs the full run
    for r in rows:
        assert np.isfinite(r["ours_ms"]) and r["ours_ms"] > 0
        if r["peer"] is not None:
            assert r["ratio"] == pytest.approx(r["peer_ms"] / r["ours_ms"])
    peers = {r["stage"]: r["peer"] for r in rows if r["peer"]}
    assert peers["jacobian"].startswith("finite differences")
    assert peers["aps"].startswith("naive")
    assert peers["exposure"] == "NumPy"
    assert peers["raycast"] == peers["visibility"] == "Embree (trimesh)"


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
    embree = Embree(case.mesh, case.x)
    origins, directions = camera_rays(case.camera, VISIBILITY_STRIDE)
    theirs = embree.visible(origins, directions, len(case.mesh.surface_faces))
    assert ours.sum() > 100
    assert np.count_nonzero(ours != theirs) <= 0.01 * ours.sum()


def test_table_prints_each_note_as_a_footnote():
    from medic.bench import format_table

    rows = [
        Row("raycast", "m", "frame", 2.0, "Embree", 4.0, "same rays"),
        Row("aps", "m", "a", 1.0),
    ]
    table = format_table(rows)
    assert "| raycast | m | frame | 2.0 | Embree | 4.0 | 2.00 | — | [1] |" in table
    assert table.endswith("[1] same rays")
