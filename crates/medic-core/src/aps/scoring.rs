//! The APS score of one candidate (paper Eq. 12–14): the SVD J_avg = U Σ Vᵀ of the 2 × 3
//! Jacobian, u^w = the left singular vector with the larger |cos| to b^w = [1, 0], u^s = the
//! other one, and M = |cos(u^w, b^w)| σ^w − α |cos(u^s, b^s)| σ^s.
//!
//! The 2 × 2 left factor comes in closed form from G = J Jᵀ = [[a, b], [b, d]]: u₁ = (cos θ,
//! sin θ) with θ = ½ atan2(2b, a − d), u₂ = (−sin θ, cos θ), σ₁² = (a + d)/2 + √(((a − d)/2)² +
//! b²) and σ₂ = |r₁ × r₂| / σ₁ (r₁, r₂ the rows of J; Lagrange's identity det G = |r₁ × r₂|²
//! keeps σ₂ accurate when it is tiny). A repeated singular value gives θ = 0, i.e. U = I.
use nalgebra::{Matrix2x3, Vector2};

/// Singular values and left singular vectors of a 2 × 3 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingularDecomposition {
    /// σ₁ ≥ σ₂ ≥ 0 (units of the matrix).
    pub sigma: [f64; 2],
    /// u₁, u₂: orthonormal, u₁ paired with σ₁.
    pub u: [Vector2<f64>; 2],
}

/// The score of one candidate and its parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateScore {
    /// M (Eq. 14), in the units of J_avg (1/m of end-effector motion).
    pub value: f64,
    /// σ^w: the singular value paired with u^w.
    pub sigma_w: f64,
    /// σ^s: the singular value paired with u^s.
    pub sigma_s: f64,
    /// |cos(u^w, b^w)|.
    pub cos_w: f64,
    /// |cos(u^s, b^s)|.
    pub cos_s: f64,
    /// u^w (Eq. 13).
    pub u_w: Vector2<f64>,
    /// u^s (Eq. 13).
    pub u_s: Vector2<f64>,
}

/// The SVD's left half of `j` (Eq. 12), deterministic in the degenerate cases.
pub fn singular_decomposition(j: &Matrix2x3<f64>) -> SingularDecomposition {
    let (r1, r2) = (j.row(0).transpose(), j.row(1).transpose());
    let (a, d, b) = (r1.dot(&r1), r2.dot(&r2), r1.dot(&r2));
    let theta = 0.5 * (2.0 * b).atan2(a - d);
    let (sin, cos) = theta.sin_cos();
    let lambda = 0.5 * (a + d) + (0.5 * (a - d)).hypot(b);
    let sigma1 = lambda.sqrt();
    let sigma2 = if sigma1 > 0.0 {
        (r1.cross(&r2).norm() / sigma1).min(sigma1)
    } else {
        0.0
    };
    SingularDecomposition {
        sigma: [sigma1, sigma2],
        u: [Vector2::new(cos, sin), Vector2::new(-sin, cos)],
    }
}

/// M of a candidate with Jacobian `j` = J_avg (rows wedge, shear) and shear weight `alpha`
/// (Eq. 13–14). u^w is u₁ when |u₁ · b^w| ≥ |u₂ · b^w| (ties go to the larger singular value),
/// else u₂; u^s is the other one, so the two never coincide.
pub fn score(j: &Matrix2x3<f64>, alpha: f64) -> CandidateScore {
    let svd = singular_decomposition(j);
    let [u1, u2] = svd.u;
    let (w, s) = if u1.x.abs() >= u2.x.abs() {
        (0, 1)
    } else {
        (1, 0)
    };
    let (u_w, u_s) = (svd.u[w], svd.u[s]);
    let (sigma_w, sigma_s) = (svd.sigma[w], svd.sigma[s]);
    let (cos_w, cos_s) = (u_w.x.abs(), u_s.y.abs());
    CandidateScore {
        value: cos_w * sigma_w - alpha * cos_s * sigma_s,
        sigma_w,
        sigma_s,
        cos_w,
        cos_s,
        u_w,
        u_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn random_matrices() -> Vec<Matrix2x3<f64>> {
        let mut seed = 7u64;
        let mut random = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        (0..200)
            .map(|_| Matrix2x3::from_fn(|_, _| random()))
            .collect()
    }

    #[test]
    fn matches_nalgebra_svd() {
        for j in random_matrices() {
            let ours = singular_decomposition(&j);
            let svd = j.svd(true, false);
            let mut order: Vec<usize> = (0..2).collect();
            order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
            let u = svd.u.unwrap();
            for (k, &i) in order.iter().enumerate() {
                assert_relative_eq!(ours.sigma[k], svd.singular_values[i], max_relative = 1e-12);
                // Same vector up to sign.
                let dot = ours.u[k].dot(&u.column(i));
                assert_relative_eq!(dot.abs(), 1.0, epsilon = 1e-10);
            }
            // J Jᵀ u_k = σ_k² u_k.
            for k in 0..2 {
                let lhs = j * j.transpose() * ours.u[k];
                let rhs = ours.u[k] * ours.sigma[k].powi(2);
                assert!((lhs - rhs).norm() <= 1e-12 * (1.0 + ours.sigma[0].powi(2)));
            }
        }
    }

    #[test]
    fn tiny_second_singular_value_is_accurate() {
        // Rows nearly parallel: σ₂ / σ₁ ≈ 1e-9.
        let j = Matrix2x3::new(1.0, 2.0, 3.0, 2.0, 4.0, 6.0 + 1e-9);
        let ours = singular_decomposition(&j);
        let exact = j.row(0).cross(&j.row(1)).norm() / ours.sigma[0];
        assert_relative_eq!(ours.sigma[1], exact, max_relative = 1e-12);
        assert!(ours.sigma[1] > 0.0 && ours.sigma[1] < 1e-8);
    }

    #[test]
    fn score_of_axis_aligned_jacobians() {
        // Wedge row strong, shear weak: u^w = b^w, u^s = b^s.
        let j = Matrix2x3::new(3.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let s = score(&j, 0.1);
        assert_relative_eq!(s.value, 3.0 - 0.1, epsilon = 1e-15);
        assert_relative_eq!(s.sigma_w, 3.0);
        assert_relative_eq!(s.sigma_s, 1.0);
        // Shear row the strong one: u₁ = b^s, so u^w = u₂ with the smaller σ.
        let j = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 3.0, 0.0);
        let s = score(&j, 0.1);
        assert_relative_eq!(s.sigma_w, 1.0);
        assert_relative_eq!(s.sigma_s, 3.0);
        assert_relative_eq!(s.value, 1.0 - 0.3, epsilon = 1e-15);
        // Equal singular values: U = I by convention.
        let j = Matrix2x3::new(2.0, 0.0, 0.0, 0.0, 0.0, 2.0);
        let s = score(&j, 0.5);
        assert_eq!(s.u_w, Vector2::new(1.0, 0.0));
        assert_relative_eq!(s.value, 1.0, epsilon = 1e-15);
        // Zero Jacobian: zero score, u^w and u^s still distinct.
        let s = score(&Matrix2x3::zeros(), 0.1);
        assert_eq!(s.value, 0.0);
        assert_eq!(s.u_w.dot(&s.u_s), 0.0);
    }

    #[test]
    fn ties_in_direction_go_to_the_larger_singular_value() {
        // u₁ at 45°: |cos(u₁, b^w)| = |cos(u₂, b^w)|.
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let j = Matrix2x3::new(2.0 * c, 0.0, -c, 2.0 * c, 0.0, c);
        let s = score(&j, 0.1);
        assert_relative_eq!(s.sigma_w, 2.0, max_relative = 1e-12);
        assert_relative_eq!(s.sigma_s, 1.0, max_relative = 1e-12);
        assert!(s.u_w.dot(&s.u_s).abs() < 1e-15);
        // The score equals the formula with the paper's argmax, whatever vector it picks.
        let best_w = s.u_w.x.abs().max(s.u_s.x.abs());
        assert_relative_eq!(s.cos_w, best_w, max_relative = 1e-12);
    }

    #[test]
    fn invariant_under_input_axis_mirror_and_rotation() {
        // J_avg · R for an orthogonal R (a mirrored or rotated contact) has the same score.
        let mirror = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(-1.0, 1.0, 1.0));
        let rotation = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1).into_inner();
        for j in random_matrices().into_iter().take(20) {
            let base = score(&j, 0.1).value;
            assert_relative_eq!(score(&(j * mirror), 0.1).value, base, max_relative = 1e-12);
            assert_relative_eq!(
                score(&(j * rotation), 0.1).value,
                base,
                max_relative = 1e-10
            );
        }
    }
}
