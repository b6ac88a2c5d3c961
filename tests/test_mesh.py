"""TetMesh validation and the generators/I-O of medic.mesh."""

import numpy as np
import pytest

import medic
from medic.mesh import bottom_vertices, box, from_heightfield, groove_phantom, load, save

UNIT_TET = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)


def two_tets():
    vertices = np.vstack([UNIT_TET, [[1.0, 1.0, 1.0]]])
    return vertices, np.array([[0, 1, 2, 3], [1, 2, 3, 4]])


def signed_volumes(vertices, tets):
    a, b, c, d = (vertices[tets[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def test_properties_of_a_valid_mesh():
    vertices, tets = two_tets()
    mesh = medic.TetMesh(vertices, tets)
    assert mesh.n_vertices == 5 and mesh.n_tets == 2
    assert mesh.vertices.dtype == np.float64 and mesh.tets.dtype == np.int64
    assert mesh.edges.shape == (9, 2)
    assert np.all(mesh.edges[:, 0] < mesh.edges[:, 1])
    assert mesh.surface_faces.shape == (6, 3)
    np.testing.assert_array_equal(mesh.surface_vertices, np.arange(5))
    assert mesh.volume() == pytest.approx(np.abs(signed_volumes(vertices, tets)).sum(), rel=1e-14)


@pytest.mark.parametrize(
    ("vertices", "tets", "message"),
    [
        (np.zeros((0, 3)), np.zeros((0, 4), dtype=int), "no vertices"),
        (UNIT_TET, np.zeros((0, 4), dtype=int), "no tets"),
        (UNIT_TET[:, :2], [[0, 1, 2, 3]], r"shape \(N, 3\)"),
        (UNIT_TET, [[0, 1, 2]], r"shape \(N, 4\)"),
        (UNIT_TET, np.array([[0.0, 1.0, 2.0, 3.0]]), "must hold integers"),
        (UNIT_TET.astype(str), [[0, 1, 2, 3]], "must hold real numbers"),
        (UNIT_TET, [[0, 1, 2, 4]], "tet 0 refers to vertex 4"),
        (UNIT_TET, [[0, 1, -1, 3]], "refers to vertex -1"),
        (UNIT_TET, [[0, 1, 1, 3]], "tet 0 is degenerate"),
    ],
)
def test_bad_input_raises_mesh_error(vertices, tets, message):
    with pytest.raises(medic.MeshError, match=message):
        medic.TetMesh(vertices, tets)


def test_non_finite_degenerate_duplicate_and_unreferenced():
    vertices, tets = two_tets()
    bad = vertices.copy()
    bad[3, 1] = np.inf
    with pytest.raises(medic.MeshError, match="vertices row 3 has a non-finite"):
        medic.TetMesh(bad, tets)
    flat = vertices.copy()
    flat[4] = (flat[1] + flat[2] + flat[3]) / 3.0 + 1e-9  # almost on the face (1, 2, 3)
    with pytest.raises(medic.MeshError, match="tet 1 is degenerate"):
        medic.TetMesh(flat, tets)
    with pytest.raises(medic.MeshError, match="tet 1 duplicates tet 0"):
        medic.TetMesh(vertices, [[0, 1, 2, 3], [3, 1, 0, 2]])
    with pytest.raises(medic.MeshError, match="vertex 4 is not used"):
        medic.TetMesh(vertices, tets[:1])
    # MeshError is both a MedicError and a ValueError.
    with pytest.raises(ValueError):
        medic.TetMesh(vertices, tets[:1])


def test_inverted_tets_are_reoriented_with_a_warning():
    vertices, tets = two_tets()
    flipped = tets.copy()
    flipped[1, [0, 1]] = flipped[1, [1, 0]]
    with pytest.warns(medic.MeshWarning, match="1 inverted tets were reoriented"):
        mesh = medic.TetMesh(vertices, flipped)
    np.testing.assert_array_equal(mesh.reoriented_tets, [1])
    assert np.all(signed_volumes(mesh.vertices, mesh.tets) > 0)


def surface_checks(mesh):
    """Closed, outward-oriented surface: the divergence theorem gives the tet volume, and every
    face normal points away from the tet that owns it."""
    x = mesh.vertices
    f = mesh.surface_faces
    a, b, c = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
    enclosed = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    assert enclosed == pytest.approx(mesh.volume(), rel=1e-12)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2), "surface is not closed"


def test_box_generator():
    mesh = box((0.04, 0.03, 0.02), cell=0.01)
    assert mesh.volume() == pytest.approx(0.04 * 0.03 * 0.02, rel=1e-12)
    assert mesh.reoriented_tets.size == 0
    surface_checks(mesh)
    np.testing.assert_array_equal(bottom_vertices(mesh), np.flatnonzero(mesh.vertices[:, 2] == 0.0))


def test_heightfield_on_a_non_uniform_grid():
    xs = np.array([0.0, 0.01, 0.015, 0.03])
    ys = np.array([0.0, 0.02, 0.025])
    z = 0.01 + 0.002 * np.add.outer(np.arange(3), np.arange(4))
    mesh = from_heightfield(xs, ys, z, layers=3)
    # Each column is a prism under a bilinear-free (triangulated) top: compare with the
    # trapezoid-rule volume, exact for the piecewise-linear interpolant on each cell's split.
    assert mesh.n_vertices == 4 * 3 * 4
    assert mesh.volume() == pytest.approx(np.trapezoid(np.trapezoid(z, xs, axis=1), ys), rel=1e-12)
    surface_checks(mesh)
    with pytest.raises(medic.MeshError, match="shape"):
        from_heightfield(xs, ys, z.T, layers=3)
    with pytest.raises(medic.MeshError, match="strictly increasing"):
        from_heightfield(xs[::-1], ys, z, layers=3)
    with pytest.raises(medic.MeshError, match="layers"):
        from_heightfield(xs, ys, z, layers=0)


@pytest.mark.parametrize("angle", [45.0, 65.0, 80.0])
def test_groove_phantom(angle):
    phantom = groove_phantom(angle)
    mesh = phantom.mesh
    half_width = 0.015 * np.tan(np.radians(angle / 2))
    assert mesh.volume() == pytest.approx(0.08 * 0.05 * 0.03 - half_width * 0.015 * 0.05, rel=1e-12)
    surface_checks(mesh)
    np.testing.assert_allclose(phantom.crease, [[0.04, 0.0, 0.015], [0.04, 0.05, 0.015]])
    assert np.all(mesh.vertices[phantom.fixed, 2] == 0.0)
    assert phantom.fixed.size == np.count_nonzero(mesh.vertices[:, 2] == 0.0)
    # Vertex columns at the crease and both groove edges: every upward face lies on the
    # analytic surface (a face spanning an edge or the crease would sag below it).
    x = mesh.vertices
    faces = x[mesh.surface_faces]
    normals = np.cross(faces[:, 1] - faces[:, 0], faces[:, 2] - faces[:, 0])
    centroids = faces[normals[:, 2] > 0].mean(axis=1)
    groove = 0.015 * np.clip(1 - np.abs(centroids[:, 0] - 0.04) / half_width, 0, None)
    np.testing.assert_allclose(centroids[:, 2], 0.03 - groove, rtol=0, atol=1e-12)
    assert np.count_nonzero(np.abs(centroids[:, 0] - 0.04) < half_width) >= 4 * 10
    with pytest.raises(medic.MeshError, match="angle"):
        groove_phantom(180.0)


def test_default_phantom_size():
    assert groove_phantom(45.0).mesh.n_vertices == 1309
    assert groove_phantom(45.0, cell=0.004).mesh.n_vertices == 2646


@pytest.mark.parametrize("suffix", [".vtu", ".msh", ".vtk"])
def test_save_and_load_round_trip(tmp_path, suffix):
    mesh = box((0.02, 0.01, 0.01), cell=0.005)
    x = mesh.vertices + 1e-3
    path = tmp_path / f"mesh{suffix}"
    save(path, mesh, x)
    loaded = load(path)
    np.testing.assert_allclose(loaded.vertices, x, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(loaded.tets, mesh.tets)


def test_load_rejects_files_without_tets(tmp_path):
    import meshio

    path = tmp_path / "triangles.vtu"
    meshio.write_points_cells(path, UNIT_TET, [("triangle", np.array([[0, 1, 2]]))])
    with pytest.raises(medic.MeshError, match="no linear tetrahedra"):
        load(path)
    with pytest.raises(medic.MeshError, match="shape"):
        save(tmp_path / "x.vtu", box((0.01, 0.01, 0.01), cell=0.005), np.zeros((3, 3)))
