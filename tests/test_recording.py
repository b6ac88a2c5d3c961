"""medic.recording: a run's rerun recording, read back with rerun's own reader."""

import json
from pathlib import Path

import numpy as np
import rerun.chunk as rerun_chunk

from medic.cli import main
from medic.recording import ENTITIES


def read(path: Path) -> dict[str, dict[str, list]]:
    """Per entity, per component: the values of every row, in the order logged."""
    entities: dict[str, dict[str, list]] = {}
    for chunk in rerun_chunk.RrdReader(path).stream():
        batch = chunk.to_record_batch()
        components = entities.setdefault(str(chunk.entity_path).lstrip("/"), {})
        for name in batch.schema.names:
            if ":" in name:
                components.setdefault(name, []).extend(batch.column(name).to_pylist())
    return entities


def test_the_demo_records_every_entity_per_frame(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--rerun", str(tmp_path / "demo.rrd")]) == 0
    result = json.loads((tmp_path / "result.json").read_text())
    entities = read(tmp_path / "demo.rrd")
    assert set(ENTITIES) <= set(entities)
    steps = result["steps"]
    assert steps == len(result["records"]) > 5
    # The request's frame, one per step, the final frame.
    assert len(entities["camera/left"]["Image:buffer"]) == steps + 2
    assert len(entities["camera/left/marker"]["SegmentationImage:buffer"]) == steps + 2
    assert len(entities["world/aps"]["Mesh3D:vertex_colors"]) == 1
    errors = np.array(entities["curves/error_rms"]["Scalars:scalars"], dtype=float).ravel()
    logged = [r["error_rms"] for r in result["records"]]
    np.testing.assert_allclose(errors[:steps], logged, rtol=1e-12)
    clouds = entities["world/cloud"]["Points3D:positions"]
    assert len(clouds) == steps + 1 and all(len(c) > 100 for c in clouds)
    assert np.all(np.isfinite(np.array(clouds[-1], dtype=float)))
    path = entities["world/tool/path"]["LineStrips3D:strips"][-1][0]
    assert len(path) == steps + 1
    np.testing.assert_allclose(path[-1], entities["world/tool/tip"]["Points3D:positions"][-1][0])
