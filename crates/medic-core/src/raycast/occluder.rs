//! Occluders that the simulated endoscope renders in front of the tissue: a capped cylinder
//! for the tool shaft (DESIGN.md §4: the tool is rendered, so it occludes tissue as in the
//! paper).
use nalgebra::Vector3;

use super::RaycastError;

/// A solid capped cylinder between two axis points (m, world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinder {
    start: Vector3<f64>,
    end: Vector3<f64>,
    radius: f64,
    axis: Vector3<f64>,
    length: f64,
}

/// A ray's entry into an occluder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OccluderHit {
    /// Ray parameter of the hit (depth, for a camera ray).
    pub t: f64,
    /// Outward unit normal of the occluder at the hit (world frame).
    pub normal: Vector3<f64>,
}

impl Cylinder {
    /// The cylinder of `radius` (m) around the segment `start`–`end` (m, world frame), closed by
    /// flat caps at both ends.
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] for non-finite points, coincident end points, or a
    /// non-positive radius.
    pub fn new(start: Vector3<f64>, end: Vector3<f64>, radius: f64) -> Result<Self, RaycastError> {
        if !start.iter().chain(end.iter()).all(|c| c.is_finite()) {
            return Err(RaycastError::InvalidArgument(
                "cylinder end point has a non-finite coordinate".into(),
            ));
        }
        if !(radius.is_finite() && radius > 0.0) {
            return Err(RaycastError::InvalidArgument(format!(
                "cylinder radius must be finite and > 0 m, got {radius}"
            )));
        }
        let length = (end - start).norm();
        if length == 0.0 {
            return Err(RaycastError::InvalidArgument(
                "cylinder end points coincide".into(),
            ));
        }
        Ok(Self {
            start,
            end,
            radius,
            axis: (end - start) / length,
            length,
        })
    }

    /// Axis start (m, world frame).
    pub fn start(&self) -> &Vector3<f64> {
        &self.start
    }

    /// Axis end (m, world frame).
    pub fn end(&self) -> &Vector3<f64> {
        &self.end
    }

    /// Radius (m).
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Whether the point (m, world frame) is inside or on the cylinder.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        let m = p - self.start;
        let s = m.dot(&self.axis);
        (0.0..=self.length).contains(&s) && (m - self.axis * s).norm() <= self.radius
    }

    /// The first point where `origin + t·direction`, t > 0, meets the cylinder's surface.
    pub fn intersect(
        &self,
        origin: &Vector3<f64>,
        direction: &Vector3<f64>,
    ) -> Option<OccluderHit> {
        let w = self.axis;
        let m = origin - self.start;
        let (mw, dw) = (m.dot(&w), direction.dot(&w));
        let m_perp = m - w * mw;
        let d_perp = direction - w * dw;
        let r2 = self.radius * self.radius;
        let mut best: Option<OccluderHit> = None;
        let mut consider = |t: f64, normal: Vector3<f64>| {
            if t > 0.0 && t.is_finite() && best.is_none_or(|b| t < b.t) {
                best = Some(OccluderHit { t, normal });
            }
        };
        // Lateral surface: |m⊥ + t d⊥|² = r², axial coordinate within [0, length].
        let a = d_perp.norm_squared();
        if a > 0.0 {
            let b = m_perp.dot(&d_perp);
            let c = m_perp.norm_squared() - r2;
            let disc = b * b - a * c;
            if disc >= 0.0 {
                let root = disc.sqrt();
                for t in [(-b - root) / a, (-b + root) / a] {
                    let s = mw + t * dw;
                    if (0.0..=self.length).contains(&s) {
                        consider(t, (m_perp + d_perp * t) / self.radius);
                    }
                }
            }
        }
        // Caps: the planes s = 0 and s = length, within the radius.
        if dw != 0.0 {
            for (s, normal) in [(0.0, -w), (self.length, w)] {
                let t = (s - mw) / dw;
                if (m_perp + d_perp * t).norm_squared() <= r2 {
                    consider(t, normal);
                }
            }
        }
        best.map(|mut hit| {
            hit.normal = hit.normal.normalize();
            hit
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn side_and_cap_hits() {
        let c = Cylinder::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 1.0), 0.1).unwrap();
        let side = c
            .intersect(&Vector3::new(-1.0, 0.0, 0.5), &Vector3::new(2.0, 0.0, 0.0))
            .unwrap();
        assert_relative_eq!(side.t, 0.45, epsilon = 1e-12);
        assert_relative_eq!(side.normal, -Vector3::x(), epsilon = 1e-12);
        let cap = c
            .intersect(&Vector3::new(0.05, 0.0, 3.0), &Vector3::new(0.0, 0.0, -1.0))
            .unwrap();
        assert_relative_eq!(cap.t, 2.0, epsilon = 1e-12);
        assert_relative_eq!(cap.normal, Vector3::z(), epsilon = 1e-12);
        assert!(c
            .intersect(&Vector3::new(0.2, 0.0, 3.0), &Vector3::new(0.0, 0.0, -1.0))
            .is_none());
        assert!(c
            .intersect(&Vector3::new(-1.0, 0.0, 1.5), &Vector3::new(1.0, 0.0, 0.0))
            .is_none());
        assert!(c.contains(&Vector3::new(0.0, 0.05, 0.2)));
        assert!(Cylinder::new(Vector3::zeros(), Vector3::zeros(), 0.1).is_err());
    }
}
