"""Perception on the default scene: stereo matching, segmentation, point-cloud extraction and
reconstruction, timed on one rendered frame.

The default scene (DESIGN.md §7): P1 (the 5 mm `groove_phantom`, 45°) pushed 4 mm down and 2 mm
towards the groove, the blue band on its target (the crease from y = 10 to 40 mm), seen by the
§7 endoscope (640×480, f = 560 px, 5 mm baseline, 10 cm from the groove, tilted 10°) and, for
reference, the same endoscope at 1280×1024. Prints the median wall time of:

* `StereoCamera.rectify` (both images) and `StereoCamera.disparity` (rectification + OpenCV
  SGBM, the default matcher; its part alone as "SGBM");
* `segment_tissue` and `segment_marker`;
* `StereoCamera.points_from_disparity` (mask through the rectification, reprojectImageTo3D,
  world_from_left) and the whole `point_cloud` (rectify + SGBM + points);
* `medic.reconstruct` with the target (target-aligned grid refined to 1.5 mm) and without it;

with what each produced (disparity error against the rendered depth, cloud size, mesh size).
OpenCV uses all cores for SGBM (cv2.setNumThreads; set OPENCV_FOR_THREADS_NUM=1 for one).

    python benchmarks/perception.py [--repeats N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np

import medic
from medic.bench.table import median_ms
from medic.perception import StereoCamera, segment_marker, segment_tissue
from medic.world import endoscope


def default_scene() -> tuple[medic.mesh.GroovePhantom, np.ndarray, np.ndarray, np.ndarray]:
    """P1 pushed on its left block, and the target's world points in that state."""
    phantom = medic.mesh.groove_phantom(45.0)
    sim = medic.Simulator(phantom.mesh, phantom.fixed)
    sim.couple(medic.mesh.nearest_surface_face(phantom.mesh, [0.015, 0.025, 0.03]))
    x = sim.solve(phantom.mesh.vertices, sim.p0 + np.array([0.002, 0.0, -0.004]))
    c = phantom.crease[0]
    band = np.array([[c[0], 0.010, c[2]], [c[0], 0.040, c[2]]])
    target = medic.Dissection(phantom.mesh, phantom.mesh.vertices, *band).points(x)
    return phantom, x, band, target


def case(width: int, height: int, repeats: int) -> dict:
    phantom, x, band, target = default_scene()
    left = endoscope(phantom.crease.mean(axis=0), width=width, height=height)
    right = left.stereo_right(0.005)
    frame = medic.StereoRenderer(marker=band, seed=1).render(
        medic.RaycastScene(phantom.mesh, x), left, right
    )
    camera = StereoCamera.from_cameras(left, right)
    rect_left, rect_right = camera.rectify(frame.left, frame.right)
    disparity = camera.disparity(frame.left, frame.right)
    mask = segment_tissue(frame.left)
    points = camera.points_from_disparity(disparity, mask)
    mesh, _ = medic.reconstruct(points, target=target)
    uniform, _ = medic.reconstruct(points)
    seen = mask & np.isfinite(frame.depth)
    exact = camera.focal_baseline / frame.depth[seen]
    error = np.abs(disparity[seen] - exact)
    error = error[np.isfinite(error)]
    return {
        "size": f"{width}x{height}",
        "disparities": f"{camera.matcher.min_disparity}..{camera.matcher.max_disparity}",
        "block": camera.matcher.block_size,
        "rectify_ms": median_ms(lambda: camera.rectify(frame.left, frame.right), repeats),
        "sgbm_ms": median_ms(lambda: camera.matcher(rect_left, rect_right), repeats),
        "disparity_ms": median_ms(lambda: camera.disparity(frame.left, frame.right), repeats),
        "tissue_ms": median_ms(lambda: segment_tissue(frame.left), repeats),
        "marker_ms": median_ms(lambda: segment_marker(frame.left), repeats),
        "points_ms": median_ms(lambda: camera.points_from_disparity(disparity, mask), repeats),
        "point_cloud_ms": median_ms(
            lambda: camera.point_cloud(frame.left, frame.right, mask), repeats
        ),
        "reconstruct_target_ms": median_ms(
            lambda: medic.reconstruct(points, target=target), repeats
        ),
        "reconstruct_uniform_ms": median_ms(lambda: medic.reconstruct(points), repeats),
        "coverage": float(len(error) / seen.sum()),
        "median_disparity_error_px": float(np.median(error)),
        "points": len(points),
        "mesh_vertices": mesh.n_vertices,
        "uniform_vertices": uniform.n_vertices,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()
    rows = [case(640, 480, args.repeats), case(1280, 1024, max(3, args.repeats // 3))]
    print(
        f"default scene (P1 pushed, §7 endoscope); OpenCV {cv2.__version__}, "
        f"{cv2.getNumThreads()} threads"
    )
    header = (
        f"{'size':<10} {'disp. px':>9} {'block':>5} {'rectify':>7} {'SGBM':>6} "
        f"{'disp.':>6} {'tissue':>6} {'marker':>6} {'points':>6} {'cloud':>6} "
        f"{'recon':>6} {'recon u':>7} {'cover':>6} {'|Δd| px':>7} {'points':>7} {'verts':>5}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['size']:<10} {r['disparities']:>9} {r['block']:>5} {r['rectify_ms']:>7.1f} "
            f"{r['sgbm_ms']:>6.1f} {r['disparity_ms']:>6.1f} {r['tissue_ms']:>6.1f} "
            f"{r['marker_ms']:>6.1f} {r['points_ms']:>6.1f} {r['point_cloud_ms']:>6.1f} "
            f"{r['reconstruct_target_ms']:>6.1f} {r['reconstruct_uniform_ms']:>7.1f} "
            f"{r['coverage']:>6.3f} {r['median_disparity_error_px']:>7.3f} {r['points']:>7} "
            f"{r['mesh_vertices']:>5}"
        )
    print(
        "times in ms (median); disp. = rectify + SGBM; points = points_from_disparity (mask,"
        " reprojection, world frame); cloud = point_cloud (rectify + SGBM + points); recon ="
        " reconstruct with the target (refined grid), recon u = without (uniform 5 mm grid);"
        " cover = share of the tissue pixels with a disparity, |Δd| = their median error"
        " against the rendered depth; verts = vertices of the refined model."
    )
    if args.json:
        with open(args.json, "w") as out:
            json.dump(rows, out, indent=2)


if __name__ == "__main__":
    main()
