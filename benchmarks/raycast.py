"""Ray casting on the default model phantom: medic's RaycastScene against Embree (embreex through
trimesh's ray module), the same rays in the same run.

For the default model phantom (5 mm `groove_phantom`, 45°) and a ≈2.6k-vertex block (4 mm
cells), seen by the §7 endoscope (640×480, f = 560 px, 10 cm from the target, tilted 10° across
the groove), prints the median wall time of:

* building a `RaycastScene`, and `update(x)` between two deformed states (a Newton push);
* a full-frame `render` at stride 1 (depth, face, barycentric and normal images) and stride 4;
* `visible_faces` (M^vis) at stride 4, without and with a tissue mask;
* Embree on the same full-frame rays: first-hit face ids (`intersects_first`) and first hits
  with their points (`intersects_id(..., return_locations=True)`), each as a ratio to medic's
  full-frame render;

and the agreement of the two casters (identical face ids, max depth difference) on that frame.
Rays for Embree are generated beforehand and not timed; medic's times include ray generation
and the numpy arrays. medic casts on all cores (rayon; set RAYON_NUM_THREADS=1 for one core),
embreex casts on one.

    python benchmarks/raycast.py [--repeats N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

import medic
from medic.bench.table import median_ms
from medic.mesh import groove_phantom, nearest_surface_face
from medic.world import endoscope

WIDTH, HEIGHT = 640, 480


def pushed_states(mesh: medic.TetMesh, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two equilibria: 3 mm and 6 mm pushes of a top face next to the groove."""
    sim = medic.Simulator(mesh, fixed, params=medic.SolverParams(method="newton"))
    sim.couple(nearest_surface_face(mesh, [0.026, 0.025, 0.03]))
    push = np.array([0.004, 0.0, -0.006])
    x1 = sim.solve(mesh.vertices, sim.p0 + push / 2)
    x2 = sim.solve(x1, sim.p0 + push)
    return x1, x2


def case(name: str, mesh: medic.TetMesh, fixed: np.ndarray, target: np.ndarray, repeats: int):
    camera = endoscope(target)
    x1, x2 = pushed_states(mesh, fixed)
    scene = medic.RaycastScene(mesh, x2)
    build_ms = median_ms(lambda: medic.RaycastScene(mesh, x2), repeats)
    states = [x1, x2]
    kinds = []

    def update():
        kinds.append(scene.update(states[len(kinds) % 2]))

    update_ms = median_ms(update, repeats)
    scene.update(x2)
    full = scene.render(camera)
    render_ms = median_ms(lambda: scene.render(camera), repeats)
    render4_ms = median_ms(lambda: scene.render(camera, stride=4), repeats)
    visible_ms = median_ms(lambda: scene.visible_faces(camera, stride=4), repeats)
    mask = full.face >= 0
    visible_mask_ms = median_ms(lambda: scene.visible_faces(camera, mask=mask, stride=4), repeats)

    jj, ii = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    origins, directions = camera.rays(np.stack([jj.ravel(), ii.ravel()], 1).astype(np.float64))
    surface = trimesh.Trimesh(vertices=x2, faces=mesh.surface_faces, process=False)
    embree = RayMeshIntersector(surface)
    embree_first_ms = median_ms(lambda: embree.intersects_first(origins, directions), repeats)
    embree_points_ms = median_ms(
        lambda: embree.intersects_id(
            origins, directions, multiple_hits=False, return_locations=True
        ),
        repeats,
    )
    tri, ray, points = embree.intersects_id(
        origins, directions, multiple_hits=False, return_locations=True
    )
    face = np.full(WIDTH * HEIGHT, -1)
    depth = np.full(WIDTH * HEIGHT, np.inf)
    face[ray] = tri
    pose = camera.world_from_camera
    depth[ray] = ((points - pose[:3, 3]) @ pose[:3, :3])[:, 2]
    ours_face, ours_depth = full.face.ravel(), full.depth.ravel()
    hit = (ours_face >= 0) | (face >= 0)
    both = (ours_face >= 0) & (face >= 0)
    return {
        "case": name,
        "vertices": mesh.n_vertices,
        "surface_faces": len(mesh.surface_faces),
        "hit_pixels": int(hit.sum()),
        "build_ms": build_ms,
        "update_ms": update_ms,
        "update_kinds": sorted(set(kinds)),
        "render_stride1_ms": render_ms,
        "render_stride4_ms": render4_ms,
        "visible_stride4_ms": visible_ms,
        "visible_stride4_mask_ms": visible_mask_ms,
        "embree_first_ms": embree_first_ms,
        "embree_points_ms": embree_points_ms,
        "ratio_first": embree_first_ms / render_ms,
        "ratio_points": embree_points_ms / render_ms,
        "same_face_fraction": float((ours_face == face)[hit].mean()),
        "hit_mismatch": int((hit & ~both).sum()),
        "max_depth_diff_m": float(np.abs(ours_depth[both] - depth[both]).max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()

    phantom = groove_phantom(45.0)
    block = medic.mesh.box((0.08, 0.05, 0.03), cell=0.004)
    block_fixed = medic.mesh.bottom_vertices(block)
    rows = [
        case(
            "groove phantom 5 mm (default model)",
            phantom.mesh,
            phantom.fixed,
            phantom.crease.mean(axis=0),
            args.repeats,
        ),
        case("block 4 mm", block, block_fixed, np.array([0.04, 0.025, 0.03]), args.repeats),
    ]
    threads = os.environ.get("RAYON_NUM_THREADS", f"all ({os.cpu_count()})")
    print(f"640×480 frame, §7 endoscope, deformed state; medic threads: {threads}")
    header = (
        f"{'case':<36} {'verts':>5} {'faces':>5} {'build':>6} {'update':>6} {'full':>6} "
        f"{'full/4':>6} {'vis/4':>6} {'vis/4m':>6} {'E ids':>6} {'E pts':>6} {'ids×':>5} "
        f"{'pts×':>5} {'same id':>8} {'max |Δz|':>9}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['case']:<36} {r['vertices']:>5} {r['surface_faces']:>5} {r['build_ms']:>6.2f} "
            f"{r['update_ms']:>6.3f} {r['render_stride1_ms']:>6.1f} "
            f"{r['render_stride4_ms']:>6.2f} {r['visible_stride4_ms']:>6.2f} "
            f"{r['visible_stride4_mask_ms']:>6.2f} {r['embree_first_ms']:>6.1f} "
            f"{r['embree_points_ms']:>6.1f} {r['ratio_first']:>5.2f} {r['ratio_points']:>5.2f} "
            f"{100 * r['same_face_fraction']:>7.3f}% {r['max_depth_diff_m']:>9.1e}"
        )
    print(
        "times in ms (median); full = render stride 1, full/4 = render stride 4, vis/4(m) ="
        " visible_faces stride 4 (with a tissue mask); E ids / E pts = Embree face ids / face"
        " ids + points on the same full-frame rays; ids× / pts× = Embree time / medic full"
        " render; same id over pixels hit by either caster."
    )
    if args.json:
        with open(args.json, "w") as out:
            json.dump(rows, out, indent=2)


if __name__ == "__main__":
    main()
