//! Material moduli of the tissue model (DESIGN.md §3).
use super::SolverError;

/// Moduli (Pa) of the three constraint families. Stiffnesses are per unit volume, so the same
/// material gives the same response at any mesh resolution:
/// k_e = E_d · (incident tets' volume share) / L², k_t = E_s · V_t / Σ|X_i − C_t|²,
/// k^v_t = E_v / V_t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// E_d (Pa): weight of the edge-length (distance) terms.
    pub distance_modulus: f64,
    /// E_s (Pa): weight of the per-tet shape-matching terms.
    pub shape_modulus: f64,
    /// E_v (Pa): weight of the per-tet volume terms (resistance to volume change and
    /// inversion); 0 leaves them out, the paper's model.
    pub volume_modulus: f64,
}

impl Default for Material {
    /// Soft tissue / silicone phantom: 5 kPa for distance and shape matching, no volume term.
    fn default() -> Self {
        Self {
            distance_modulus: 5e3,
            shape_modulus: 5e3,
            volume_modulus: 0.0,
        }
    }
}

impl Material {
    /// Checks that the moduli are finite, non-negative, and distance and shape matching not
    /// both zero.
    ///
    /// # Errors
    /// [`SolverError::InvalidParameter`] otherwise.
    pub fn validate(&self) -> Result<(), SolverError> {
        let ok = |m: f64| m.is_finite() && m >= 0.0;
        if !ok(self.distance_modulus) || !ok(self.shape_modulus) || !ok(self.volume_modulus) {
            return Err(SolverError::InvalidParameter(format!(
                "moduli must be finite and >= 0 Pa, got distance_modulus={}, shape_modulus={}, \
                 volume_modulus={}",
                self.distance_modulus, self.shape_modulus, self.volume_modulus
            )));
        }
        if self.distance_modulus + self.shape_modulus <= 0.0 {
            return Err(SolverError::InvalidParameter(
                "distance_modulus and shape_modulus must not both be 0".into(),
            ));
        }
        Ok(())
    }
}
