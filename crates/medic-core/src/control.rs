//! The PD visual-servoing law (paper Eq. 3–4; DESIGN.md §4 "Control").
//!
//! With J = J_O J_d (4P × 3: the exposure values' derivative with respect to the end-effector
//! position, rows in the order [Θᵉ, Θˢ, Λᵛ, Λʷ] of P pairs each), row weights W (the group
//! weight, 0 on rows that are not valid) and the damped Gauss–Newton operator
//! G = (JᵀWJ + λ²I)⁻¹ JᵀW with λ² = `damping` · λ_max(JᵀWJ),
//! Δp = K_p G 𝓔_t + K_d G (𝓔_t − 𝓔_{t−1}), then clamped to ‖Δp‖ ≤ `max_step`.
//! K_p and K_d are dimensionless fractions of the damped Gauss–Newton step; the paper's
//! K_p = 3e-4, K_d = 1e-5 belong to its unstated scaling.
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use thiserror::Error;

/// The smallest `max_step` accepted (m): a nanometre, far below any arm's resolution; below it
/// (denormal steps) rounding can carry the clamped step past the limit.
pub const MIN_MAX_STEP: f64 = 1e-9;

/// Errors of the control law.
#[derive(Debug, Error)]
pub enum ControlError {
    /// A bad parameter.
    #[error("invalid control parameter: {0}")]
    InvalidParameter(String),
    /// Error, Jacobian and mask that do not fit together or hold non-finite values.
    #[error("invalid control input: {0}")]
    InvalidInput(String),
}

/// Gains, weights and termination tests of the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlParams {
    /// K_p: fraction of the damped Gauss–Newton step taken on the error (dimensionless, > 0).
    pub kp: f64,
    /// K_d: fraction taken on the error's change since the last step (dimensionless, ≥ 0).
    pub kd: f64,
    /// Row weights of the wedge, shear and stretch (both Λᵛ and Λʷ) groups, each ≥ 0.
    pub weights: [f64; 3],
    /// λ² / λ_max(JᵀWJ) of the damped least squares (dimensionless, ≥ 0).
    pub damping: f64,
    /// Largest step ‖Δp‖ (m), at least [`MIN_MAX_STEP`] (paper §V-C: 0.8 mm).
    pub max_step: f64,
    /// Converged when the RMS weighted error √(Σ w 𝓔² / Σ w) is at most this (dimensionless).
    pub tolerance: f64,
    /// Stalled after this many steps without lowering the best RMS error by `stall_ratio`
    /// (default 15: a push from a flat face spends its first steps pressing into the friction
    /// cone before the error falls).
    pub stall_steps: usize,
    /// Relative decrease of the best RMS error that counts as progress.
    pub stall_ratio: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            kp: 0.5,
            kd: 0.05,
            weights: [1.0, 0.5, 0.5],
            damping: 0.05,
            max_step: 0.8e-3,
            tolerance: 0.02,
            stall_steps: 15,
            stall_ratio: 0.01,
        }
    }
}

impl ControlParams {
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`ControlError::InvalidParameter`] naming the first bad one.
    pub fn validate(&self) -> Result<(), ControlError> {
        let bad = |name: &str, value: f64, rule: &str| {
            Err(ControlError::InvalidParameter(format!(
                "{name} must be {rule}, got {value}"
            )))
        };
        let finite = |v: f64| v.is_finite();
        if !(finite(self.kp) && self.kp > 0.0) {
            return bad("kp", self.kp, "finite and > 0");
        }
        if !(finite(self.kd) && self.kd >= 0.0) {
            return bad("kd", self.kd, "finite and >= 0");
        }
        for (name, w) in ["wedge", "shear", "stretch"].iter().zip(self.weights) {
            if !(finite(w) && w >= 0.0) {
                return bad(&format!("weights[{name}]"), w, "finite and >= 0");
            }
        }
        if self.weights.iter().sum::<f64>() <= 0.0 {
            return Err(ControlError::InvalidParameter(
                "at least one group weight must be > 0".into(),
            ));
        }
        if !(finite(self.damping) && self.damping >= 0.0) {
            return bad("damping", self.damping, "finite and >= 0");
        }
        if !(finite(self.max_step) && self.max_step >= MIN_MAX_STEP) {
            return bad("max_step", self.max_step, "finite and >= 1e-9 m");
        }
        if !(finite(self.tolerance) && self.tolerance >= 0.0) {
            return bad("tolerance", self.tolerance, "finite and >= 0");
        }
        if self.stall_steps == 0 {
            return Err(ControlError::InvalidParameter(
                "stall_steps must be >= 1".into(),
            ));
        }
        if !(finite(self.stall_ratio) && (0.0..1.0).contains(&self.stall_ratio)) {
            return bad("stall_ratio", self.stall_ratio, "in [0, 1)");
        }
        Ok(())
    }
}

/// Where the servoing stands after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlStatus {
    /// Keep going.
    Running,
    /// The RMS weighted error is within the tolerance: Δp is zero.
    Converged,
    /// No progress for `stall_steps` steps (a local minimum of the error).
    Stalled,
}

impl ControlStatus {
    /// "running", "converged" or "stalled".
    pub fn name(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Converged => "converged",
            Self::Stalled => "stalled",
        }
    }
}

/// One control step's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlStep {
    /// The commanded end-effector displacement Δp (m, world frame).
    pub dp: Vector3<f64>,
    /// ‖Δp‖ before the clamp (m).
    pub unclamped_norm: f64,
    /// Whether the clamp shortened Δp.
    pub clamped: bool,
    /// RMS weighted error √(Σ w 𝓔² / Σ w) over the valid rows (dimensionless).
    pub error_rms: f64,
    /// Number of rows that carried weight.
    pub active_rows: usize,
    /// The status after this step.
    pub status: ControlStatus,
}

/// The stateful PD controller: it remembers the last error (for K_d) and the progress.
#[derive(Debug, Clone)]
pub struct Controller {
    params: ControlParams,
    previous: Option<Vec<f64>>,
    best_rms: f64,
    steps_without_progress: usize,
    steps: usize,
}

impl Controller {
    /// A controller at its first step.
    ///
    /// # Errors
    /// [`ControlError::InvalidParameter`] for bad parameters.
    pub fn new(params: ControlParams) -> Result<Self, ControlError> {
        params.validate()?;
        Ok(Self {
            params,
            previous: None,
            best_rms: f64::INFINITY,
            steps_without_progress: 0,
            steps: 0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ControlParams {
        &self.params
    }

    /// Steps taken since the start (or the last reset).
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Forgets the last error and the progress (a new request, or after a re-grasp).
    pub fn reset(&mut self) {
        *self = Self::new(self.params).expect("parameters were validated");
    }

    /// Δp for error 𝓔 = o* − O (`error`, 4P values), J = J_O J_d (`jacobian`, 4P × 3 row-major,
    /// per metre) and the rows' validity (`valid`, 4P).
    ///
    /// # Errors
    /// [`ControlError::InvalidInput`] when the lengths disagree, 4P is not a multiple of 4, a
    /// valid row holds a non-finite value, or the step itself is not finite (overflow).
    pub fn step(
        &mut self,
        error: &[f64],
        jacobian: &[f64],
        valid: &[bool],
    ) -> Result<ControlStep, ControlError> {
        let weights = self.row_weights(error, jacobian, valid)?;
        // Rows without weight do not count, whatever they hold (a masked row may be NaN).
        let error: Vec<f64> = error
            .iter()
            .zip(&weights)
            .map(|(e, w)| if *w > 0.0 { *e } else { 0.0 })
            .collect();
        let error = error.as_slice();
        let total_weight: f64 = weights.iter().sum();
        let weighted: f64 = weights.iter().zip(error).map(|(w, e)| w * e * e).sum();
        let error_rms = if total_weight > 0.0 {
            (weighted / total_weight).sqrt()
        } else {
            0.0
        };
        let active_rows = weights.iter().filter(|w| **w > 0.0).count();
        self.steps += 1;
        if active_rows == 0 {
            return Err(ControlError::InvalidInput(
                "no valid row carries weight: the exposure cannot be observed".into(),
            ));
        }
        let status = self.progress(error_rms);
        let mut dp = Vector3::zeros();
        if status != ControlStatus::Converged {
            let derivative: Vec<f64> = match &self.previous {
                Some(prev) => error.iter().zip(prev).map(|(e, p)| e - p).collect(),
                None => vec![0.0; error.len()],
            };
            let (normal, jt_w) = self.normal_matrix(jacobian, &weights);
            let rhs = |e: &[f64]| -> Vector3<f64> {
                (0..e.len()).fold(Vector3::zeros(), |acc, r| acc + jt_w[r] * e[r])
            };
            let solve = normal.cholesky().ok_or_else(|| {
                ControlError::InvalidInput(
                    "JᵀWJ is singular and damping is 0: the step is not determined".into(),
                )
            })?;
            dp = solve.solve(&(self.params.kp * rhs(error) + self.params.kd * rhs(&derivative)));
        }
        if !dp.iter().all(|v| v.is_finite()) {
            return Err(ControlError::InvalidInput(
                "the step is not finite: the weighted normal equations overflow".into(),
            ));
        }
        self.previous = Some(error.to_vec());
        let unclamped_norm = stable_norm(&dp);
        let clamped = unclamped_norm > self.params.max_step;
        if clamped {
            // A hair inside the limit, so rounding never lets ‖Δp‖ exceed max_step; the unit
            // vector is formed from the scaled components (no under- or overflow).
            let largest = dp.amax();
            let unit = (dp / largest) / (unclamped_norm / largest);
            dp = unit * (self.params.max_step * (1.0 - 1e-12));
        }
        Ok(ControlStep {
            dp,
            unclamped_norm,
            clamped,
            error_rms,
            active_rows,
            status,
        })
    }

    /// Per-row weights: the group weight on valid rows, 0 elsewhere; checks the input.
    fn row_weights(
        &self,
        error: &[f64],
        jacobian: &[f64],
        valid: &[bool],
    ) -> Result<Vec<f64>, ControlError> {
        let m = error.len();
        if m == 0 || m % 4 != 0 || valid.len() != m || jacobian.len() != 3 * m {
            return Err(ControlError::InvalidInput(format!(
                "need 4P errors, 4P × 3 Jacobian entries and 4P flags, got {m}, {} and {}",
                jacobian.len(),
                valid.len()
            )));
        }
        if let Some(prev) = &self.previous {
            if prev.len() != m {
                return Err(ControlError::InvalidInput(format!(
                    "the error changed length from {} to {m} (reset the controller for a new \
                     objective)",
                    prev.len()
                )));
            }
        }
        let pairs = m / 4;
        let mut weights = vec![0.0; m];
        for r in 0..m {
            if !valid[r] {
                continue;
            }
            let row = &jacobian[3 * r..3 * r + 3];
            if !error[r].is_finite() || row.iter().any(|v| !v.is_finite()) {
                return Err(ControlError::InvalidInput(format!(
                    "valid row {r} has a non-finite error or Jacobian entry"
                )));
            }
            weights[r] = self.params.weights[(r / pairs).min(2)];
        }
        Ok(weights)
    }

    /// JᵀWJ + λ²I and the columns of JᵀW (one 3-vector per row).
    fn normal_matrix(
        &self,
        jacobian: &[f64],
        weights: &[f64],
    ) -> (Matrix3<f64>, Vec<Vector3<f64>>) {
        // Rows without weight are zeroed: a masked row may hold anything (NaN included).
        let rows: Vec<Vector3<f64>> = jacobian
            .chunks_exact(3)
            .zip(weights)
            .map(|(r, w)| {
                if *w > 0.0 {
                    Vector3::new(r[0], r[1], r[2])
                } else {
                    Vector3::zeros()
                }
            })
            .collect();
        let mut normal = Matrix3::zeros();
        for (row, w) in rows.iter().zip(weights) {
            normal += *w * row * row.transpose();
        }
        let largest = SymmetricEigen::new(normal).eigenvalues.max();
        normal += Matrix3::identity() * self.params.damping * largest.max(0.0);
        let jt_w = rows.iter().zip(weights).map(|(r, w)| *w * r).collect();
        (normal, jt_w)
    }

    /// Updates the progress counters with this step's RMS error and returns the status.
    fn progress(&mut self, error_rms: f64) -> ControlStatus {
        if error_rms <= self.params.tolerance {
            return ControlStatus::Converged;
        }
        if error_rms < self.best_rms * (1.0 - self.params.stall_ratio) {
            self.best_rms = error_rms;
            self.steps_without_progress = 0;
        } else {
            self.steps_without_progress += 1;
        }
        if self.steps_without_progress >= self.params.stall_steps {
            ControlStatus::Stalled
        } else {
            ControlStatus::Running
        }
    }
}

/// ‖v‖ without under- or overflow in the squares (scaled by the largest component).
pub fn stable_norm(v: &Vector3<f64>) -> f64 {
    let largest = v.amax();
    if largest == 0.0 || !largest.is_finite() {
        return largest;
    }
    largest * (v / largest).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// A linear plant O(p) = O₀ + A p with 4 pairs (16 rows), all valid.
    fn plant() -> (Vec<f64>, Vec<f64>) {
        let a: Vec<f64> = (0..48)
            .map(|i| ((i * 7 % 11) as f64 - 5.0) * 10.0)
            .collect();
        let target: Vec<f64> = (0..16).map(|i| 0.01 * (i as f64 - 8.0)).collect();
        (a, target)
    }

    fn params() -> ControlParams {
        ControlParams {
            kp: 1.0,
            kd: 0.0,
            damping: 0.0,
            max_step: 1.0,
            ..ControlParams::default()
        }
    }

    #[test]
    fn undamped_full_step_is_weighted_least_squares() {
        // With K_p = 1, no damping and no clamp, Δp is the weighted least-squares solution,
        // whose normal equations AᵀW(𝓔 − AΔp) = 0 hold.
        let (a, e) = plant();
        let mut c = Controller::new(params()).unwrap();
        let out = c.step(&e, &a, &[true; 16]).unwrap();
        let w = [
            1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5,
        ];
        for k in 0..3 {
            let g: f64 = (0..16)
                .map(|r| {
                    let pred: f64 = (0..3).map(|j| a[3 * r + j] * out.dp[j]).sum();
                    w[r] * a[3 * r + k] * (e[r] - pred)
                })
                .sum();
            assert!(g.abs() < 1e-12, "normal equation {k}: {g:e}");
        }
    }

    #[test]
    fn servoing_a_linear_plant_converges_and_clamps() {
        let (a, target) = plant();
        let p_star = Vector3::new(2e-3, -1e-3, 3e-3);
        let observe = |p: &Vector3<f64>| -> Vec<f64> {
            (0..16)
                .map(|r| {
                    target[r]
                        - (0..3)
                            .map(|j| a[3 * r + j] * (p_star[j] - p[j]))
                            .sum::<f64>()
                })
                .collect()
        };
        let mut c = Controller::new(ControlParams {
            tolerance: 1e-9,
            ..ControlParams::default()
        })
        .unwrap();
        let mut p = Vector3::zeros();
        let mut first = None;
        for _ in 0..60 {
            let o = observe(&p);
            let e: Vec<f64> = target.iter().zip(&o).map(|(t, o)| t - o).collect();
            let out = c.step(&e, &a, &[true; 16]).unwrap();
            first.get_or_insert(out);
            assert!(out.dp.norm() <= 0.8e-3);
            p += out.dp;
            if out.status == ControlStatus::Converged {
                break;
            }
        }
        assert!(
            first.unwrap().clamped,
            "the first step of a 3.7 mm error is clamped"
        );
        assert_relative_eq!(p, p_star, epsilon = 1e-8);
    }

    #[test]
    fn invalid_rows_carry_no_weight_and_stall_is_detected() {
        let (a, e) = plant();
        let mut valid = [true; 16];
        valid[3] = false;
        let mut bad = e.clone();
        bad[3] = f64::NAN;
        let mut a = a;
        a[9] = f64::NAN; // the masked row's Jacobian too
        let mut c = Controller::new(params()).unwrap();
        let masked = c.step(&bad, &a, &valid).unwrap();
        assert_eq!(masked.active_rows, 15);
        assert!(masked.dp.iter().all(|v| v.is_finite()));
        // The same error over and over: no progress, stalled after stall_steps more steps.
        let mut status = ControlStatus::Running;
        for _ in 0..params().stall_steps {
            status = c.step(&bad, &a, &valid).unwrap().status;
        }
        assert_eq!(status, ControlStatus::Stalled);
        assert!(c.step(&e, &a, &[true; 15]).is_err());
        assert!(
            c.step(&bad, &a, &[true; 16]).is_err(),
            "a NaN on a valid row is refused"
        );
    }

    #[test]
    fn bad_parameters_are_refused() {
        for p in [
            ControlParams {
                kp: 0.0,
                ..ControlParams::default()
            },
            ControlParams {
                max_step: -1.0,
                ..ControlParams::default()
            },
            ControlParams {
                max_step: 1e-323, // the fuzzer's denormal: its clamped step exceeded it
                ..ControlParams::default()
            },
            ControlParams {
                weights: [0.0; 3],
                ..ControlParams::default()
            },
            ControlParams {
                stall_steps: 0,
                ..ControlParams::default()
            },
        ] {
            assert!(Controller::new(p).is_err());
        }
    }
}
