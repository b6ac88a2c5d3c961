//! The rotation of the polar decomposition A = R S (R ∈ SO(3), S symmetric), used by shape
//! matching (DESIGN.md §3: R_t = polar(A_t)).
use nalgebra::{Matrix3, Vector3};

/// Below this det(A / ‖A‖_F) the SVD decides (inverted or flat tets).
const NEAR_SINGULAR: f64 = 1e-10;
const MAX_MANIFOLD_STEPS: usize = 8;
const MAX_HIGHAM_STEPS: usize = 40;
/// A manifold Newton step (rad, on A / ‖A‖_F) this small ends the iteration: the quadratic
/// rate leaves an error of its square, below double-precision rounding.
const FINAL_STEP: f64 = 1e-8;

/// The rotation closest to `a` in the Frobenius norm (the polar factor when det A > 0).
///
/// `guess` is a rotation near the answer (the previous one for a warm start, or identity).
/// From it, Newton's method on SO(3) solves the optimality condition "Rᵀ A symmetric":
/// with M = Rᵀ A, S = sym(M), G = tr(S) I − S, the step ω = G⁻¹ axial(M − Mᵀ) is applied as
/// R ← R · cay(ω) (the derivative formula of DESIGN.md §3 in reverse), converging quadratically
/// in one or two steps from a warm start (the last one shorter than [`FINAL_STEP`]). A guess
/// too far off (G not positive definite) falls back to Higham's iteration X ← ½(X + X⁻ᵀ) on A,
/// and inverted or nearly singular A to the SVD with the sign of the smallest singular
/// direction flipped.
pub fn polar_rotation(a: &Matrix3<f64>, guess: &Matrix3<f64>) -> Matrix3<f64> {
    let scale_squared = a.norm_squared();
    if scale_squared == 0.0 {
        return *guess;
    }
    if !regular(a, scale_squared) {
        return svd_rotation(a);
    }
    let a = a * scale_squared.sqrt().recip();
    manifold_newton(&a, guess).unwrap_or_else(|| higham(&a))
}

/// One manifold Newton step of [`polar_rotation`] from `rotation` towards polar(`a`): the error
/// left is of the order of the square of the step, so iterating it alongside a slowly changing
/// `a` (XPBD iterations) tracks the polar factor. Falls back to [`polar_rotation`] where the
/// step is not defined (G not positive definite, nearly singular or inverted `a`).
pub fn polar_rotation_step(a: &Matrix3<f64>, rotation: &Matrix3<f64>) -> Matrix3<f64> {
    // No re-orthogonalisation: the drift of one product is at rounding, and every solve
    // starts from `polar_rotation`, which removes it. The step is scale-invariant, so `a` is
    // not normalised.
    let scale_squared = a.norm_squared();
    if regular(a, scale_squared) {
        if let Some((step, _)) = manifold_step(a, rotation, scale_squared) {
            return step;
        }
    }
    polar_rotation(a, rotation)
}

/// Whether the iterations apply to `a` (‖a‖²_F = `scale_squared`): det(a / ‖a‖_F) >
/// NEAR_SINGULAR, tested on squares so that `a` need not be normalised (not for zero, nearly
/// singular or inverted `a`).
#[inline]
fn regular(a: &Matrix3<f64>, scale_squared: f64) -> bool {
    let determinant = a.determinant();
    determinant > 0.0 && determinant.powi(2) > NEAR_SINGULAR.powi(2) * scale_squared.powi(3)
}

/// Newton on SO(3) from `guess`; `None` when G loses definiteness or it does not settle.
fn manifold_newton(a: &Matrix3<f64>, guess: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let mut r = *guess;
    for _ in 0..MAX_MANIFOLD_STEPS {
        let (next, step) = manifold_step(a, &r, 1.0)?;
        r = next;
        if step <= FINAL_STEP {
            // Quadratic convergence: what is left after this step is O(|ω|²), below rounding.
            return Some(reorthogonalised(&r));
        }
    }
    None
}

/// R · cay(ω) with ω = G⁻¹ axial(M − Mᵀ), M = Rᵀ A, and |ω| (rad); `None` when G is not
/// positive definite. `scale_squared` = ‖A‖²_F (1 for a normalised A).
#[inline]
fn manifold_step(
    a: &Matrix3<f64>,
    r: &Matrix3<f64>,
    scale_squared: f64,
) -> Option<(Matrix3<f64>, f64)> {
    let m = r.transpose() * a;
    let u = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    );
    if u.norm_squared() <= 1e-30 * scale_squared {
        return Some((*r, 0.0));
    }
    // G = tr(S) I − S, S = sym(M): symmetric, so six entries.
    let trace = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
    let (g00, g11, g22) = (trace - m[(0, 0)], trace - m[(1, 1)], trace - m[(2, 2)]);
    let g01 = -0.5 * (m[(0, 1)] + m[(1, 0)]);
    let g02 = -0.5 * (m[(0, 2)] + m[(2, 0)]);
    let g12 = -0.5 * (m[(1, 2)] + m[(2, 1)]);
    // Positive definite by its leading minors (Sylvester); G⁻¹ = adj(G) / det G.
    let c00 = g11 * g22 - g12 * g12;
    let c01 = g02 * g12 - g01 * g22;
    let c02 = g01 * g12 - g02 * g11;
    let minor = g00 * g11 - g01 * g01;
    let determinant = g00 * c00 + g01 * c01 + g02 * c02;
    if !(g00 > 0.0 && minor > 0.0 && determinant > 0.0) {
        return None;
    }
    let c11 = g00 * g22 - g02 * g02;
    let c12 = g01 * g02 - g00 * g12;
    let adjugate = Matrix3::new(c00, c01, c02, c01, c11, c12, c02, c12, minor);
    let omega = adjugate * u * determinant.recip();
    Some((r * cayley(&omega), omega.norm()))
}

/// One Newton–Schulz step R (3I − RᵀR) / 2: undoes the slow drift from orthogonality that
/// products of rotations (warm starts over many solves) accumulate.
fn reorthogonalised(r: &Matrix3<f64>) -> Matrix3<f64> {
    r * (Matrix3::identity() * 3.0 - r.transpose() * r) * 0.5
}

/// The Cayley map (I − [ω/2]×)⁻¹ (I + [ω/2]×): a rotation equal to exp([ω]×) to second order.
#[inline]
fn cayley(omega: &Vector3<f64>) -> Matrix3<f64> {
    let h = omega * 0.5;
    let hh = h.norm_squared();
    // (I − K)⁻¹ (I + K) = I + 2 (K + K²) / (1 + |h|²) for K = [h]×, K² = h hᵀ − |h|² I.
    let c = 2.0 / (1.0 + hh);
    Matrix3::identity() * (1.0 - c * hh) + (h.cross_matrix() + h * h.transpose()) * c
}

/// Higham's scaled Newton iteration for the orthogonal polar factor of `a` (det a > 0).
fn higham(a: &Matrix3<f64>) -> Matrix3<f64> {
    let mut x = *a;
    for step in 0..MAX_HIGHAM_STEPS {
        let Some(inverse) = x.try_inverse() else {
            return svd_rotation(a);
        };
        // Frobenius-norm scaling in the first steps; unscaled later for the quadratic rate.
        let gamma = if step < 3 {
            (inverse.norm() / x.norm()).sqrt()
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
    x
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
    use nalgebra::{Rotation3, Unit};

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
    fn far_guess_falls_back_and_still_converges() {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.0, 1.0, 1.0)), 3.0);
        let a = r.matrix() * Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 0.5));
        let found = polar_rotation(&a, &Matrix3::identity());
        assert_rotation(&found);
        assert_relative_eq!(found, *r.matrix(), epsilon = 1e-13);
    }

    #[test]
    fn one_step_squares_the_error() {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(1.0, -1.0, 2.0)), 0.7);
        let s = Matrix3::new(1.2, 0.1, 0.0, 0.1, 0.9, 0.2, 0.0, 0.2, 1.05);
        let a = r.matrix() * s;
        let exact = polar_rotation(&a, &Matrix3::identity());
        let mut guess = exact * Rotation3::from_scaled_axis(Vector3::new(1e-3, -2e-3, 1e-3));
        let mut errors = vec![(guess - exact).norm()];
        for _ in 0..2 {
            guess = polar_rotation_step(&a, &guess);
            errors.push((guess - exact).norm());
        }
        println!("errors after 0, 1, 2 steps: {errors:?}");
        assert!(errors[1] <= 10.0 * errors[0].powi(2), "{errors:?}");
        assert!(errors[2] <= 1e-14, "{errors:?}");
        assert_rotation(&guess);
    }

    #[test]
    fn inverted_matrix_gives_closest_rotation() {
        let a = Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, -0.5));
        let r = polar_rotation(&a, &Matrix3::identity());
        assert_rotation(&r);
        assert_relative_eq!(r, Matrix3::identity(), epsilon = 1e-14);
    }
}
