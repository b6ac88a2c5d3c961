//! Light and sensor of the simulated endoscope: a point light at the camera with Lambertian
//! reflection and inverse-square fall-off, and seeded Gaussian sensor noise that is a pure
//! function of (seed, frame, eye, pixel, channel) — reproducible and independent of threading.
use nalgebra::Vector3;

use super::texture::{check_color, mix64};
use super::RaycastError;

/// Lambertian shading by a point light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shading {
    /// Ambient term (fraction of the albedo seen regardless of the light), ≥ 0.
    pub ambient: f64,
    /// Diffuse gain of the light at `reference_distance`, ≥ 0.
    pub diffuse: f64,
    /// Distance (m) at which the light's irradiance equals `diffuse`; it falls off as
    /// (reference_distance / r)². Must be > 0.
    pub reference_distance: f64,
    /// Linear RGB of pixels that see nothing (the dark background), each in [0, 1].
    pub background: [f64; 3],
    /// Linear RGB albedo of the tool (occluders), each in [0, 1].
    pub tool_color: [f64; 3],
}

impl Default for Shading {
    fn default() -> Self {
        Self {
            ambient: 0.15,
            diffuse: 0.85,
            reference_distance: 0.09,
            background: [0.02, 0.02, 0.02],
            tool_color: [0.55, 0.56, 0.58],
        }
    }
}

impl Shading {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] for negative or non-finite gains, a non-positive
    /// reference distance, or colours outside [0, 1].
    pub fn validate(&self) -> Result<(), RaycastError> {
        for (name, v) in [("ambient", self.ambient), ("diffuse", self.diffuse)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RaycastError::InvalidArgument(format!(
                    "{name} must be finite and ≥ 0, got {v}"
                )));
            }
        }
        if !(self.reference_distance.is_finite() && self.reference_distance > 0.0) {
            return Err(RaycastError::InvalidArgument(format!(
                "reference_distance must be finite and > 0 m, got {}",
                self.reference_distance
            )));
        }
        check_color("background", &self.background)?;
        check_color("tool_color", &self.tool_color)
    }

    /// Linear RGB radiance of a surface point `point` (m, world) with unit normal `normal` and
    /// `albedo`, lit by a point light at `light` (m, world): albedo·(ambient + diffuse·max(0,
    /// n·l)·(r₀/r)²).
    pub fn shade(
        &self,
        albedo: &[f64; 3],
        point: &Vector3<f64>,
        normal: &Vector3<f64>,
        light: &Vector3<f64>,
    ) -> [f64; 3] {
        let to_light = light - point;
        let r = to_light.norm();
        let cos = if r > 0.0 {
            (normal.dot(&to_light) / r).max(0.0)
        } else {
            0.0
        };
        let falloff = if r > 0.0 {
            (self.reference_distance / r).powi(2)
        } else {
            0.0
        };
        let gain = self.ambient + self.diffuse * cos * falloff;
        albedo.map(|a| a * gain)
    }
}

/// Additive Gaussian sensor noise, in 8-bit grey levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation (grey levels of 0–255), ≥ 0; 0 gives noise-free images.
    pub sigma: f64,
    /// Seed; together with the frame number it fixes every sample.
    pub seed: u64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            sigma: 2.0,
            seed: 0,
        }
    }
}

impl SensorNoise {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] for a negative or non-finite sigma.
    pub fn validate(&self) -> Result<(), RaycastError> {
        if self.sigma.is_finite() && self.sigma >= 0.0 {
            Ok(())
        } else {
            Err(RaycastError::InvalidArgument(format!(
                "noise sigma must be finite and ≥ 0 grey levels, got {}",
                self.sigma
            )))
        }
    }

    /// The noise sample (grey levels) of `channel` of pixel `pixel` (row-major index) of `eye`
    /// (0 left, 1 right) in `frame`: a standard normal (Box–Muller on a counter-based hash)
    /// times sigma.
    pub fn sample(&self, frame: u64, eye: u64, pixel: usize, channel: usize) -> f64 {
        if self.sigma == 0.0 {
            return 0.0;
        }
        let key = mix64(mix64(mix64(self.seed) ^ frame) ^ eye);
        let h = mix64(key ^ ((pixel as u64) << 2 | channel as u64));
        let h2 = mix64(h);
        // u1 in (0, 1], u2 in [0, 1).
        let u1 = ((h >> 11) + 1) as f64 / (1u64 << 53) as f64;
        let u2 = (h2 >> 11) as f64 / (1u64 << 53) as f64;
        self.sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// 8-bit value of a linear intensity in [0, 1] plus this noise sample, rounded and clamped.
    pub fn quantise(&self, value: f64, noise: f64) -> u8 {
        (value.clamp(0.0, 1.0) * 255.0 + noise)
            .round()
            .clamp(0.0, 255.0) as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn lambert_with_inverse_square_falloff() {
        let s = Shading::default();
        let albedo = [1.0, 0.5, 0.0];
        let n = Vector3::z();
        let p = Vector3::zeros();
        let head_on = s.shade(
            &albedo,
            &p,
            &n,
            &Vector3::new(0.0, 0.0, s.reference_distance),
        );
        assert_relative_eq!(head_on[0], s.ambient + s.diffuse, epsilon = 1e-12);
        let far = s.shade(
            &albedo,
            &p,
            &n,
            &Vector3::new(0.0, 0.0, 2.0 * s.reference_distance),
        );
        assert_relative_eq!(far[0], s.ambient + s.diffuse / 4.0, epsilon = 1e-12);
        let oblique = s.shade(&albedo, &p, &n, &(Vector3::new(1.0, 0.0, 1.0) * 0.0636));
        let r = (2.0f64).sqrt() * 0.0636;
        let expected = s.ambient + s.diffuse * 0.5f64.sqrt() * (s.reference_distance / r).powi(2);
        assert_relative_eq!(oblique[1], 0.5 * expected, epsilon = 1e-12);
        let behind = s.shade(&albedo, &p, &n, &Vector3::new(0.0, 0.0, -0.1));
        assert_relative_eq!(behind[0], s.ambient, epsilon = 1e-12);
    }

    #[test]
    fn noise_is_standard_normal_and_reproducible() {
        let noise = SensorNoise {
            sigma: 1.0,
            seed: 3,
        };
        let samples: Vec<f64> = (0..20000).map(|p| noise.sample(0, 0, p, 1)).collect();
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        let var = samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / samples.len() as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
        assert_eq!(noise.sample(4, 1, 10, 2), noise.sample(4, 1, 10, 2));
        assert_ne!(noise.sample(4, 1, 10, 2), noise.sample(5, 1, 10, 2));
        assert_ne!(noise.sample(4, 0, 10, 2), noise.sample(4, 1, 10, 2));
        assert_eq!(noise.quantise(2.0, 0.0), 255);
        assert_eq!(noise.quantise(0.0, -5.0), 0);
    }
}
