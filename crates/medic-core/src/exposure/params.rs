//! Parameters of the exposure objective (DESIGN.md §4 "Observation", paper §IV-A): the ring
//! radii R, the segment coordinates L, and the targets of the wedge and stretch groups.
use super::ExposureError;

/// Smallest ring radius (m): below a micrometre the feature vectors' products underflow (found
/// by the `objective` fuzz target: a 5e-163 m ring gave a NaN wedge value).
pub const MIN_RADIUS: f64 = 1e-6;

/// The sets L and R and the target parameters. Angles in radians, radii in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct ExposureParams {
    /// Ring radii R (m), each > 0 (default 3, 6, 9 mm).
    pub radii: Vec<f64>,
    /// Segment coordinates L, each in [0, 1]: ring centres D(k) = q₁ + k (q₂ − q₁)
    /// (default 0, ¼, ½, ¾, 1).
    pub ks: Vec<f64>,
    /// Δθ (rad): the wedge target opens each pair by this much, oᵉ = cos(min(θ₀ + Δθ, θ_max))
    /// (default 45°).
    pub wedge_increase: f64,
    /// θ_max (rad) in (0, π]: the widest wedge asked for (default 170°).
    pub wedge_max: f64,
    /// γ > 0: the stretch target o^d of Λᵛ = |v⃗|/|v⃗₀| and Λʷ (paper Eq. 9; default 1.5).
    pub stretch_gamma: f64,
}

impl Default for ExposureParams {
    fn default() -> Self {
        Self {
            radii: vec![3e-3, 6e-3, 9e-3],
            ks: vec![0.0, 0.25, 0.5, 0.75, 1.0],
            wedge_increase: 45f64.to_radians(),
            wedge_max: 170f64.to_radians(),
            stretch_gamma: 1.5,
        }
    }
}

impl ExposureParams {
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`ExposureError::InvalidParameter`] naming the first bad one: empty radii or one below
    /// [`MIN_RADIUS`], empty ks or a k outside [0, 1], a negative Δθ, θ_max outside (0, π], γ ≤ 0.
    pub fn validate(&self) -> Result<(), ExposureError> {
        let bad = |message: String| Err(ExposureError::InvalidParameter(message));
        if self.radii.is_empty() {
            return bad("radii must not be empty".into());
        }
        if let Some(r) = self
            .radii
            .iter()
            .find(|r| !(r.is_finite() && **r >= MIN_RADIUS))
        {
            return bad(format!(
                "every ring radius must be finite and >= {MIN_RADIUS:e} m, got {r}"
            ));
        }
        if self.ks.is_empty() {
            return bad("ks must not be empty".into());
        }
        if let Some(k) = self.ks.iter().find(|k| !(0.0..=1.0).contains(*k)) {
            return bad(format!("every k must be in [0, 1], got {k}"));
        }
        if !(self.wedge_increase.is_finite() && self.wedge_increase >= 0.0) {
            return bad(format!(
                "wedge increase must be finite and >= 0, got {} deg",
                self.wedge_increase.to_degrees()
            ));
        }
        if !(self.wedge_max > 0.0 && self.wedge_max <= std::f64::consts::PI) {
            return bad(format!(
                "wedge maximum must be in (0, 180] deg, got {} deg",
                self.wedge_max.to_degrees()
            ));
        }
        if !(self.stretch_gamma.is_finite() && self.stretch_gamma > 0.0) {
            return bad(format!(
                "stretch gamma must be finite and > 0, got {}",
                self.stretch_gamma
            ));
        }
        Ok(())
    }

    /// Number of feature pairs |L|·|R|.
    pub fn n_pairs(&self) -> usize {
        self.ks.len() * self.radii.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        let p = ExposureParams::default();
        p.validate().unwrap();
        assert_eq!(p.n_pairs(), 15);
        let cases = [
            (
                ExposureParams {
                    radii: vec![],
                    ..p.clone()
                },
                "radii",
            ),
            (
                ExposureParams {
                    radii: vec![3e-3, 0.0],
                    ..p.clone()
                },
                "radius",
            ),
            (
                ExposureParams {
                    radii: vec![5e-163],
                    ..p.clone()
                },
                "radius",
            ),
            (
                ExposureParams {
                    ks: vec![],
                    ..p.clone()
                },
                "ks",
            ),
            (
                ExposureParams {
                    ks: vec![1.5],
                    ..p.clone()
                },
                "k must",
            ),
            (
                ExposureParams {
                    wedge_max: 4.0,
                    ..p.clone()
                },
                "maximum",
            ),
            (
                ExposureParams {
                    stretch_gamma: -1.0,
                    ..p.clone()
                },
                "gamma",
            ),
        ];
        for (params, word) in cases {
            let message = params.validate().unwrap_err().to_string();
            assert!(message.contains(word), "{message}");
        }
    }
}
