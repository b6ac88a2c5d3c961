//! Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations (Golub & Van Loan,
//! Matrix Computations, §8.5): the projected shape-matching Hessian needs one per strained
//! tet, and for 3×3 the rotations updating two rows and columns in place cost a fraction of a
//! general tridiagonal QR (nalgebra's `symmetric_eigen`, about 30 % of a projected assembly).
use nalgebra::{Matrix3, Vector3};

/// Sweeps (three rotations each) before giving up; Jacobi converges quadratically, so a 3×3
/// needs about four.
const MAX_SWEEPS: usize = 16;
/// Beyond this |θ| the rotation's tangent is 1/(2θ) (θ² stays finite below it).
const HUGE: f64 = 1e150;

/// Eigenvalues (unordered) and the orthogonal matrix whose columns are the matching unit
/// eigenvectors of the symmetric part of `m`, so that m = V diag(λ) Vᵀ to rounding.
pub fn symmetric_eigen(m: &Matrix3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let mut a = m.symmetric_part();
    let mut v = Matrix3::identity();
    let total = a.norm_squared();
    for _ in 0..MAX_SWEEPS {
        let off = a[(1, 0)].powi(2) + a[(2, 0)].powi(2) + a[(2, 1)].powi(2);
        if off <= f64::EPSILON.powi(2) * total {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            rotate(&mut a, &mut v, p, q);
        }
    }
    (a.diagonal(), v)
}

/// The Jacobi rotation J in the (p, q) plane that zeroes a_pq: A ← Jᵀ A J, V ← V J.
fn rotate(a: &mut Matrix3<f64>, v: &mut Matrix3<f64>, p: usize, q: usize) {
    let apq = a[(p, q)];
    if apq == 0.0 {
        return;
    }
    // tan of the rotation angle, the smaller root of t² + 2θt − 1 = 0 (|angle| ≤ π/4); for
    // huge θ (θ² would overflow) t = 1/(2θ) to rounding.
    let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
    let t = if theta.abs() < HUGE {
        theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
    } else {
        0.5 / theta
    };
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    a[(p, p)] -= t * apq;
    a[(q, q)] += t * apq;
    a[(p, q)] = 0.0;
    a[(q, p)] = 0.0;
    let r = 3 - p - q;
    let (arp, arq) = (a[(r, p)], a[(r, q)]);
    a[(r, p)] = c * arp - s * arq;
    a[(p, r)] = a[(r, p)];
    a[(r, q)] = s * arp + c * arq;
    a[(q, r)] = a[(r, q)];
    for k in 0..3 {
        let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
        v[(k, p)] = c * vkp - s * vkq;
        v[(k, q)] = s * vkp + c * vkq;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// max |m − V diag(λ) Vᵀ| and max |VᵀV − I|, relative to max |m|.
    fn errors(m: &Matrix3<f64>) -> (f64, f64) {
        let (values, vectors) = symmetric_eigen(m);
        let scale = m.abs().max().max(f64::MIN_POSITIVE);
        let rebuilt = vectors * Matrix3::from_diagonal(&values) * vectors.transpose();
        let orthogonality = vectors.transpose() * vectors - Matrix3::identity();
        ((m - rebuilt).abs().max() / scale, orthogonality.abs().max())
    }

    #[test]
    fn matches_nalgebras_eigenvalues_on_pseudo_random_matrices() {
        for i in 0..200 {
            let entry = |k: usize| ((i * 7919 + k * 104_729) % 2001) as f64 / 1000.0 - 1.0;
            let b = Matrix3::from_fn(|r, c| entry(3 * r + c));
            let m = b + b.transpose();
            let (mut ours, _) = symmetric_eigen(&m);
            let mut reference = m.symmetric_eigenvalues();
            ours.as_mut_slice().sort_by(f64::total_cmp);
            reference.as_mut_slice().sort_by(f64::total_cmp);
            assert!(
                (ours - reference).abs().max() <= 1e-13 * m.abs().max(),
                "{m}"
            );
            let (rebuilt, orthogonality) = errors(&m);
            assert!(
                rebuilt <= 1e-14 && orthogonality <= 1e-14,
                "{rebuilt:e} {orthogonality:e}"
            );
        }
    }

    #[test]
    fn repeated_and_nearly_repeated_eigenvalues_and_diagonal_matrices() {
        let rotation = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.2).into_inner();
        for values in [
            [1.0, 1.0, 1.0],
            [1.0, 1.0, 2.0],
            [1.0, 1.0 + 1e-12, 1.0 - 1e-12],
            [0.0, 0.0, 3.0],
            [-2.0, 1e-300, 5e8],
        ] {
            let d = Matrix3::from_diagonal(&Vector3::from(values));
            for m in [d, rotation * d * rotation.transpose()] {
                let (rebuilt, orthogonality) = errors(&m);
                assert!(rebuilt <= 1e-14 && orthogonality <= 1e-14, "{m}");
            }
        }
        assert_eq!(symmetric_eigen(&Matrix3::zeros()).0, Vector3::zeros());
    }
}
