"""Scene files (medic.scene): the shipped scenes, round trips, overrides and validation."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
import tomllib

import medic
from medic.scene import CameraSpec, ParamsSpec, Scene, load_scene

SCENES = Path(__file__).parents[1] / "scenes"
IDENTITY = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
MINIMAL = {
    "phantom": {"kind": "groove", "angle_deg": 45.0},
    "dissection": {"q1": [0.04, 0.01, 0.015], "q2": [0.04, 0.04, 0.015]},
}


def _toml_value(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)  # nan, inf, -inf
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return f'"{v}"' if isinstance(v, str) else repr(v)


def write_scene(path, changes=None):
    """MINIMAL with ``changes`` ({section: {key: value or None to delete}} or {section: None}),
    written as TOML to ``path``."""
    data = {name: dict(table) for name, table in MINIMAL.items()}
    for section, table in (changes or {}).items():
        if table is None:
            del data[section]
            continue
        target = data.setdefault(section, {})
        for key, value in table.items():
            target.pop(key) if value is None else target.__setitem__(key, value)
    lines = []
    for section, table in data.items():
        lines += [f"[{section}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()] + [""]
    path.write_text("\n".join(lines))
    return path


@pytest.mark.parametrize(("name", "angle"), [("p1", 45.0), ("p2", 65.0), ("p3", 80.0)])
def test_shipped_scenes(name, angle):
    path = SCENES / f"{name}.toml"
    scene = load_scene(path)
    assert scene.phantom.kind == "groove"
    assert scene.phantom.angle_deg == angle
    assert scene.phantom.size == (0.08, 0.05, 0.03)
    assert scene.phantom.depth == 0.015
    assert scene.dissection.q1 == (0.04, 0.01, 0.015)
    assert scene.dissection.q2 == (0.04, 0.04, 0.015)
    assert scene.world.mu == 0.8 and scene.world.tool_start == (0.04, 0.0, 0.07)
    assert scene.params.max_step == 0.0008 and scene.params.steps == 40
    assert scene.method.name == "medic"
    np.testing.assert_allclose(scene.look_at, [0.04, 0.025, 0.015])
    np.testing.assert_array_equal(scene.camera.K, [[560, 0, 319.5], [0, 560, 239.5], [0, 0, 1]])
    # Every key the scene stores is written out, and the files hold exactly the §7 defaults.
    with path.open("rb") as f:
        assert tomllib.load(f) == scene.to_dict()
    minimal = {**MINIMAL, "phantom": {"kind": "groove", "angle_deg": angle}}
    assert Scene.from_dict(minimal) == scene


def test_round_trip_with_optional_keys(tmp_path):
    (tmp_path / "mesh.vtu").write_text("")
    scenes = [load_scene(p) for p in sorted(SCENES.glob("*.toml"))]
    scenes.append(
        Scene.from_dict(
            {
                "phantom": {"kind": "file", "path": "mesh.vtu"},
                "camera": {"pose": IDENTITY, "cx": 300, "cy": 200.5},
                "dissection": MINIMAL["dissection"],
                "method": {"name": "no-aps", "fixed_point": [0.03, 0.02, 0.03]},
                "params": {"contact_radius": 0.002, "radii": [0.004]},
            },
            base_dir=tmp_path,
        )
    )
    for scene in scenes:
        assert Scene.from_dict(scene.to_dict()) == scene
    file_scene = scenes[-1]
    assert file_scene.phantom.path == (tmp_path / "mesh.vtu").resolve()
    assert file_scene.phantom.size is None and file_scene.camera.distance is None
    assert file_scene.look_at is None
    np.testing.assert_array_equal(file_scene.camera.world_from_left, np.eye(4))
    assert file_scene.camera.K[0, 2] == 300.0 and isinstance(file_scene.camera.cx, float)


def test_file_path_resolves_against_the_scene_directory(tmp_path, monkeypatch):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "mesh.msh").write_text("")
    path = write_scene(
        tmp_path / "scenes" / "s.toml",
        {"phantom": {"kind": "file", "angle_deg": None, "path": "mesh.msh"}},
    )
    monkeypatch.chdir(tmp_path)
    assert load_scene("scenes/s.toml").phantom.path == (tmp_path / "scenes" / "mesh.msh").resolve()
    assert load_scene(path) == load_scene("scenes/s.toml")


def test_with_overrides():
    scene = load_scene(SCENES / "p1.toml")
    swept = scene.with_overrides({"params.alpha": 0.2, "world.mu": 0, "params.radii": [0.004]})
    assert swept.params.alpha == 0.2 and swept.world.mu == 0.0 and swept.params.radii == (0.004,)
    assert scene.params.alpha == 0.1  # the original is unchanged
    assert swept.camera == scene.camera
    posed = scene.with_overrides(
        {"camera.pose": IDENTITY, "camera.distance": None, "camera.tilt_deg": None}
    )
    assert posed.camera.pose is not None and posed.look_at is None
    assert posed.with_overrides({"camera.pose": None}).camera == scene.camera  # None: default
    with pytest.raises(medic.SceneError, match=r"\[params\] kpp: unknown key"):
        scene.with_overrides({"params.kpp": 1.0})
    with pytest.raises(medic.SceneError, match=r"\[bogus\]: unknown section"):
        scene.with_overrides({"bogus.alpha": 1.0})
    with pytest.raises(medic.SceneError, match="override 'alpha': expected 'section.key'"):
        scene.with_overrides({"alpha": 1.0})
    with pytest.raises(
        medic.SceneError, match=r"p1.toml \(overrides\): \[params\] kp: must be > 0"
    ):
        scene.with_overrides({"params.kp": -1.0})


BAD = [
    ({"extra": {"x": 1}}, r"\[extra\]: unknown section"),
    ({"params": {"kpp": 0.5}}, r"\[params\] kpp: unknown key \(did you mean 'kp'\?\)"),
    ({"params": {"kp": "fast"}}, r"\[params\] kp: must be a number, got str 'fast'"),
    ({"params": {"steps": True}}, r"\[params\] steps: must be an integer, got bool"),
    ({"camera": {"width": 640.0}}, r"\[camera\] width: must be an integer, got float"),
    ({"dissection": {"q1": [0.04, 0.01]}}, r"\[dissection\] q1: must be a list of 3 numbers"),
    ({"params": {"radii": []}}, r"\[params\] radii: must be a non-empty list"),
    ({"world": {"tool_start": 0.07}}, r"\[world\] tool_start: must be a list of 3 numbers"),
    ({"world": {"mu": math.nan}}, r"\[world\] mu: must be finite, got nan"),
    ({"params": {"ks": [0.0, math.inf]}}, r"\[params\] ks: element 1 must be finite"),
    ({"params": {"kp": -1.0}}, r"\[params\] kp: must be > 0, got -1.0"),
    ({"phantom": {"angle_deg": 180}}, r"\[phantom\] angle_deg: must be in \(0, 180\), got 180"),
    ({"world": {"stiffness_perturbation": 1.0}}, r"\[world\] stiffness_perturbation: .*\[0, 1\)"),
    ({"camera": {"tilt_deg": 85.0}}, r"\[camera\] tilt_deg: must be in \[0, 80\]"),
    ({"params": {"ks": [0.5, 1.5]}}, r"\[params\] ks: element 1 must be in \[0, 1\]"),
    ({"params": {"radii": [0.006, 0.003]}}, r"\[params\] radii: must be increasing"),
    ({"params": {"weights": [0, 0, 0]}}, r"\[params\] weights: must not all be 0"),
    ({"phantom": {"depth": 0.03}}, r"\[phantom\] depth: must be < size z"),
    ({"phantom": {"fine_cell": 0.006}}, r"\[phantom\] fine_cell: must be <= cell"),
    ({"phantom": {"layer_cell": 0.0}}, r"\[phantom\] layer_cell: must be > 0, got 0.0"),
    ({"material": {"distance_modulus": 0, "shape_modulus": 0}}, r"\[material\] .*both 0"),
    ({"dissection": {"q2": [0.04, 0.01, 0.015]}}, r"\[dissection\] q2: must be distinct"),
    ({"method": {"name": "pid"}}, r"\[method\] name: must be one of 'medic', 'no-aps', 'hinge'"),
    ({"method": {"fixed_point": [0, 0, 0]}}, r"\[method\] fixed_point: only allowed with name"),
    ({"camera": {"pose": [[2, 0, 0, 0]] + IDENTITY[1:]}}, r"\[camera\] pose: must be rigid"),
    ({"camera": {"pose": IDENTITY[:3]}}, r"\[camera\] pose: must be a 4x4 matrix"),
    (
        {"camera": {"pose": IDENTITY, "look_at": [0.04, 0.02, 0.015]}},
        r"\[camera\] pose: cannot be given together with look_at",
    ),
    (
        {"phantom": {"kind": "file", "path": "mesh.vtu"}},
        r"\[phantom\] angle_deg: only allowed with kind = 'groove'",
    ),
    ({"phantom": {"path": "mesh.vtu"}}, r"\[phantom\] path: only allowed with kind = 'file'"),
    (
        {"phantom": {"kind": "file", "angle_deg": None, "path": "nope.vtu"}},
        r"\[phantom\] path: file not found",
    ),
    ({"phantom": {"kind": None}}, r"\[phantom\] kind: is required"),
    ({"phantom": {"angle_deg": None}}, r"\[phantom\] angle_deg: is required with kind = 'groove'"),
    ({"dissection": {"q2": None}}, r"\[dissection\] q2: is required"),
    ({"dissection": None}, r"\[dissection\]: section is required"),
]


@pytest.mark.parametrize(("changes", "match"), BAD)
def test_bad_scene_names_file_and_key(tmp_path, changes, match):
    (tmp_path / "mesh.vtu").write_text("")
    path = write_scene(tmp_path / "bad.toml", changes)
    with pytest.raises(medic.SceneError, match=re.escape(str(path)) + ": " + match):
        load_scene(path)


def test_other_bad_inputs(tmp_path):
    with pytest.raises(medic.SceneError, match=r"<dict>: \[params\]: must be a table, got int"):
        Scene.from_dict({**MINIMAL, "params": 3})
    (tmp_path / "broken.toml").write_text("[phantom\nkind = ")
    with pytest.raises(medic.SceneError, match="broken.toml: invalid TOML"):
        load_scene(tmp_path / "broken.toml")
    with pytest.raises(medic.SceneError, match=r"^\[params\] kp: must be > 0"):
        ParamsSpec(kp=-1)  # the sections validate themselves when built directly, too
    assert CameraSpec(width=320).K[0, 2] == 159.5
