//! The scene as the tissue deforms: `update` (refit or rebuild) gives exactly the hits of a
//! fresh scene, the BVH agrees with a brute-force caster, and results do not depend on the
//! number of threads.
use medic_core::mesh::{groove_phantom, TetMesh};
use medic_core::raycast::{Camera, RaycastScene, RenderResult, UpdateKind, MISS};
use nalgebra::{Matrix3, Vector3};

/// The §7 endoscope view of the groove phantom: 640×480, f = 560 px, 10 cm from the crease
/// centre, tilted 10° across the groove.
fn endoscope(crease_centre: Vector3<f64>) -> Camera {
    let tilt = 10f64.to_radians();
    let eye = crease_centre + Vector3::new(tilt.sin(), 0.0, tilt.cos()) * 0.10;
    let k = Matrix3::new(560.0, 0.0, 319.5, 0.0, 560.0, 239.5, 0.0, 0.0, 1.0);
    Camera::look_at(eye, crease_centre, Vector3::y(), k, 640, 480).unwrap()
}

fn phantom() -> (TetMesh, Vector3<f64>) {
    let g = groove_phantom(45.0, [0.08, 0.05, 0.03], 0.015, 0.005).unwrap();
    (g.mesh, (g.crease[0] + g.crease[1]) / 2.0)
}

/// A smooth push: a 4 mm Gaussian dent near the groove's edge with some shear, growing with
/// height so that the bottom stays put.
fn pushed(mesh: &TetMesh, amount: f64) -> Vec<Vector3<f64>> {
    let centre = Vector3::new(0.028, 0.025, 0.03);
    mesh.vertices()
        .iter()
        .map(|p| {
            let r2 = (p - centre).xy().norm_squared();
            let w = (-r2 / (2.0 * 0.008f64.powi(2))).exp() * (p.z / 0.03);
            p + Vector3::new(0.4, 0.2, -1.0) * (amount * w)
        })
        .collect()
}

fn assert_same_hits(a: &RenderResult, b: &RenderResult) {
    assert_eq!(a.face, b.face);
    let bits = |r: &RenderResult| -> Vec<u64> {
        r.depth
            .iter()
            .chain(r.barycentric.iter().flatten())
            .chain(r.normal.iter().flatten())
            .map(|v| v.to_bits())
            .collect()
    };
    assert!(bits(a) == bits(b), "depths, barycentrics or normals differ");
}

#[test]
fn update_gives_the_same_hits_as_a_fresh_scene() {
    let (mesh, c) = phantom();
    let camera = endoscope(c);
    let mut scene = RaycastScene::new(&mesh);
    let before = scene.render(&camera, 2).unwrap();
    for amount in [0.002, 0.004, 0.006] {
        let x = pushed(&mesh, amount);
        assert_eq!(scene.update(&x).unwrap(), UpdateKind::Refit);
        let fresh = RaycastScene::with_state(&mesh, &x).unwrap();
        let (updated, expected) = (
            scene.render(&camera, 2).unwrap(),
            fresh.render(&camera, 2).unwrap(),
        );
        assert_same_hits(&updated, &expected);
        assert_eq!(
            scene.visible_faces(&camera, None, 4).unwrap(),
            fresh.visible_faces(&camera, None, 4).unwrap()
        );
        // The push changed what is seen.
        assert_ne!(updated.face, before.face);
    }
    assert_eq!(scene.refit_count(), 3);
    assert_eq!(scene.rebuild_count(), 1);
}

#[test]
fn a_degraded_refit_is_rebuilt_with_the_same_hits() {
    let (mesh, c) = phantom();
    let camera = endoscope(c);
    let mut scene = RaycastScene::new(&mesh);
    // Scramble the surface (each vertex takes another's position): every leaf box changes and
    // the refitted tree's cost explodes.
    let rest = mesh.vertices();
    let n = rest.len();
    let x: Vec<Vector3<f64>> = (0..n).map(|i| rest[(i * 7919 + 13) % n]).collect();
    assert_eq!(scene.update(&x).unwrap(), UpdateKind::Rebuild);
    let fresh = RaycastScene::with_state(&mesh, &x).unwrap();
    assert_same_hits(
        &scene.render(&camera, 4).unwrap(),
        &fresh.render(&camera, 4).unwrap(),
    );
    // Back to rest: the tree built for the scramble is refitted or rebuilt, hits match again.
    scene.update(rest).unwrap();
    assert_same_hits(
        &scene.render(&camera, 4).unwrap(),
        &RaycastScene::new(&mesh).render(&camera, 4).unwrap(),
    );
    // A bad state leaves the scene unchanged.
    assert!(scene.update(&x[..n - 1]).is_err());
    let mut bad = x.clone();
    bad[3].y = f64::NAN;
    assert!(scene.update(&bad).is_err());
    assert_eq!(scene.positions(), rest);
}

/// Möller–Trumbore against every face: an independent reference for the BVH traversal.
fn brute_force(scene: &RaycastScene, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(usize, f64)> {
    let x = scene.positions();
    let mut best: Option<(usize, f64)> = None;
    for (i, f) in scene.faces().iter().enumerate() {
        let (a, b, c) = (x[f[0]], x[f[1]], x[f[2]]);
        let (e1, e2) = (b - a, c - a);
        let p = d.cross(&e2);
        let det = e1.dot(&p);
        if det.abs() < 1e-300 {
            continue;
        }
        let s = o - a;
        let u = s.dot(&p) / det;
        let q = s.cross(&e1);
        let v = d.dot(&q) / det;
        let t = e2.dot(&q) / det;
        if u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && best.is_none_or(|(_, bt)| t < bt) {
            best = Some((i, t));
        }
    }
    best
}

#[test]
fn bvh_agrees_with_brute_force_on_a_deformed_phantom() {
    let (mesh, c) = phantom();
    let camera = endoscope(c);
    let x = pushed(&mesh, 0.005);
    let scene = RaycastScene::with_state(&mesh, &x).unwrap();
    let image = scene.render(&camera, 3).unwrap();
    let (mut hits, mut differ) = (0, 0);
    for (k, (&face, &depth)) in image.face.iter().zip(&image.depth).enumerate() {
        let (row, col) = image.grid.pixel(k);
        let ray = camera.pixel_ray(row, col);
        let reference = brute_force(&scene, &ray.origin, &ray.direction);
        match reference {
            None => assert_eq!(face, MISS, "pixel ({row}, {col})"),
            Some((rf, rt)) => {
                hits += 1;
                assert_ne!(face, MISS, "pixel ({row}, {col})");
                assert!(
                    (depth - rt).abs() < 1e-12,
                    "pixel ({row}, {col}): {depth} vs {rt}"
                );
                if rf as i64 != face {
                    differ += 1;
                    // Only on an edge or vertex the two faces share.
                    let (a, b) = (scene.faces()[rf], scene.faces()[face as usize]);
                    assert!(a.iter().any(|v| b.contains(v)));
                }
            }
        }
    }
    assert!(hits > 15_000, "{hits} hits");
    assert!(differ * 1000 <= hits, "{differ} of {hits} differ");
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let (mesh, c) = phantom();
    let camera = endoscope(c);
    let scene = RaycastScene::with_state(&mesh, &pushed(&mesh, 0.003)).unwrap();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                (
                    scene.render(&camera, 1).unwrap(),
                    scene.visible_faces(&camera, None, 4).unwrap(),
                )
            })
    };
    let (serial, serial_visible) = run(1);
    for threads in [2, 3] {
        let (parallel, visible) = run(threads);
        assert_same_hits(&serial, &parallel);
        assert_eq!(serial_visible, visible);
    }
}
