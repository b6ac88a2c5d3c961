//! Feature points on the V-groove phantom (DESIGN.md §4, §7): the rings around the crease land
//! on the planar walls at distance r, the pair is ordered along +d, the initial wedge is the
//! groove's opening angle, and a convex ridge is flagged reflex.
use std::sync::Arc;

use approx::assert_relative_eq;
use medic_core::exposure::{Dissection, ExposureObjective, ExposureParams};
use medic_core::mesh::groove_phantom;
use nalgebra::Vector3;

const SIZE: [f64; 3] = [0.08, 0.05, 0.03];
const DEPTH: f64 = 0.015;

fn objective(angle: f64, y1: f64, y2: f64, x: f64, z: f64) -> ExposureObjective {
    let g = groove_phantom(angle, SIZE, DEPTH, 0.005).unwrap();
    let mesh = Arc::new(g.mesh);
    let x0 = mesh.vertices().to_vec();
    let target =
        Dissection::new(mesh, &x0, Vector3::new(x, y1, z), Vector3::new(x, y2, z)).unwrap();
    ExposureObjective::new(target, &x0, ExposureParams::default()).unwrap()
}

#[test]
fn crease_rings_land_on_the_walls_at_the_opening_angle() {
    // y 10→40 mm puts k = 0, ½, 1 on vertex rows of the 5 mm grid; 11→37 mm avoids them.
    for angle in [45.0f64, 65.0, 80.0] {
        for (y1, y2) in [(0.01, 0.04), (0.011, 0.037)] {
            let obj = objective(angle, y1, y2, 0.04, SIZE[2] - DEPTH);
            let x0 = obj.dissection().mesh().vertices().to_vec();
            let obs = obj.observe(&x0).unwrap();
            let half = (angle / 2.0).to_radians();
            let n = obj.n_pairs();
            assert_eq!(n, 15);
            for (i, pair) in obj.pairs().iter().enumerate() {
                assert_eq!(pair.radius, [3e-3, 6e-3, 9e-3][i % 3]);
                assert_eq!(pair.k, [0.0, 0.25, 0.5, 0.75, 1.0][i / 3]);
                let f = pair.features.as_ref().unwrap();
                assert!(!f.reflex);
                let c = Vector3::new(0.04, y1 + (y2 - y1) * pair.k, SIZE[2] - DEPTH);
                let left = c + Vector3::new(-half.sin(), 0.0, half.cos()) * pair.radius;
                let right = c + Vector3::new(half.sin(), 0.0, half.cos()) * pair.radius;
                // (v − c) × (w − c) along +d = +y puts v on the −x wall.
                assert_relative_eq!(obs.v[i], left, epsilon = 1e-15);
                assert_relative_eq!(obs.w[i], right, epsilon = 1e-15);
                assert_relative_eq!(f.initial_angle.to_degrees(), angle, epsilon = 1e-9);
                assert_relative_eq!(obs.wedge_angle[i].to_degrees(), angle, epsilon = 1e-9);
                assert_relative_eq!(obs.values[i], angle.to_radians().cos(), epsilon = 1e-12);
                assert_relative_eq!(obs.values[n + i], 1.0, epsilon = 1e-12);
                assert_relative_eq!(obs.values[2 * n + i], 1.0, epsilon = 1e-12);
                assert_relative_eq!(obs.values[3 * n + i], 1.0, epsilon = 1e-12);
                let wedge_target = (angle + 45.0).min(170.0).to_radians().cos();
                assert_relative_eq!(obj.target()[i], wedge_target, epsilon = 1e-12);
                assert_eq!(obj.target()[n + i], 1.0);
                assert_eq!(obj.target()[2 * n + i], 1.5);
            }
            assert!(obs.valid.iter().all(|&v| v));
            assert!(obs.reasons.iter().all(Option::is_none));
            let error = obj.error(&x0).unwrap();
            for i in 0..n {
                assert_relative_eq!(
                    error[i],
                    (angle + 45.0).to_radians().cos() - angle.to_radians().cos(),
                    epsilon = 1e-12
                );
                assert_relative_eq!(error[n + i], 0.0, epsilon = 1e-12);
                assert_relative_eq!(error[2 * n + i], 0.5, epsilon = 1e-12);
            }
        }
    }
}

#[test]
fn reversed_target_swaps_the_sides() {
    let forward = objective(65.0, 0.011, 0.037, 0.04, SIZE[2] - DEPTH);
    let backward = objective(65.0, 0.037, 0.011, 0.04, SIZE[2] - DEPTH);
    let x0 = forward.dissection().mesh().vertices().to_vec();
    let (a, b) = (
        forward.observe(&x0).unwrap(),
        backward.observe(&x0).unwrap(),
    );
    for i in 0..15 {
        // Pair i of the reversed target sits at k' = 1 − k: its v is on the +x wall.
        let j = (4 - i / 3) * 3 + i % 3;
        assert_relative_eq!(a.v[i], b.w[j], epsilon = 1e-15);
        assert_relative_eq!(a.w[i], b.v[j], epsilon = 1e-15);
    }
}

#[test]
fn convex_groove_edge_is_flagged_reflex() {
    let angle = 45.0f64;
    let edge = 0.04 - DEPTH * (angle / 2.0).to_radians().tan();
    let obj = objective(angle, 0.011, 0.037, edge, SIZE[2]);
    let x0 = obj.dissection().mesh().vertices().to_vec();
    let obs = obj.observe(&x0).unwrap();
    // The tissue-side angle between the flat top and the wall: 180° − (90° − θ/2).
    for (i, pair) in obj.pairs().iter().enumerate() {
        let f = pair.features.as_ref().unwrap();
        assert!(f.reflex, "pair {i} is on a convex ridge");
        assert_relative_eq!(
            obs.wedge_angle[i].to_degrees(),
            90.0 + angle / 2.0,
            epsilon = 1e-9
        );
    }
}
