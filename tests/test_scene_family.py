"""The phantom family of scenes/family/: the committed files are what scenes/make_family.py
writes, and every member loads, shows its marker at the start and has its target on the truth
tissue's surface (checked with trimesh)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import tomllib
import trimesh

import medic
from medic.scene import load_scene
from medic.trial import MIN_MARKER_PIXELS
from medic.world import PhantomWorld

SCENES = Path(__file__).parents[1] / "scenes"
MEMBERS = sorted((SCENES / "family").glob("*.toml"))


def make_family():
    spec = importlib.util.spec_from_file_location("make_family", SCENES / "make_family.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_family_is_what_the_script_writes(tmp_path):
    written = make_family().members(tmp_path)
    assert sorted(written) == [path.stem for path in MEMBERS]
    assert len(written) == 23
    for path in MEMBERS:
        with path.open("rb") as f:
            assert tomllib.load(f) == written[path.stem], path.stem
    meshes = sorted((SCENES / "family" / "meshes").glob("*.vtu"))
    assert [m.name for m in meshes] == sorted(m.name for m in (tmp_path / "meshes").iterdir())
    for committed in meshes:
        fresh = medic.mesh.load(tmp_path / "meshes" / committed.name)
        np.testing.assert_array_equal(medic.mesh.load(committed).vertices, fresh.vertices)
        np.testing.assert_array_equal(medic.mesh.load(committed).tets, fresh.tets)


def test_the_family_covers_the_angles_from_40_to_85_degrees():
    angles = [load_scene(p).phantom.angle_deg for p in MEMBERS if p.stem.startswith("angle-")]
    assert angles == [float(a) for a in range(40, 90, 5)]


@pytest.mark.parametrize("path", MEMBERS, ids=lambda p: p.stem)
def test_a_member_shows_its_marker_with_its_target_on_the_surface(path):
    scene = load_scene(path)
    world = PhantomWorld(scene, seed=1000)
    left, _ = world.frame()
    assert world.marker_pixels(left) >= MIN_MARKER_PIXELS
    mesh = world.truth_mesh
    surface = trimesh.Trimesh(mesh.vertices, mesh.surface_faces, process=False)
    ends = np.array([scene.dissection.q1, scene.dissection.q2])
    assert trimesh.proximity.closest_point(surface, ends)[1].max() <= 1e-6
