//! The trust-region Newton step by Steihaug–Toint truncated CG (Nocedal & Wright, Alg. 7.2;
//! Conn, Gould & Toint, Alg. 7.5.1): approximately minimises the quadratic model
//! m(s) = gᵀs + ½ sᵀHs over ‖s‖_M ≤ Δ, preconditioned by a (possibly stale) factorization M.
//! H may be indefinite: non-positive curvature met by the first direction is followed to the
//! boundary; met later, CG stops at its last iterate (the truncation of Nocedal & Wright,
//! Alg. 7.1: on the loop's reconstructed model, following it to the boundary gave steps the
//! model predicted badly, each rejected once). Either way Newton moves along directions of low
//! or negative curvature instead of creeping under a PSD-projected model (DESIGN.md §3).
use super::cg::dot;
use super::{Factorization, HessianMatrix, HessianPattern};

/// A step of the quadratic model and how CG ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TrustRegionStep {
    /// The step s (DOF order).
    pub step: Vec<f64>,
    /// −m(s) (J): the decrease the quadratic model predicts (≥ 0).
    pub predicted_decrease: f64,
    /// ‖s‖_M = √(sᵀMs).
    pub norm: f64,
    /// The radius the step was bounded by: the given one, or, when that was infinite and a
    /// direction of non-positive curvature was met, the one chosen (‖p₀‖_M beyond the last
    /// iterate, p₀ = M⁻¹(−g) the preconditioned steepest-descent step).
    pub radius: f64,
    /// Whether s lies on the boundary ‖s‖_M = radius.
    pub on_boundary: bool,
    /// Whether a direction of non-positive curvature was met (H is not positive definite); the
    /// step is then on the boundary (first direction) or the last iterate before it.
    pub negative_curvature: bool,
    /// CG iterations run.
    pub iterations: usize,
    /// Whether CG ended inside the region at relative residual ‖g + Hs‖ ≤ tolerance ‖g‖.
    pub converged: bool,
}

impl TrustRegionStep {
    /// Whether the step is one the trust-region method can use: inside and converged, or on
    /// the boundary (a CG stopped at its cap is neither).
    pub fn is_usable(&self) -> bool {
        self.converged || self.on_boundary || self.negative_curvature
    }
}

/// Steihaug–Toint CG from s = 0 for the model with gradient `gradient` (DOF order) and Hessian
/// `matrix`, radius `radius` in the M-norm (√J; infinite: unbounded until negative curvature),
/// to relative residual `tolerance` within `max_iterations`.
pub fn steihaug(
    pattern: &HessianPattern,
    matrix: &HessianMatrix,
    preconditioner: &Factorization,
    gradient: &[f64],
    radius: f64,
    tolerance: f64,
    max_iterations: usize,
) -> TrustRegionStep {
    let n = gradient.len();
    let mut step = TrustRegionStep {
        step: vec![0.0; n],
        predicted_decrease: 0.0,
        norm: 0.0,
        radius,
        on_boundary: false,
        negative_curvature: false,
        iterations: 0,
        converged: false,
    };
    let mut r: Vec<f64> = gradient.iter().map(|g| -g).collect();
    let r0_norm = dot(&r, &r).sqrt();
    if r0_norm == 0.0 {
        step.converged = true;
        return step;
    }
    let mut y = r.clone();
    preconditioner.solve_in_place(&mut y);
    let mut p = y.clone();
    let mut ry = dot(&r, &y);
    let first_step_norm = ry.sqrt();
    // M-norm recurrences: ‖s‖², sᵀMp and ‖p‖² (Conn, Gould & Toint §7.5.1).
    let (mut ss, mut sp, mut pp): (f64, f64, f64) = (0.0, 0.0, ry);
    let mut model = 0.0;
    let mut hp = vec![0.0; n];
    // The τ ≥ 0 with ‖s + τp‖_M = Δ.
    let to_boundary = |ss: f64, sp: f64, pp: f64, radius: f64| {
        (-sp + (sp * sp + pp * (radius * radius - ss)).max(0.0).sqrt()) / pp
    };
    while step.iterations < max_iterations {
        matrix.multiply(pattern, &p, &mut hp);
        let curvature = dot(&p, &hp);
        step.iterations += 1;
        if curvature <= 0.0 {
            step.negative_curvature = true;
            if step.iterations > 1 {
                break;
            }
            if !step.radius.is_finite() {
                step.radius = ss.sqrt() + first_step_norm;
            }
        }
        let alpha = ry / curvature;
        let crosses = || ss + 2.0 * alpha * sp + alpha * alpha * pp >= step.radius * step.radius;
        if step.negative_curvature || crosses() {
            let tau = to_boundary(ss, sp, pp, step.radius);
            for (s, p) in step.step.iter_mut().zip(&p) {
                *s += tau * p;
            }
            model += -tau * ry + 0.5 * tau * tau * curvature;
            step.on_boundary = true;
            step.norm = step.radius;
            break;
        }
        for i in 0..n {
            step.step[i] += alpha * p[i];
            r[i] -= alpha * hp[i];
        }
        model -= 0.5 * alpha * ry;
        ss += 2.0 * alpha * sp + alpha * alpha * pp;
        step.norm = ss.sqrt();
        if dot(&r, &r).sqrt() <= tolerance * r0_norm {
            step.converged = true;
            break;
        }
        y.copy_from_slice(&r);
        preconditioner.solve_in_place(&mut y);
        let ry_next = dot(&r, &y);
        let beta = ry_next / ry;
        for (p, y) in p.iter_mut().zip(&y) {
            *p = y + beta * *p;
        }
        sp = beta * (sp + alpha * pp);
        pp = ry_next + beta * beta * pp;
        ry = ry_next;
    }
    step.predicted_decrease = (-model).max(0.0);
    step
}
