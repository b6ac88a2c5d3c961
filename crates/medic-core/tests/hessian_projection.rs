//! The per-element PSD-projected shape-matching Hessian (DESIGN.md §3, the loop's J_d fall-back
//! and Newton's preconditioner) against a brute-force reference: the exact 12 × 12 element
//! Hessian with its negative eigenvalues set to zero (nalgebra's dense eigensolver).
mod common;

use common::{box_scene, simulator, squashed};
use medic_core::dynamics::Method;
use nalgebra::{DMatrix, Matrix3, Vector3};

/// The 12 × 12 matrix of an element's 4 × 4 blocks.
fn dense(blocks: &[[Matrix3<f64>; 4]; 4]) -> DMatrix<f64> {
    DMatrix::from_fn(12, 12, |r, c| blocks[r / 3][c / 3][(r % 3, c % 3)])
}

/// `matrix` with its negative eigenvalues clamped to zero.
fn psd_projection(matrix: &DMatrix<f64>) -> DMatrix<f64> {
    let eigen = matrix.clone().symmetric_eigen();
    let clamped = eigen.eigenvalues.map(|l| l.max(0.0));
    &eigen.eigenvectors * DMatrix::from_diagonal(&clamped) * eigen.eigenvectors.transpose()
}

#[test]
fn projected_element_hessians_are_the_psd_projections_of_the_exact_ones() {
    let (mesh, fixed) = box_scene();
    let sim = simulator(&mesh, &fixed, Method::Newton);
    let shape = &sim.energy_terms().shape;
    // The squashed box (indefinite exact Hessian) and a sheared, stretched one.
    let sheared: Vec<Vector3<f64>> = mesh
        .vertices()
        .iter()
        .map(|v| Vector3::new(v.x + 0.8 * v.z, 1.3 * v.y, 0.7 * v.z))
        .collect();
    let (mut indefinite, mut checked) = (0, 0);
    for x in [squashed(&mesh), sheared] {
        for t in 0..mesh.tets().len() {
            let rotation = shape.rotation(&x, t, &Matrix3::identity());
            let exact = dense(&shape.hessian(&x, t, &rotation, false));
            let projected = dense(&shape.hessian(&x, t, &rotation, true));
            let scale = exact.norm();
            let lowest = exact.clone().symmetric_eigen().eigenvalues.min();
            if lowest < -1e-9 * scale {
                indefinite += 1;
            }
            let error = (&projected - psd_projection(&exact)).norm();
            assert!(
                error <= 1e-9 * scale,
                "tet {t}: projected differs from the PSD projection by {error:.3e} (‖H‖ {scale:.3e})"
            );
            checked += 1;
        }
    }
    assert!(
        indefinite >= checked / 20,
        "only {indefinite} of {checked} element Hessians were indefinite: the projection is barely exercised"
    );
}
