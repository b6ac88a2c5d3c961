//! The rotation of the polar decomposition A = R S (R ∈ SO(3), S symmetric), used by shape
//! matching (DESIGN.md §3: R_t = polar(A_t)).
use nalgebra::Matrix3;

/// Below this |det| (relative to ‖A‖³) Newton's iteration is not used and the SVD decides.
const NEAR_SINGULAR: f64 = 1e-10;
const MAX_NEWTON_STEPS: usize = 40;

/// The rotation closest to `a` in the Frobenius norm (the polar factor when det A > 0).
///
/// `guess` is a rotation near the answer (the previous one for a warm start, or identity):
/// Newton's iteration X ← ½(X + X⁻ᵀ) runs on Gᵀ A, which is close to symmetric positive
/// definite when G is close, and converges quadratically to round-off. Inverted or nearly
/// singular A falls back to the SVD with the sign of the smallest singular direction flipped.
pub fn polar_rotation(a: &Matrix3<f64>, guess: &Matrix3<f64>) -> Matrix3<f64> {
    // ‖R S‖_F = ‖S‖_F: dividing by ‖A‖_F / √3 gives det ≈ 1 when S is close to isotropic.
    let scale = a.norm() / 3f64.sqrt();
    if scale == 0.0 {
        return *guess;
    }
    let mut x = guess.transpose() * a / scale;
    if x.determinant() <= NEAR_SINGULAR {
        return svd_rotation(a);
    }
    for _ in 0..MAX_NEWTON_STEPS {
        let Some(inverse) = x.try_inverse() else {
            return svd_rotation(a);
        };
        // Determinant scaling speeds up the first steps from a poor guess; near convergence
        // (det ≈ 1) plain Newton keeps its quadratic rate.
        let det = x.determinant();
        let gamma = if (det - 1.0).abs() > 1e-2 {
            1.0 / det.abs().cbrt()
        } else {
            1.0
        };
        let next = (x * gamma + inverse.transpose() / gamma) * 0.5;
        let change = (next - x).norm();
        x = next;
        if change <= 1e-15 {
            break;
        }
    }
    guess * x
}

fn svd_rotation(a: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = a.svd(true, true);
    let (mut u, v_t) = (svd.u.expect("requested"), svd.v_t.expect("requested"));
    if (u * v_t).determinant() < 0.0 {
        // nalgebra sorts singular values in decreasing order: flip the smallest direction.
        let mut column = u.column_mut(2);
        column *= -1.0;
    }
    u * v_t
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Rotation3, Unit, Vector3};

    fn assert_rotation(r: &Matrix3<f64>) {
        assert_relative_eq!(r.transpose() * r, Matrix3::identity(), epsilon = 1e-14);
        assert_relative_eq!(r.determinant(), 1.0, epsilon = 1e-14);
    }

    #[test]
    fn recovers_rotation_of_stretched_matrix() {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(1.0, 2.0, 0.5)), 1.1);
        let s = Matrix3::new(1.3, 0.2, 0.1, 0.2, 0.8, -0.05, 0.1, -0.05, 1.1);
        let a = r.matrix() * s;
        for guess in [Matrix3::identity(), *r.matrix()] {
            let found = polar_rotation(&a, &guess);
            assert_rotation(&found);
            assert_relative_eq!(found, *r.matrix(), epsilon = 1e-13);
        }
    }

    #[test]
    fn symmetric_factor_is_symmetric_positive() {
        let a = Matrix3::new(0.9, -0.4, 0.3, 0.5, 1.2, 0.1, -0.2, 0.3, 0.7);
        let r = polar_rotation(&a, &Matrix3::identity());
        let s = r.transpose() * a;
        assert_relative_eq!(s, s.transpose(), epsilon = 1e-13);
        assert!(s.symmetric_eigenvalues().iter().all(|&l| l > 0.0));
    }

    #[test]
    fn inverted_matrix_gives_closest_rotation() {
        let a = Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, -0.5));
        let r = polar_rotation(&a, &Matrix3::identity());
        assert_rotation(&r);
        assert_relative_eq!(r, Matrix3::identity(), epsilon = 1e-14);
    }
}
