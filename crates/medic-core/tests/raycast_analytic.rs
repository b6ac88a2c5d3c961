//! Analytic ray-casting scenes whose visible sets and depths are known in closed form: a box
//! seen head-on, a fold whose flap hides part of the surface beneath it, picking.
use medic_core::mesh::{box_mesh, TetMesh};
use medic_core::raycast::{Camera, RaycastScene, MISS};
use nalgebra::{Matrix3, Vector3};

fn intrinsics(f: f64, width: usize, height: usize) -> Matrix3<f64> {
    Matrix3::new(
        f,
        0.0,
        (width as f64 - 1.0) / 2.0,
        0.0,
        f,
        (height as f64 - 1.0) / 2.0,
        0.0,
        0.0,
        1.0,
    )
}

/// Faces whose vertices at state `x` all satisfy `pred`.
fn faces_where(
    mesh: &TetMesh,
    x: &[Vector3<f64>],
    pred: impl Fn(&Vector3<f64>) -> bool,
) -> Vec<bool> {
    mesh.surface_faces()
        .iter()
        .map(|f| f.iter().all(|&v| pred(&x[v])))
        .collect()
}

#[test]
fn box_seen_head_on_exposes_exactly_its_top_faces() {
    let mesh = box_mesh([0.04, 0.03, 0.02], 0.005).unwrap();
    let scene = RaycastScene::new(&mesh);
    let camera = Camera::look_at(
        Vector3::new(0.02, 0.015, 0.12),
        Vector3::new(0.02, 0.015, 0.0),
        Vector3::y(),
        intrinsics(560.0, 640, 480),
        640,
        480,
    )
    .unwrap();
    let top = faces_where(&mesh, mesh.vertices(), |p| p.z == 0.02);
    assert_eq!(top.iter().filter(|&&t| t).count(), 2 * 8 * 6);
    for stride in [1, 2, 4] {
        let visible = scene.visible_faces(&camera, None, stride).unwrap();
        assert_eq!(visible, top, "stride {stride}");
    }
    // Every hit is on the top plane, 0.1 m in front of the camera.
    let image = scene.render(&camera, 1).unwrap();
    // The top's image is 0.04·560/0.1 × 0.03·560/0.1 = 224 × 168 pixels.
    assert!((224 * 168 - 1000..224 * 168 + 1000).contains(&image.hit_count()));
    for (d, f) in image.depth.iter().zip(&image.face) {
        if *f != MISS {
            assert!(top[*f as usize]);
            assert!((d - 0.1).abs() < 1e-14, "depth {d}");
        } else {
            assert_eq!(*d, f64::INFINITY);
        }
    }
    // Hits lie inside the box's projected footprint and misses outside it: the image of the top
    // rectangle [0, 0.04] × [0, 0.03] at depth 0.1 is u ∈ 319.5 ± 112, v ∈ 239.5 ± 84.
    for (k, f) in image.face.iter().enumerate() {
        let (u, v) = ((k % 640) as f64, (k / 640) as f64);
        let inside = (u - 319.5).abs() < 112.0 && (v - 239.5).abs() < 84.0;
        let outside = (u - 319.5).abs() > 112.0 || (v - 239.5).abs() > 84.0;
        if inside {
            assert_ne!(*f, MISS, "pixel ({u}, {v})");
        }
        if outside {
            assert_eq!(*f, MISS, "pixel ({u}, {v})");
        }
    }
}

/// A 55 × 30 × 5 mm slab folded over itself: the part X ≥ 35 mm lies upside down on top of the
/// base (inner surface at z = 10 mm, outer at z = 15 mm) with a C-shaped hinge at x = 25–30 mm,
/// leaving a 5 mm gap open towards x < 0.
fn folded_slab() -> (TetMesh, Vec<Vector3<f64>>) {
    let mesh = box_mesh([0.055, 0.03, 0.005], 0.005).unwrap();
    let mm = 1e-3;
    let x = mesh
        .vertices()
        .iter()
        .map(|p| {
            let (xx, y, top) = ((p.x / mm).round(), p.y, p.z > 0.0);
            let (fx, fz) = match xx as i64 {
                c if c <= 20 => (xx, if top { 5.0 } else { 0.0 }),
                25 => {
                    if top {
                        (25.0, 5.0)
                    } else {
                        (30.0, 0.0)
                    }
                }
                30 => {
                    if top {
                        (25.0, 10.0)
                    } else {
                        (30.0, 15.0)
                    }
                }
                _ => (55.0 - xx, if top { 10.0 } else { 15.0 }),
            };
            Vector3::new(fx * mm, y, fz * mm)
        })
        .collect();
    (mesh, x)
}

#[test]
fn fold_hides_exactly_the_occluded_faces() {
    let (mesh, x) = folded_slab();
    let scene = RaycastScene::with_state(&mesh, &x).unwrap();
    // Camera above and in front of the gap's opening, at y mid-width so that every side wall
    // faces away. A ray into the gap that grazes the flap's free edge (x = 0, z = 10 mm) meets
    // the base top (z = 5 mm) at x* = 5·60 / (50 − 10) = 7.5 mm: base-top faces reaching below
    // x* are seen through the gap, the rest of the base top and the hinge's inner wall are
    // hidden by the flap.
    let mm = 1e-3;
    let camera = Camera::look_at(
        Vector3::new(-60.0, 15.0, 50.0) * mm,
        Vector3::new(15.0, 15.0, 7.5) * mm,
        Vector3::z(),
        intrinsics(800.0, 800, 600),
        800,
        600,
    )
    .unwrap();
    let eq = |a: f64, b: f64| (a - b * mm).abs() < 1e-12;
    let flap_top = faces_where(&mesh, &x, |p| eq(p.z, 15.0));
    let end_walls = faces_where(&mesh, &x, |p| eq(p.x, 0.0));
    let base_top = faces_where(&mesh, &x, |p| eq(p.z, 5.0));
    let reaches_gap: Vec<bool> = mesh
        .surface_faces()
        .iter()
        .map(|f| f.iter().map(|&v| x[v].x).fold(f64::MAX, f64::min) < 7.5 * mm)
        .collect();
    let expected: Vec<bool> = (0..mesh.surface_faces().len())
        .map(|i| flap_top[i] || end_walls[i] || (base_top[i] && reaches_gap[i]))
        .collect();
    let hidden_base = (0..expected.len())
        .filter(|&i| base_top[i] && !reaches_gap[i])
        .count();
    assert_eq!(
        hidden_base,
        2 * 6 * 3,
        "base top cells from x = 10 to 25 mm"
    );
    // Flap top (5 cells along x, 6 along y, 2 triangles each), two end walls (6 × 2 each), the
    // base top below x* (2 cells along x).
    assert_eq!(expected.iter().filter(|&&e| e).count(), 60 + 24 + 24);
    let inner_wall = faces_where(&mesh, &x, |p| eq(p.x, 25.0) && p.z >= 5.0 * mm - 1e-12);
    assert_eq!(inner_wall.iter().filter(|&&w| w).count(), 2 * 6);
    for stride in [1, 2] {
        let visible = scene.visible_faces(&camera, None, stride).unwrap();
        let wrong: Vec<usize> = (0..expected.len())
            .filter(|&i| visible[i] != expected[i])
            .collect();
        assert!(wrong.is_empty(), "stride {stride}: faces {wrong:?} differ");
        assert!(!(0..expected.len()).any(|i| inner_wall[i] && visible[i]));
    }
    // The same faces without the flap (the slab flat) are all seen.
    let flat = RaycastScene::new(&mesh);
    let visible = flat.visible_faces(&camera, None, 1).unwrap();
    let flat_top = faces_where(&mesh, mesh.vertices(), |p| eq(p.z, 5.0));
    assert!((0..flat_top.len()).all(|i| !flat_top[i] || visible[i]));
}

#[test]
fn pick_returns_the_surface_point_under_a_pixel() {
    let mesh = box_mesh([0.04, 0.03, 0.02], 0.005).unwrap();
    let camera = Camera::look_at(
        Vector3::new(0.06, 0.01, 0.1),
        Vector3::new(0.02, 0.015, 0.02),
        Vector3::y(),
        intrinsics(560.0, 640, 480),
        640,
        480,
    )
    .unwrap();
    let scene = RaycastScene::new(&mesh);
    for target in [
        Vector3::new(0.012, 0.021, 0.02),
        Vector3::new(0.031, 0.004, 0.02),
        Vector3::new(0.04, 0.017, 0.013),
    ] {
        let uv = camera.project(&target).unwrap();
        let pick = scene.pick(&camera, uv.x, uv.y).unwrap().unwrap();
        assert!(
            (pick.point - target).norm() < 1e-12,
            "{:?}",
            pick.point - target
        );
        let f = mesh.surface_faces()[pick.face];
        let b = pick.barycentric;
        assert!(b.iter().all(|w| *w >= 0.0) && (b.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let p = mesh.vertices()[f[0]] * b[0]
            + mesh.vertices()[f[1]] * b[1]
            + mesh.vertices()[f[2]] * b[2];
        assert!((p - target).norm() < 1e-12);
        assert!((pick.depth - camera.to_camera(&target).z).abs() < 1e-14);
    }
    assert!(scene.pick(&camera, f64::NAN, 3.0).is_err());
    // Towards a point beyond the box (away from it): nothing.
    let away = camera.project(&Vector3::new(0.2, 0.2, 0.0)).unwrap();
    assert!(scene.pick(&camera, away.x, away.y).unwrap().is_none());
}
