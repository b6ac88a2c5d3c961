//! Material moduli of the tissue model (DESIGN.md §3).
use super::SolverError;

/// Moduli (Pa) of the two constraint families. Stiffnesses are per unit volume, so the same
/// material gives the same response at any mesh resolution:
/// k_e = E_d · (incident tets' volume share) / L², k_t = E_s · V_t / Σ|X_i − C_t|².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// E_d (Pa): weight of the edge-length (distance) terms.
    pub distance_modulus: f64,
    /// E_s (Pa): weight of the per-tet shape-matching terms.
    pub shape_modulus: f64,
}

impl Default for Material {
    /// Soft tissue / silicone phantom: 5 kPa for both families.
    fn default() -> Self {
        Self {
            distance_modulus: 5e3,
            shape_modulus: 5e3,
        }
    }
}

impl Material {
    /// Checks that both moduli are finite, non-negative and not both zero.
    ///
    /// # Errors
    /// [`SolverError::InvalidParameter`] otherwise.
    pub fn validate(&self) -> Result<(), SolverError> {
        let ok = |m: f64| m.is_finite() && m >= 0.0;
        if !ok(self.distance_modulus) || !ok(self.shape_modulus) {
            return Err(SolverError::InvalidParameter(format!(
                "moduli must be finite and >= 0 Pa, got distance_modulus={}, shape_modulus={}",
                self.distance_modulus, self.shape_modulus
            )));
        }
        if self.distance_modulus + self.shape_modulus <= 0.0 {
            return Err(SolverError::InvalidParameter(
                "at least one modulus must be > 0".into(),
            ));
        }
        Ok(())
    }
}
