"""Camera, ray casting, visibility and the simulated endoscope (medic_core::raycast), checked
against an independent ray caster: Embree through trimesh's ray module (embreex)."""

import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

import medic
from medic.world import endoscope

K = np.array([[560.0, 0.0, 319.5], [0.0, 560.0, 239.5], [0.0, 0.0, 1.0]])
W, H = 640, 480


@pytest.fixture(scope="module")
def phantom():
    return medic.mesh.groove_phantom(45.0)


@pytest.fixture(scope="module")
def camera(phantom):
    return endoscope(phantom.crease.mean(axis=0))


@pytest.fixture(scope="module")
def pushed(phantom):
    """An equilibrium of the phantom pushed 6 mm down and 4 mm towards the groove."""
    sim = medic.Simulator(phantom.mesh, phantom.fixed, params=medic.SolverParams(method="newton"))
    sim.couple(medic.mesh.nearest_surface_face(phantom.mesh, [0.026, 0.025, 0.03]))
    x = sim.solve(phantom.mesh.vertices, sim.p0 + np.array([0.004, 0.0, -0.006]))
    assert sim.last_report.converged
    return x


def grid_pixels(stride=1):
    """(u, v) of the pixel centres of the stride grid, row-major: pixel (i, j) is (j, i)."""
    jj, ii = np.meshgrid(np.arange(0, W, stride), np.arange(0, H, stride))
    return np.stack([jj.ravel(), ii.ravel()], axis=1).astype(np.float64)


def embree(mesh, x, camera, stride=1):
    """Embree's first hits through the stride grid: face (-1 on miss) and camera-frame depth
    (inf on miss), both row-major like RenderResult."""
    surface = trimesh.Trimesh(vertices=x, faces=mesh.surface_faces, process=False)
    origins, directions = camera.rays(grid_pixels(stride))
    tri, ray, location = RayMeshIntersector(surface).intersects_id(
        origins, directions, multiple_hits=False, return_locations=True
    )
    face = np.full(len(origins), -1, dtype=np.int64)
    depth = np.full(len(origins), np.inf)
    face[ray] = tri
    pose = camera.world_from_camera
    depth[ray] = ((location - pose[:3, 3]) @ pose[:3, :3])[:, 2]
    shape = (len(range(0, H, stride)), len(range(0, W, stride)))
    return face.reshape(shape), depth.reshape(shape)


def share_a_vertex(faces, a, b):
    return np.array([len(set(faces[i]) & set(faces[j])) > 0 for i, j in zip(a, b, strict=True)])


@pytest.mark.parametrize("state", ["rest", "pushed"])
def test_face_ids_and_depths_agree_with_embree(phantom, camera, pushed, state):
    x = phantom.mesh.vertices if state == "rest" else pushed
    ours = medic.raycast(phantom.mesh, x, camera)
    face, depth = embree(phantom.mesh, x, camera)
    hit = (ours.face >= 0) | (face >= 0)
    assert hit.sum() > 100_000
    same = ours.face == face
    assert same[hit].mean() >= 0.999, f"{(~same & hit).sum()} of {hit.sum()} pixels differ"
    # Every disagreement is a ray through an edge or vertex the two faces share, never a
    # hit against a miss, and the depth agrees there too.
    both = (ours.face >= 0) & (face >= 0)
    assert np.array_equal(both, hit)
    differ = hit & ~same
    assert share_a_vertex(phantom.mesh.surface_faces, ours.face[differ], face[differ]).all()
    assert np.abs(ours.depth[both] - depth[both]).max() < 1e-6
    assert np.all(np.isinf(ours.depth[~hit]))
    # The other images: barycentric weights reproduce the depth, normals are unit and outward.
    f = ours.face[both]
    b = ours.barycentric[both]
    points = np.einsum("pk,pkd->pd", b, x[phantom.mesh.surface_faces[f]])
    pose = camera.world_from_camera
    z = ((points - pose[:3, 3]) @ pose[:3, :3])[:, 2]
    assert np.abs(z - ours.depth[both]).max() < 1e-12
    assert np.all(b >= 0.0) and np.allclose(b.sum(axis=1), 1.0)
    assert np.allclose(np.linalg.norm(ours.normal[both], axis=1), 1.0)
    view = points - pose[:3, 3]
    assert np.all(np.einsum("pd,pd->p", ours.normal[both], view) < 0.0)
    assert np.all(np.isnan(ours.barycentric[~hit])) and np.all(ours.face[~hit] == -1)


def test_visible_faces_agree_with_embree(phantom, camera, pushed):
    for x in (phantom.mesh.vertices, pushed):
        visible = medic.visible_faces(phantom.mesh, x, camera)
        assert visible.dtype == np.bool_ and visible.shape == (len(phantom.mesh.surface_faces),)
        face, _ = embree(phantom.mesh, x, camera, stride=4)
        ours = medic.raycast(phantom.mesh, x, camera, stride=4)
        assert np.array_equal(np.flatnonzero(visible), np.unique(ours.face[ours.face >= 0]))
        reference = np.zeros_like(visible)
        reference[face[face >= 0]] = True
        # Faces can only differ through pixels whose first hit differs (shared edges).
        differ = ours.face != face
        involved = set(ours.face[differ]) | set(face[differ])
        assert set(np.flatnonzero(visible != reference)) <= involved
        assert (visible != reference).sum() <= 2
        assert 200 < visible.sum() < len(visible)


def test_visibility_with_a_mask_and_stride(phantom, camera):
    scene = medic.RaycastScene(phantom.mesh)
    full = scene.render(camera)
    # Tissue mask: the left half of the image only.
    mask = np.zeros((H, W), dtype=bool)
    mask[:, : W // 2] = True
    for stride in (1, 3, 4):
        visible = scene.visible_faces(camera, mask=mask, stride=stride)
        sampled = full.face[::stride, ::stride][mask[::stride, ::stride]]
        expected = np.zeros(scene.n_faces, dtype=bool)
        expected[sampled[sampled >= 0]] = True
        assert np.array_equal(visible, expected)
    assert not scene.visible_faces(camera, mask=np.zeros((H, W), dtype=bool)).any()
    strided = scene.render(camera, stride=4)
    assert strided.depth.shape == (120, 160) and strided.stride == 4
    assert np.array_equal(strided.face, full.face[::4, ::4])
    assert np.array_equal(strided.depth, full.depth[::4, ::4])


def test_update_gives_the_same_hits_as_a_fresh_scene(phantom, camera, pushed):
    scene = medic.RaycastScene(phantom.mesh)
    assert scene.last_update == "rebuild"
    before = scene.render(camera).face
    steps = [phantom.mesh.vertices + (pushed - phantom.mesh.vertices) * s for s in (0.5, 1.0)]
    for x in steps:
        kind = scene.update(x)
        assert kind in ("refit", "rebuild") and kind == scene.last_update
        updated, fresh = scene.render(camera), medic.RaycastScene(phantom.mesh, x).render(camera)
        for name in ("depth", "face", "barycentric", "normal"):
            assert np.array_equal(getattr(updated, name), getattr(fresh, name), equal_nan=True)
        assert np.array_equal(
            scene.visible_faces(camera), medic.visible_faces(phantom.mesh, x, camera)
        )
    assert scene.refit_count + scene.rebuild_count == 3
    assert (updated.face != before).sum() > 1000
    np.testing.assert_array_equal(scene.x, pushed)


def test_box_seen_head_on_exposes_exactly_its_top_faces():
    box = medic.mesh.box((0.04, 0.03, 0.02), cell=0.005)
    cam = medic.Camera.look_at([0.02, 0.015, 0.12], [0.02, 0.015, 0.0], [0, 1, 0], K, W, H)
    top = np.all(box.vertices[box.surface_faces][:, :, 2] == 0.02, axis=1)
    visible = medic.visible_faces(box, None, cam)
    assert np.array_equal(visible, top) and top.sum() == 96
    face, depth = embree(box, box.vertices, cam)
    ours = medic.raycast(box, None, cam)
    assert np.array_equal(np.unique(face[face >= 0]), np.flatnonzero(top))
    assert np.abs(ours.depth[ours.face >= 0] - 0.1).max() < 1e-14
    assert np.abs(depth[face >= 0] - 0.1).max() < 1e-6


def folded_slab():
    """The 55 × 30 × 5 mm slab with its end X ≥ 35 mm folded back over the base (gap 5 mm,
    flap top at z = 15 mm, hinge at x = 25–30 mm); the gap opens towards x < 0."""
    slab = medic.mesh.box((0.055, 0.03, 0.005), cell=0.005)
    X, Y, top = slab.vertices[:, 0] * 1e3, slab.vertices[:, 1], slab.vertices[:, 2] > 0
    x = np.where(X <= 20.5, X, 55.0 - X)
    z = np.where(top, 5.0, 0.0)
    hinge_in, hinge_mid = np.isclose(X, 25.0), np.isclose(X, 30.0)
    x[hinge_in] = np.where(top[hinge_in], 25.0, 30.0)
    x[hinge_mid] = np.where(top[hinge_mid], 25.0, 30.0)
    z[hinge_mid] = np.where(top[hinge_mid], 10.0, 15.0)
    flap = X >= 34.5
    z[flap] = np.where(top[flap], 10.0, 15.0)
    return slab, np.stack([x * 1e-3, Y, z * 1e-3], axis=1)


def test_fold_hides_exactly_the_occluded_faces():
    slab, x = folded_slab()
    k = np.array([[800.0, 0, 399.5], [0, 800.0, 299.5], [0, 0, 1]])
    cam = medic.Camera.look_at(
        np.array([-60.0, 15.0, 50.0]) * 1e-3,
        np.array([15.0, 15.0, 7.5]) * 1e-3,
        [0, 0, 1],
        k,
        800,
        600,
    )
    corners = x[slab.surface_faces]
    flap_top = np.all(np.isclose(corners[:, :, 2], 0.015, atol=1e-12), axis=1)
    end_walls = np.all(np.isclose(corners[:, :, 0], 0.0, atol=1e-12), axis=1)
    base_top = np.all(np.isclose(corners[:, :, 2], 0.005, atol=1e-12), axis=1)
    # The ray grazing the flap's free edge (x = 0, z = 10 mm) meets the base top at
    # x* = 5 mm · 60 / (50 − 10) = 7.5 mm; base-top faces beyond it are hidden by the flap.
    through_gap = corners[:, :, 0].min(axis=1) < 7.5e-3
    expected = flap_top | end_walls | (base_top & through_gap)
    assert expected.sum() == 108 and (base_top & ~through_gap).sum() == 36
    scene = medic.RaycastScene(slab, x)
    assert np.array_equal(scene.visible_faces(cam, stride=1), expected)
    assert np.array_equal(scene.visible_faces(cam, stride=2), expected)
    surface = trimesh.Trimesh(vertices=x, faces=slab.surface_faces, process=False)
    jj, ii = np.meshgrid(np.arange(800), np.arange(600))
    origins, directions = cam.rays(np.stack([jj.ravel(), ii.ravel()], 1).astype(float))
    hits = RayMeshIntersector(surface).intersects_first(origins, directions)
    assert np.array_equal(np.unique(hits[hits >= 0]), np.flatnonzero(expected))
    # Unfolded, the whole base top is in view.
    flat_top = np.all(slab.vertices[slab.surface_faces][:, :, 2] == 0.005, axis=1)
    assert medic.visible_faces(slab, None, cam, stride=1)[flat_top].all()


def cylinder_entry(start, end, radius, origins, directions):
    """Entry parameter of rays into a solid capped cylinder (inf where they miss): the radial
    interval |(p − a) × w| ≤ r intersected with the axial slab 0 ≤ (p − a)·w ≤ L."""
    length = np.linalg.norm(end - start)
    w = (end - start) / length
    m = origins - start
    mc, dc = np.cross(m, w), np.cross(directions, w)
    qa, qb, qc = (dc * dc).sum(1), 2 * (mc * dc).sum(1), (mc * mc).sum(1) - radius**2
    disc = qb**2 - 4 * qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    lo, hi = (-qb - root) / (2 * qa), (-qb + root) / (2 * qa)
    mw, dw = m @ w, directions @ w
    s0, s1 = -mw / dw, (length - mw) / dw
    lo, hi = np.maximum(lo, np.minimum(s0, s1)), np.minimum(hi, np.maximum(s0, s1))
    entry = np.where((disc >= 0) & (lo <= hi) & (lo > 0), lo, np.inf)
    return entry


def target_band(phantom):
    c0 = phantom.crease[0]
    return np.array([[c0[0], 0.010, c0[2]], [c0[0], 0.040, c0[2]]])


def test_tool_cylinder_removes_exactly_the_pixels_it_covers(phantom, camera, pushed):
    scene = medic.RaycastScene(phantom.mesh, pushed)
    right = camera.stereo_right(0.005)
    renderer = medic.StereoRenderer(marker=target_band(phantom), seed=5)
    tip = np.array([0.025, 0.02, 0.032])
    tool = medic.Cylinder(tip, tip + np.array([-0.06, 0.03, 0.05]), 0.0025)
    bare = renderer.render(scene, camera, right, frame=3)
    covered = renderer.render(scene, camera, right, tools=[tool], frame=3)
    for cam, suffix in ((camera, ""), (right, "_right")):
        origins, directions = cam.rays(grid_pixels())
        # Camera-frame z per unit length along the unit ray: depth = t · (d · forward).
        forward = cam.world_from_camera[:3, 2]
        entry = cylinder_entry(tool.start, tool.end, tool.radius, origins, directions)
        tool_depth = (entry * (directions @ forward)).reshape(H, W)
        tissue_depth = getattr(bare, "depth" + suffix)
        expected = tool_depth < tissue_depth
        mask = getattr(covered, "tool_mask" + suffix)
        assert expected.sum() > 2000
        assert np.array_equal(mask, expected)
        assert not getattr(bare, "tool_mask" + suffix).any()
        assert np.all(getattr(covered, "face" + suffix)[mask] == -1)
        depth = getattr(covered, "depth" + suffix)
        assert np.abs(depth[mask] - tool_depth[mask]).max() < 1e-9
        image0 = bare.left if suffix == "" else bare.right
        image1 = covered.left if suffix == "" else covered.right
        assert np.array_equal(image0[~mask], image1[~mask])
        assert np.array_equal(depth[~mask], tissue_depth[~mask])
        assert (image0[mask] != image1[mask]).any(axis=1).mean() > 0.9


def test_stereo_frame_images_and_ground_truth(phantom, camera, pushed):
    scene = medic.RaycastScene(phantom.mesh, pushed)
    right = camera.stereo_right(0.005)
    renderer = medic.StereoRenderer(marker=target_band(phantom), noise_sigma=2.0, seed=1)
    frame = renderer.render(scene, camera, right)
    for image in (frame.left, frame.right):
        assert image.dtype == np.uint8 and image.shape == (H, W, 3)
    for name in ("depth", "face", "tool_mask", "marker_mask"):
        assert getattr(frame, name).shape == (H, W)
        assert getattr(frame, name + "_right").shape == (H, W)
    # Ground truth is the ray caster's, per eye.
    for cam, depth, face in (
        (camera, frame.depth, frame.face),
        (right, frame.depth_right, frame.face_right),
    ):
        truth = scene.render(cam)
        assert np.array_equal(depth, truth.depth) and np.array_equal(face, truth.face)
    # Marker paint: within 3 mm (material coordinates) of the target segment, and blue.
    truth = scene.render(camera)
    hit = truth.face >= 0
    rest = phantom.mesh.vertices[phantom.mesh.surface_faces[truth.face[hit]]]
    material = np.einsum("pk,pkd->pd", truth.barycentric[hit], rest)
    a, b = target_band(phantom)
    s = np.clip((material - a) @ (b - a) / np.dot(b - a, b - a), 0, 1)
    inside = np.linalg.norm(material - (a + s[:, None] * (b - a)), axis=1) <= 0.003
    assert np.array_equal(frame.marker_mask[hit], inside)
    assert frame.marker_mask.sum() > 200
    rgb = frame.left.astype(int)
    assert (rgb[frame.marker_mask][:, 2] > rgb[frame.marker_mask][:, 0]).mean() > 0.99
    tissue = hit & ~frame.marker_mask
    assert (rgb[tissue][:, 0] > rgb[tissue][:, 2]).mean() > 0.99
    assert rgb[~hit].mean() < 15
    # Seeded: the same frame again is identical, another frame differs only by noise.
    again = renderer.render(scene, camera, right)
    assert np.array_equal(again.left, frame.left) and np.array_equal(again.right, frame.right)
    other = renderer.render(scene, camera, right, frame=1)
    diff = other.left.astype(int) - frame.left.astype(int)
    assert 1.5 < diff[tissue].std() / np.sqrt(2) < 2.5
    np.testing.assert_allclose(frame.light, (camera.centre + right.centre) / 2)


def test_camera_conventions():
    cam = medic.Camera.look_at([0.0, 0.0, 0.1], [0.0, 0.0, 0.0], [0, 1, 0], K, W, H)
    pose = cam.world_from_camera
    # Looking down with +y up in the image: camera x = world x, camera y = world −y.
    np.testing.assert_allclose(pose[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    np.testing.assert_allclose(cam.K, K)
    assert cam.size == (W, H) and (cam.width, cam.height) == (W, H)
    # Pixel (row i, col j) is centred at (u, v) = (j, i): the principal point sees the target.
    np.testing.assert_allclose(cam.project(np.zeros(3)), [319.5, 239.5])
    # A world point right of and above the target in the image.
    np.testing.assert_allclose(cam.project([[0.01, 0.01, 0.0]]), [[319.5 + 56, 239.5 - 56]])
    assert np.isnan(cam.project([0.0, 0.0, 0.2])).all()
    pixels = np.array([[0.0, 0.0], [639.0, 479.0], [123.25, 77.5]])
    origins, directions = cam.rays(pixels)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    np.testing.assert_allclose(origins, np.tile(cam.centre, (3, 1)))
    np.testing.assert_allclose(cam.project(origins + 0.05 * directions), pixels, atol=1e-9)
    same = medic.Camera(K, W, H, pose)
    np.testing.assert_allclose(same.world_from_camera, pose)
    right = cam.stereo_right(0.005)
    np.testing.assert_allclose(right.centre, cam.centre + [0.005, 0.0, 0.0])


def test_bad_input_raises_geometry_errors(phantom, camera):
    scene = medic.RaycastScene(phantom.mesh)
    pose = camera.world_from_camera
    with pytest.raises(medic.GeometryError, match="mask"):
        scene.visible_faces(camera, mask=np.ones((10, 10), dtype=bool))
    bad_k = K.copy()
    bad_k[0, 0] = np.nan
    with pytest.raises(medic.GeometryError, match="K"):
        medic.Camera(bad_k, W, H, pose)
    bad_pose = pose.copy()
    bad_pose[0, 3] = np.inf
    with pytest.raises(medic.GeometryError, match="world_from_camera"):
        medic.Camera(K, W, H, bad_pose)
    with pytest.raises(medic.GeometryError, match="rotation"):
        medic.Camera(K, W, H, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(medic.GeometryError, match="shape"):
        medic.Camera(K[:2], W, H, pose)
    with pytest.raises(medic.GeometryError, match="size"):
        medic.Camera(K, 0, H, pose)
    with pytest.raises(medic.GeometryError, match="point 1 projects outside the float range"):
        medic.Camera(K, W, H, np.eye(4)).project([[0.0, 0.0, 1.0], [1e308, 0.0, 1.0]])
    with pytest.raises(medic.GeometryError, match="up"):
        medic.Camera.look_at([0, 0, 1], [0, 0, 0], [0, 0, 1], K, W, H)
    with pytest.raises(medic.GeometryError, match="x has"):
        scene.update(phantom.mesh.vertices[:-1])
    nan_x = phantom.mesh.vertices.copy()
    nan_x[5, 1] = np.nan
    with pytest.raises(medic.GeometryError, match="non-finite"):
        scene.update(nan_x)
    with pytest.raises(medic.GeometryError, match="stride"):
        scene.render(camera, stride=0)
    with pytest.raises(medic.GeometryError, match="pixel"):
        scene.pick(camera, [1.0, 2.0, 3.0])
    with pytest.raises(medic.GeometryError, match="radius"):
        medic.Cylinder([0, 0, 0], [0, 0, 1], 0.0)
    with pytest.raises(medic.GeometryError, match="speckle_contrast"):
        medic.StereoRenderer(speckle_contrast=2.0)
    with pytest.raises(medic.GeometryError, match="marker"):
        medic.StereoRenderer(marker=np.zeros(3))
    assert issubclass(medic.GeometryError, ValueError)


def test_a_camera_that_sees_nothing_returns_empty_results(phantom):
    scene = medic.RaycastScene(phantom.mesh)
    away = medic.Camera.look_at([0.04, 0.025, 0.1], [0.04, 0.025, 0.2], [0, 1, 0], K, W, H)
    image = scene.render(away)
    assert image.hit_count == 0 and np.all(image.face == -1) and np.all(np.isinf(image.depth))
    assert not scene.visible_faces(away).any()
    assert scene.pick(away, [319.5, 239.5]) is None
    frame = medic.StereoRenderer(noise_sigma=0.0).render(scene, away, away.stereo_right(0.005))
    assert not frame.marker_mask.any() and np.all(frame.face == -1)


def test_pick_turns_a_labelled_pixel_into_a_surface_point(phantom, camera, pushed):
    scene = medic.RaycastScene(phantom.mesh, pushed)
    image = scene.render(camera)
    for pixel in ([320.0, 240.0], [260.5, 210.25], [400.0, 300.0]):
        face, bary, point = scene.pick(camera, pixel)
        assert 0 <= face < scene.n_faces and np.isclose(bary.sum(), 1.0)
        corners = pushed[phantom.mesh.surface_faces[face]]
        np.testing.assert_allclose(point, bary @ corners, atol=1e-15)
        np.testing.assert_allclose(camera.project(point), pixel, atol=1e-7)
        if float(pixel[0]).is_integer() and float(pixel[1]).is_integer():
            assert image.face[int(pixel[1]), int(pixel[0])] == face
