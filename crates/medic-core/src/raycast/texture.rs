//! The tissue texture of the simulated endoscope, a function of material (rest) coordinates so
//! that it moves with the tissue: a speckle (seeded 3-D value noise, the pattern stereo matching
//! locks onto) and the blue marker band painted within a distance of a material-space segment
//! (DESIGN.md §7: the dissection target, `marker_half_width` = 3 mm).
use nalgebra::Vector3;

use super::RaycastError;

/// The blue band painted on the tissue around a segment in material coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerBand {
    /// Segment start (m, material frame).
    pub start: Vector3<f64>,
    /// Segment end (m, material frame).
    pub end: Vector3<f64>,
    /// Material points within this distance (m) of the segment are painted.
    pub half_width: f64,
    /// Linear RGB albedo of the paint, each in [0, 1].
    pub color: [f64; 3],
}

impl MarkerBand {
    /// Distance (m) from material point `x` to the segment.
    pub fn distance(&self, x: &Vector3<f64>) -> f64 {
        let d = self.end - self.start;
        let len2 = d.norm_squared();
        let s = if len2 > 0.0 {
            ((x - self.start).dot(&d) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (x - (self.start + d * s)).norm()
    }

    /// Whether material point `x` is painted.
    pub fn contains(&self, x: &Vector3<f64>) -> bool {
        self.distance(x) <= self.half_width
    }
}

/// Albedo of the tissue surface as a function of material coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceTexture {
    /// Mean linear RGB albedo of the tissue, each in [0, 1].
    pub base_color: [f64; 3],
    /// Cell size of the speckle noise (m); the blobs are about this size.
    pub speckle_size: f64,
    /// Relative albedo modulation of the speckle, in [0, 1]: albedo = colour·(1 + c·(2n − 1)).
    pub speckle_contrast: f64,
    /// Seed of the speckle pattern.
    pub seed: u64,
    /// The painted marker band, if any (it carries the speckle too, so stereo still matches).
    pub marker: Option<MarkerBand>,
}

impl Default for SurfaceTexture {
    fn default() -> Self {
        Self {
            base_color: [0.80, 0.42, 0.36],
            speckle_size: 1.0e-3,
            speckle_contrast: 0.45,
            seed: 0,
            marker: None,
        }
    }
}

impl SurfaceTexture {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] for colours outside [0, 1], a non-positive speckle
    /// size, a contrast outside [0, 1], or a marker with a non-finite segment or a negative
    /// half-width.
    pub fn validate(&self) -> Result<(), RaycastError> {
        check_color("base_color", &self.base_color)?;
        if !(self.speckle_size.is_finite() && self.speckle_size > 0.0) {
            return Err(invalid(format!(
                "speckle_size must be finite and > 0 m, got {}",
                self.speckle_size
            )));
        }
        if !(0.0..=1.0).contains(&self.speckle_contrast) {
            return Err(invalid(format!(
                "speckle_contrast must be in [0, 1], got {}",
                self.speckle_contrast
            )));
        }
        if let Some(m) = &self.marker {
            check_color("marker_color", &m.color)?;
            if !(m.start.iter().chain(m.end.iter()).all(|c| c.is_finite())) {
                return Err(invalid("marker segment has a non-finite coordinate".into()));
            }
            if !(m.half_width.is_finite() && m.half_width >= 0.0) {
                return Err(invalid(format!(
                    "marker_half_width must be finite and ≥ 0 m, got {}",
                    m.half_width
                )));
            }
        }
        Ok(())
    }

    /// Whether material point `x` (m) lies in the marker band.
    pub fn is_marker(&self, x: &Vector3<f64>) -> bool {
        self.marker.is_some_and(|m| m.contains(x))
    }

    /// Speckle value in [0, 1] at material point `x` (m): two octaves of value noise.
    pub fn speckle(&self, x: &Vector3<f64>) -> f64 {
        let p = x / self.speckle_size;
        let coarse = value_noise(&p, self.seed);
        let fine = value_noise(
            &(p * 2.3 + Vector3::new(17.1, 3.7, 9.2)),
            self.seed ^ 0x9e37,
        );
        (0.65 * coarse + 0.35 * fine).clamp(0.0, 1.0)
    }

    /// Linear RGB albedo at material point `x` (m), and whether it is marker paint.
    pub fn albedo(&self, x: &Vector3<f64>) -> ([f64; 3], bool) {
        let marker = self.is_marker(x);
        let color = match (&self.marker, marker) {
            (Some(m), true) => m.color,
            _ => self.base_color,
        };
        let gain = 1.0 + self.speckle_contrast * (2.0 * self.speckle(x) - 1.0);
        (color.map(|c| (c * gain).clamp(0.0, 1.0)), marker)
    }
}

/// A 64-bit mix (SplitMix64's finaliser): a stateless, platform-independent hash.
pub(super) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Uniform value in [0, 1) of the lattice point (i, j, k) for `seed`.
fn lattice(i: i64, j: i64, k: i64, seed: u64) -> f64 {
    let h = mix64(mix64(mix64(seed ^ i as u64) ^ j as u64) ^ k as u64);
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smoothly interpolated lattice noise in [0, 1] (C¹ across cells).
fn value_noise(p: &Vector3<f64>, seed: u64) -> f64 {
    let cell = p.map(f64::floor);
    let f = p - cell;
    let s = f.map(|t| t * t * (3.0 - 2.0 * t));
    let (i, j, k) = (cell.x as i64, cell.y as i64, cell.z as i64);
    let mut value = 0.0;
    for (dx, wx) in [(0, 1.0 - s.x), (1, s.x)] {
        for (dy, wy) in [(0, 1.0 - s.y), (1, s.y)] {
            for (dz, wz) in [(0, 1.0 - s.z), (1, s.z)] {
                value += wx * wy * wz * lattice(i + dx, j + dy, k + dz, seed);
            }
        }
    }
    value
}

pub(super) fn check_color(name: &str, c: &[f64; 3]) -> Result<(), RaycastError> {
    if c.iter().all(|v| (0.0..=1.0).contains(v)) {
        Ok(())
    } else {
        Err(invalid(format!(
            "{name} must have components in [0, 1], got {c:?}"
        )))
    }
}

fn invalid(message: String) -> RaycastError {
    RaycastError::InvalidArgument(message)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speckle_is_seeded_bounded_and_varies() {
        let t = SurfaceTexture::default();
        let other = SurfaceTexture { seed: 7, ..t };
        let mut values = Vec::new();
        for i in 0..200 {
            let x = Vector3::new(i as f64 * 3.1e-4, 0.01 + i as f64 * 1.7e-4, 0.03);
            let v = t.speckle(&x);
            assert!((0.0..=1.0).contains(&v));
            assert_eq!(v, t.speckle(&x));
            values.push((v, other.speckle(&x)));
        }
        let spread = values.iter().map(|v| v.0).fold(0.0f64, f64::max)
            - values.iter().map(|v| v.0).fold(1.0f64, f64::min);
        assert!(spread > 0.3, "speckle spread {spread}");
        assert!(values.iter().any(|(a, b)| (a - b).abs() > 0.1));
    }

    #[test]
    fn marker_band_is_a_capsule_around_the_segment() {
        let band = MarkerBand {
            start: Vector3::new(0.04, 0.01, 0.015),
            end: Vector3::new(0.04, 0.04, 0.015),
            half_width: 0.003,
            color: [0.1, 0.25, 0.85],
        };
        assert!(band.contains(&Vector3::new(0.0429, 0.02, 0.015)));
        assert!(!band.contains(&Vector3::new(0.0431, 0.02, 0.015)));
        assert!(!band.contains(&Vector3::new(0.04, 0.0431, 0.015)));
        let t = SurfaceTexture {
            marker: Some(band),
            ..SurfaceTexture::default()
        };
        let (albedo, marker) = t.albedo(&Vector3::new(0.04, 0.02, 0.015));
        assert!(marker && albedo[2] > albedo[0]);
        assert!(t.validate().is_ok());
        let bad = SurfaceTexture {
            speckle_contrast: 1.5,
            ..t
        };
        assert!(bad.validate().is_err());
    }
}
