//! J_O = ∂O/∂x against central finite differences at a smoothly deformed state of the groove
//! phantom, the APS averages, J_O·J_d, and the invariance of O under rigid motions.
use std::sync::Arc;

use medic_core::exposure::{Dissection, ExposureObjective, ExposureParams};
use medic_core::mesh::groove_phantom;
use nalgebra::{Matrix3, Rotation3, Vector3};

fn scene() -> (ExposureObjective, Vec<Vector3<f64>>) {
    let g = groove_phantom(65.0, [0.08, 0.05, 0.03], 0.015, 0.005).unwrap();
    let mesh = Arc::new(g.mesh);
    let x0 = mesh.vertices().to_vec();
    let target = Dissection::new(
        mesh,
        &x0,
        Vector3::new(0.04, 0.011, 0.015),
        Vector3::new(0.04, 0.037, 0.015),
    )
    .unwrap();
    let objective = ExposureObjective::new(target, &x0, ExposureParams::default()).unwrap();
    (objective, deformed(&x0))
}

/// A smooth deformation of about 1 mm (strains of a few per cent): every value and every
/// term of J_O is generic there (shear ≠ 1, stretch ≠ 1).
fn deformed(x0: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    x0.iter()
        .map(|p| {
            p + Vector3::new(
                (40.0 * p.y + 20.0 * p.z).sin(),
                (30.0 * p.x).cos() * (50.0 * p.z).sin(),
                0.8 * (25.0 * p.x + 35.0 * p.y).sin(),
            ) * 1e-3
        })
        .collect()
}

#[test]
fn jacobian_matches_central_differences() {
    let (objective, x) = scene();
    let obs = objective.observe(&x).unwrap();
    assert!(obs.valid.iter().all(|&v| v));
    let n = objective.n_pairs();
    assert!(obs.values[n..2 * n].iter().all(|&s| s < 1.0 - 1e-6));
    let jacobian = objective.jacobian(&x).unwrap();
    assert_eq!((jacobian.n_rows(), jacobian.n_cols()), (60, 3 * x.len()));
    for i in 0..60 {
        assert!(jacobian.row(i).0.len() <= 36);
        assert!(jacobian.row(i).0.windows(2).all(|w| w[0] < w[1]));
    }
    let dense = jacobian.to_dense();
    let h = 1e-7;
    let cols = 3 * x.len();
    let mut fd = vec![0.0; 60 * cols];
    let mut shifted = x.clone();
    for col in 0..cols {
        let (v, axis) = (col / 3, col % 3);
        shifted[v][axis] = x[v][axis] + h;
        let plus = objective.observe(&shifted).unwrap().values;
        shifted[v][axis] = x[v][axis] - h;
        let minus = objective.observe(&shifted).unwrap().values;
        shifted[v][axis] = x[v][axis];
        for row in 0..60 {
            fd[row * cols + col] = (plus[row] - minus[row]) / (2.0 * h);
        }
    }
    let max_abs = dense.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let max_diff = dense
        .iter()
        .zip(&fd)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    let frobenius = |a: &[f64]| a.iter().map(|v| v * v).sum::<f64>().sqrt();
    let diff: Vec<f64> = dense.iter().zip(&fd).map(|(a, b)| a - b).collect();
    let relative = frobenius(&diff) / frobenius(&dense);
    println!(
        "J_O vs central differences: max |diff| / max |J| = {:.2e}, relative Frobenius = \
         {relative:.2e}, max |J| = {max_abs:.3e} 1/m",
        max_diff / max_abs
    );
    assert!(max_diff / max_abs <= 1e-6);
    assert!(relative <= 1e-6);
    // Per group too, so a small group cannot hide behind a large one.
    for group in 0..4 {
        let rows = group * n * cols..(group + 1) * n * cols;
        let rel = frobenius(&diff[rows.clone()]) / frobenius(&dense[rows]);
        assert!(rel <= 1e-6, "group {group}: {rel:.2e}");
    }
}

#[test]
fn averages_are_the_means_of_the_valid_rows_and_jd_product_matches_dense() {
    let (objective, x) = scene();
    let jacobian = objective.jacobian(&x).unwrap();
    let dense = jacobian.to_dense();
    let cols = jacobian.n_cols();
    let average = objective.average_jacobian(&x).unwrap();
    assert_eq!((average.wedge_rows, average.shear_rows), (15, 15));
    for (group, row) in [(0, &average.wedge), (1, &average.shear)] {
        let mut mean = vec![0.0; cols];
        for i in group * 15..(group + 1) * 15 {
            for c in 0..cols {
                mean[c] += dense[i * cols + c] / 15.0;
            }
        }
        let mut from_sparse = vec![0.0; cols];
        for (&c, &v) in row.indices.iter().zip(&row.values) {
            from_sparse[c] = v;
        }
        for c in 0..cols {
            assert!((mean[c] - from_sparse[c]).abs() <= 1e-12 * mean[c].abs().max(1.0));
        }
    }
    let blocks: Vec<Matrix3<f64>> = (0..x.len())
        .map(|v| Matrix3::from_fn(|r, c| ((v * 9 + r * 3 + c) as f64 * 0.37).sin()))
        .collect();
    let product = jacobian.mul_vertex_blocks(&blocks).unwrap();
    for i in 0..60 {
        for a in 0..3 {
            let expected: f64 = (0..cols)
                .map(|c| dense[i * cols + c] * blocks[c / 3][(c % 3, a)])
                .sum();
            assert!((product[i][a] - expected).abs() <= 1e-12 * expected.abs().max(1.0));
        }
    }
    assert!(jacobian.mul_vertex_blocks(&blocks[1..]).is_err());
}

#[test]
fn rigid_motion_leaves_every_value_unchanged() {
    let (objective, x) = scene();
    let rotation = Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(1.0, 2.0, 3.0)),
        0.7,
    );
    let translation = Vector3::new(0.1, -0.05, 0.2);
    let moved: Vec<Vector3<f64>> = x.iter().map(|p| rotation * p + translation).collect();
    let (a, b) = (
        objective.observe(&x).unwrap(),
        objective.observe(&moved).unwrap(),
    );
    assert_eq!(a.valid, b.valid);
    let worst = a
        .values
        .iter()
        .zip(&b.values)
        .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
    println!("rigid motion: max |ΔO| = {worst:.2e}");
    assert!(worst <= 1e-12);
    // J_O rotates with the state: ∂O/∂x' = ∂O/∂x Rᵀ per vertex.
    let (ja, jb) = (
        objective.jacobian(&x).unwrap().to_dense(),
        objective.jacobian(&moved).unwrap().to_dense(),
    );
    let cols = 3 * x.len();
    let r = rotation.matrix();
    for i in 0..60 {
        for v in 0..x.len() {
            let row = |j: &[f64]| {
                nalgebra::RowVector3::new(
                    j[i * cols + 3 * v],
                    j[i * cols + 3 * v + 1],
                    j[i * cols + 3 * v + 2],
                )
            };
            let diff = (row(&ja) * r.transpose() - row(&jb)).norm();
            assert!(diff <= 1e-9 * row(&ja).norm().max(1.0));
        }
    }
}
