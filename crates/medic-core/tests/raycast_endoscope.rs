//! The simulated stereo endoscope: the tool cylinder hides exactly the pixels it covers, the
//! marker band is painted in material coordinates, the stereo geometry and the seeded noise.
use medic_core::mesh::{box_mesh, groove_phantom, TetMesh};
use medic_core::raycast::{
    Camera, Cylinder, MarkerBand, RaycastScene, SensorNoise, Shading, StereoRenderer,
    SurfaceTexture, MISS,
};
use nalgebra::{Matrix3, Vector3};

const F: f64 = 560.0;
const BASELINE: f64 = 0.005;

fn endoscope(target: Vector3<f64>, tilt_deg: f64, distance: f64) -> (Camera, Camera) {
    let tilt = tilt_deg.to_radians();
    let eye = target + Vector3::new(tilt.sin(), 0.0, tilt.cos()) * distance;
    let k = Matrix3::new(F, 0.0, 319.5, 0.0, F, 239.5, 0.0, 0.0, 1.0);
    let left = Camera::look_at(eye, target, Vector3::y(), k, 640, 480).unwrap();
    let right = left.stereo_right(BASELINE).unwrap();
    (left, right)
}

fn phantom() -> (TetMesh, [Vector3<f64>; 2]) {
    let g = groove_phantom(45.0, [0.08, 0.05, 0.03], 0.015, 0.005).unwrap();
    (g.mesh, g.crease)
}

fn renderer(marker: Option<MarkerBand>, sigma: f64) -> StereoRenderer {
    StereoRenderer::new(
        SurfaceTexture {
            marker,
            ..SurfaceTexture::default()
        },
        Shading::default(),
        SensorNoise { sigma, seed: 11 },
    )
    .unwrap()
}

fn band(crease: &[Vector3<f64>; 2]) -> MarkerBand {
    // DESIGN.md §7: the target runs along the crease from y = 10 mm to y = 40 mm.
    MarkerBand {
        start: Vector3::new(crease[0].x, 0.010, crease[0].z),
        end: Vector3::new(crease[0].x, 0.040, crease[0].z),
        half_width: 0.003,
        color: [0.10, 0.25, 0.85],
    }
}

/// Entry parameter of a ray into a solid capped cylinder, as the intersection of the radial
/// interval (|(p − a) × w| ≤ r) with the axial slab (0 ≤ (p − a)·w ≤ L).
fn cylinder_entry(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    r: f64,
    o: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<f64> {
    let len = (b - a).norm();
    let w = (b - a) / len;
    let (m, dw) = (o - a, d.dot(&w));
    let (mc, dc) = (m.cross(&w), d.cross(&w));
    let (qa, qb, qc) = (dc.dot(&dc), 2.0 * mc.dot(&dc), mc.dot(&mc) - r * r);
    let (mut lo, mut hi) = if qa == 0.0 {
        if qc > 0.0 {
            return None;
        }
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        ((-qb - s) / (2.0 * qa), (-qb + s) / (2.0 * qa))
    };
    let mw = m.dot(&w);
    if dw == 0.0 {
        if !(0.0..=len).contains(&mw) {
            return None;
        }
    } else {
        let (s0, s1) = ((0.0 - mw) / dw, (len - mw) / dw);
        lo = lo.max(s0.min(s1));
        hi = hi.min(s0.max(s1));
    }
    (lo <= hi && lo > 0.0).then_some(lo)
}

#[test]
fn the_tool_cylinder_removes_exactly_the_pixels_it_covers() {
    let (mesh, crease) = phantom();
    let c = (crease[0] + crease[1]) / 2.0;
    let (left, right) = endoscope(c, 10.0, 0.10);
    let x: Vec<Vector3<f64>> = mesh.vertices().to_vec();
    let scene = RaycastScene::with_state(&mesh, &x).unwrap();
    let r = renderer(Some(band(&crease)), 2.0);
    // The shaft comes in from the side and above, its tip 2 mm over the surface near the groove
    // edge.
    let tip = Vector3::new(0.025, 0.02, 0.032);
    let tool = Cylinder::new(tip, tip + Vector3::new(-0.06, 0.03, 0.05), 0.0025).unwrap();
    let bare = r.render(&scene, &left, &right, &[], 7);
    let with_tool = r.render(&scene, &left, &right, &[tool], 7);
    for (camera, eye0, eye1) in [
        (&left, &bare.left, &with_tool.left),
        (&right, &bare.right, &with_tool.right),
    ] {
        let mut covered = 0;
        for k in 0..eye0.depth.len() {
            let ray = camera.pixel_ray(k / 640, k % 640);
            let entry = cylinder_entry(
                tool.start(),
                tool.end(),
                tool.radius(),
                &ray.origin,
                &ray.direction,
            );
            let expected = entry.is_some_and(|t| t < eye0.depth[k]);
            assert_eq!(eye1.tool[k], expected, "pixel {k}");
            if expected {
                covered += 1;
                assert_eq!(eye1.face[k], MISS);
                assert!(!eye1.marker[k]);
                assert!((eye1.depth[k] - entry.unwrap()).abs() < 1e-12);
            } else {
                assert_eq!(eye1.face[k], eye0.face[k]);
                assert_eq!(eye1.depth[k].to_bits(), eye0.depth[k].to_bits());
                assert_eq!(eye1.marker[k], eye0.marker[k]);
                assert_eq!(eye1.rgb[3 * k..3 * k + 3], eye0.rgb[3 * k..3 * k + 3]);
            }
        }
        assert!(covered > 2000, "the tool covers {covered} pixels");
        assert!(!eye0.tool.contains(&true));
    }
}

#[test]
fn the_marker_band_is_painted_in_material_coordinates() {
    let (mesh, crease) = phantom();
    let c = (crease[0] + crease[1]) / 2.0;
    let (left, right) = endoscope(c, 10.0, 0.10);
    let marker = band(&crease);
    let r = renderer(Some(marker), 0.0);
    // Deform: the band must follow the material, not stay where it was painted in space.
    let centre = Vector3::new(0.03, 0.025, 0.03);
    let x: Vec<Vector3<f64>> = mesh
        .vertices()
        .iter()
        .map(|p| {
            let w = (-(p - centre).xy().norm_squared() / (2.0 * 0.01f64.powi(2))).exp();
            p + Vector3::new(0.004, 0.001, -0.002) * (w * p.z / 0.03)
        })
        .collect();
    let scene = RaycastScene::with_state(&mesh, &x).unwrap();
    let frame = r.render(&scene, &left, &right, &[], 0);
    let image = scene.render(&left, 1).unwrap();
    let mut area = 0;
    for k in 0..image.face.len() {
        let f = image.face[k];
        assert_eq!(frame.left.face[k], f);
        if f == MISS {
            assert!(!frame.left.marker[k]);
            continue;
        }
        let material = scene.material_point(f as usize, &image.barycentric[k]);
        assert_eq!(
            frame.left.marker[k],
            marker.contains(&material),
            "pixel {k}"
        );
        let rgb = &frame.left.rgb[3 * k..3 * k + 3];
        if frame.left.marker[k] {
            area += 1;
            assert!(rgb[2] > rgb[0], "marker pixel {k} is {rgb:?}");
        } else {
            assert!(rgb[0] > rgb[2], "tissue pixel {k} is {rgb:?}");
        }
    }
    // DESIGN.md §7: a trial needs at least 200 marker pixels initially.
    assert!(area > 200, "marker area {area} px");
}

#[test]
fn stereo_pair_has_the_disparity_of_its_baseline() {
    let mesh = box_mesh([0.04, 0.03, 0.02], 0.005).unwrap();
    let scene = RaycastScene::new(&mesh);
    let (left, right) = endoscope(Vector3::new(0.02, 0.015, 0.02), 0.0, 0.1);
    let frame = renderer(None, 0.0).render(&scene, &left, &right, &[], 0);
    assert!((frame.light - Vector3::new(0.0225, 0.015, 0.12)).norm() < 1e-15);
    // The top at depth 0.1 m: disparity f·b/Z = 28 px, the right image is the left shifted left.
    let disparity = (F * BASELINE / 0.1).round() as usize;
    assert_eq!(disparity, 28);
    let mut compared = 0;
    for row in 0..480 {
        for col in disparity..640 {
            let (l, r) = (row * 640 + col, row * 640 + col - disparity);
            assert_eq!(
                frame.left.face[l] == MISS,
                frame.right.face[r] == MISS,
                "({row}, {col})"
            );
            if frame.left.face[l] != MISS {
                assert!((frame.left.depth[l] - 0.1).abs() < 1e-14);
                assert!((frame.right.depth[r] - 0.1).abs() < 1e-14);
                compared += 1;
            }
        }
    }
    assert!(compared > 30_000);
}

#[test]
fn noise_is_seeded_and_thread_independent() {
    let (mesh, crease) = phantom();
    let c = (crease[0] + crease[1]) / 2.0;
    let (left, right) = endoscope(c, 10.0, 0.10);
    let scene = RaycastScene::new(&mesh);
    let r = renderer(Some(band(&crease)), 2.0);
    let run = |threads: usize, frame: u64| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| r.render(&scene, &left, &right, &[], frame))
    };
    let a = run(1, 3);
    assert_eq!(a, run(2, 3));
    assert_eq!(a, run(3, 3));
    let b = run(2, 4);
    assert_ne!(a.left.rgb, b.left.rgb);
    assert_eq!(a.left.depth, b.left.depth);
    // The noise has the requested spread: left − right of two frames differ by √2·σ·N(0, 1).
    let diffs: Vec<f64> = a
        .left
        .rgb
        .iter()
        .zip(&b.left.rgb)
        .filter(|(p, q)| (10..245).contains(*p) && (10..245).contains(*q))
        .map(|(p, q)| *p as f64 - *q as f64)
        .collect();
    let var = diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64;
    assert!(
        (var.sqrt() / 2f64.sqrt() - 2.0).abs() < 0.15,
        "noise std {}",
        var.sqrt() / 2f64.sqrt()
    );
    let clean = renderer(Some(band(&crease)), 0.0);
    assert_eq!(
        clean.render(&scene, &left, &right, &[], 1).left.rgb,
        clean.render(&scene, &left, &right, &[], 2).left.rgb
    );
}

#[test]
fn bad_settings_are_rejected() {
    let bad_noise = SensorNoise {
        sigma: -1.0,
        seed: 0,
    };
    assert!(StereoRenderer::new(SurfaceTexture::default(), Shading::default(), bad_noise).is_err());
    let bad_shading = Shading {
        reference_distance: 0.0,
        ..Shading::default()
    };
    assert!(StereoRenderer::new(
        SurfaceTexture::default(),
        bad_shading,
        SensorNoise::default()
    )
    .is_err());
    let bad_texture = SurfaceTexture {
        base_color: [1.2, 0.0, 0.0],
        ..SurfaceTexture::default()
    };
    assert!(StereoRenderer::new(bad_texture, Shading::default(), SensorNoise::default()).is_err());
    assert!(Cylinder::new(Vector3::zeros(), Vector3::x(), -1.0).is_err());
}
