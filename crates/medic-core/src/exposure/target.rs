//! The dissection target D = (q₁, q₂) of paper §IV-A (Eq. 5): two surface points stored as
//! material points so the target moves with the tissue; D(k) = q₁ + k (q₂ − q₁), k ∈ [0, 1],
//! and d = (q₂ − q₁)/|q₂ − q₁| (DESIGN.md §4 "Dissection target").
use std::sync::Arc;

use nalgebra::Vector3;

use super::{ExposureError, MaterialPoint};
use crate::mesh::TetMesh;

/// Default largest distance (m) from the surface at which a requested end point is still
/// snapped onto it: 2 mm, about the error of a stereo pick on the reconstructed surface.
pub const DEFAULT_MAX_SNAP_DISTANCE: f64 = 2e-3;

/// Shortest accepted target (m): end points closer than 1 µm coincide (d is undefined).
pub const MIN_TARGET_LENGTH: f64 = 1e-6;

/// A dissection target on the tissue surface: two material end points.
#[derive(Debug, Clone)]
pub struct Dissection {
    mesh: Arc<TetMesh>,
    ends: [MaterialPoint; 2],
    snap_distances: [f64; 2],
    max_distance: f64,
}

impl Dissection {
    /// Snaps `q1`, `q2` (m) to the closest points of the surface of `mesh` at state `x` and
    /// stores them as material points; end points may be at most
    /// [`DEFAULT_MAX_SNAP_DISTANCE`] from the surface.
    ///
    /// # Errors
    /// See [`Dissection::with_max_distance`].
    pub fn new(
        mesh: Arc<TetMesh>,
        x: &[Vector3<f64>],
        q1: Vector3<f64>,
        q2: Vector3<f64>,
    ) -> Result<Self, ExposureError> {
        Self::with_max_distance(mesh, x, q1, q2, DEFAULT_MAX_SNAP_DISTANCE)
    }

    /// As [`Dissection::new`], accepting end points up to `max_distance` (m) from the surface.
    ///
    /// # Errors
    /// [`ExposureError::InvalidState`] when `x` does not fit the mesh;
    /// [`ExposureError::InvalidParameter`] for a `max_distance` that is negative or not finite;
    /// [`ExposureError::NonFiniteTarget`], [`ExposureError::OffSurface`] for an end point that
    /// is not finite or farther than `max_distance` from the surface;
    /// [`ExposureError::CoincidentTarget`] when the snapped end points are closer than
    /// [`MIN_TARGET_LENGTH`].
    pub fn with_max_distance(
        mesh: Arc<TetMesh>,
        x: &[Vector3<f64>],
        q1: Vector3<f64>,
        q2: Vector3<f64>,
        max_distance: f64,
    ) -> Result<Self, ExposureError> {
        check_state(&mesh, x)?;
        if !(max_distance.is_finite() && max_distance >= 0.0) {
            return Err(ExposureError::InvalidParameter(format!(
                "max_distance must be finite and >= 0 m, got {max_distance}"
            )));
        }
        let mut ends = [MaterialPoint::new(&mesh, 0, [1.0, 0.0, 0.0]); 2];
        let mut snap_distances = [0.0; 2];
        for (i, q) in [q1, q2].into_iter().enumerate() {
            if !q.iter().all(|c| c.is_finite()) {
                return Err(ExposureError::NonFiniteTarget { end: i + 1 });
            }
            let (point, distance) = closest_surface_point(&mesh, x, &q);
            if distance > max_distance {
                return Err(ExposureError::OffSurface {
                    end: i + 1,
                    distance,
                    max_distance,
                });
            }
            ends[i] = point;
            snap_distances[i] = distance;
        }
        let length = (ends[1].position(x) - ends[0].position(x)).norm();
        if length < MIN_TARGET_LENGTH {
            return Err(ExposureError::CoincidentTarget {
                length,
                minimum: MIN_TARGET_LENGTH,
            });
        }
        Ok(Self {
            mesh,
            ends,
            snap_distances,
            max_distance,
        })
    }

    /// The mesh the target lives on.
    pub fn mesh(&self) -> &Arc<TetMesh> {
        &self.mesh
    }

    /// The end points q₁, q₂ as material points.
    pub fn ends(&self) -> &[MaterialPoint; 2] {
        &self.ends
    }

    /// Distances (m) from the requested end points to the surface points they were snapped to.
    pub fn snap_distances(&self) -> [f64; 2] {
        self.snap_distances
    }

    /// The accepted snapping distance (m).
    pub fn max_distance(&self) -> f64 {
        self.max_distance
    }

    /// q₁, q₂ (m) at state `x`.
    ///
    /// # Errors
    /// [`ExposureError::InvalidState`] when `x` does not fit the mesh.
    pub fn points(&self, x: &[Vector3<f64>]) -> Result<[Vector3<f64>; 2], ExposureError> {
        check_state(&self.mesh, x)?;
        Ok(self.points_unchecked(x))
    }

    /// q₁, q₂ (m) at a state already checked.
    pub(crate) fn points_unchecked(&self, x: &[Vector3<f64>]) -> [Vector3<f64>; 2] {
        self.ends.map(|p| p.position(x))
    }
}

/// Checks that `x` has one finite position per vertex of `mesh`.
pub(crate) fn check_state(mesh: &TetMesh, x: &[Vector3<f64>]) -> Result<(), ExposureError> {
    if x.len() != mesh.n_vertices() {
        return Err(ExposureError::InvalidState(format!(
            "x has {} positions, the mesh has {} vertices",
            x.len(),
            mesh.n_vertices()
        )));
    }
    if let Some(v) = x.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(ExposureError::InvalidState(format!(
            "x row {v} has a non-finite coordinate"
        )));
    }
    Ok(())
}

/// The surface point of `mesh` at state `x` closest to `q`, and its distance (m). Ties go to
/// the lowest face index.
fn closest_surface_point(
    mesh: &TetMesh,
    x: &[Vector3<f64>],
    q: &Vector3<f64>,
) -> (MaterialPoint, f64) {
    let mut best = (0, [1.0, 0.0, 0.0], f64::INFINITY);
    for (face, &[a, b, c]) in mesh.surface_faces().iter().enumerate() {
        let weights = closest_on_triangle(q, &x[a], &x[b], &x[c]);
        let p = x[a] * weights[0] + x[b] * weights[1] + x[c] * weights[2];
        let distance = (p - q).norm();
        if distance < best.2 {
            best = (face, weights, distance);
        }
    }
    (MaterialPoint::new(mesh, best.0, best.1), best.2)
}

/// Barycentric weights of the point of triangle (a, b, c) closest to `p` (Ericson, Real-Time
/// Collision Detection, §5.1.5: Voronoi regions of vertices, edges and the face).
fn closest_on_triangle(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> [f64; 3] {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let t = d1 / (d1 - d3);
        return [1.0 - t, t, 0.0];
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let t = d2 / (d2 - d6);
        return [1.0 - t, 0.0, t];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - t, t];
    }
    let denominator = 1.0 / (va + vb + vc);
    let v = vb * denominator;
    let w = vc * denominator;
    [1.0 - v - w, v, w]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::box_mesh;
    use approx::assert_relative_eq;

    fn brute_force(p: &Vector3<f64>, tri: [Vector3<f64>; 3]) -> f64 {
        let n = 400;
        let mut best = f64::INFINITY;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let q = tri[0] * (1.0 - u - v) + tri[1] * u + tri[2] * v;
                best = best.min((q - p).norm());
            }
        }
        best
    }

    #[test]
    fn closest_point_on_triangle_matches_sampling_in_every_region() {
        let tri = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.2, 1.0, 0.0),
        ];
        for p in [
            Vector3::new(0.3, 0.3, 0.5),
            Vector3::new(-1.0, -1.0, 0.2),
            Vector3::new(2.0, -0.5, -0.3),
            Vector3::new(0.3, 2.0, 0.1),
            Vector3::new(0.5, -1.0, 0.0),
            Vector3::new(-1.0, 0.5, 0.4),
            Vector3::new(1.0, 1.0, -0.2),
        ] {
            let w = closest_on_triangle(&p, &tri[0], &tri[1], &tri[2]);
            assert_relative_eq!(w.iter().sum::<f64>(), 1.0, epsilon = 1e-14);
            assert!(w.iter().all(|&b| (-1e-14..=1.0 + 1e-14).contains(&b)));
            let q = tri[0] * w[0] + tri[1] * w[1] + tri[2] * w[2];
            let sampled = brute_force(&p, tri);
            assert!((q - p).norm() <= sampled + 1e-12);
            assert!((q - p).norm() >= sampled - 5e-3);
        }
    }

    #[test]
    fn end_points_snap_to_the_surface_and_follow_the_material() {
        let mesh = Arc::new(box_mesh([0.02, 0.02, 0.01], 0.005).unwrap());
        let x = mesh.vertices().to_vec();
        let q1 = Vector3::new(0.004, 0.007, 0.0105);
        let q2 = Vector3::new(0.016, 0.012, 0.0097);
        let target = Dissection::new(mesh.clone(), &x, q1, q2).unwrap();
        let [p1, p2] = target.points(&x).unwrap();
        assert_relative_eq!(p1, Vector3::new(0.004, 0.007, 0.01), epsilon = 1e-15);
        assert_relative_eq!(p2, Vector3::new(0.016, 0.012, 0.01), epsilon = 1e-15);
        assert_relative_eq!(target.snap_distances()[0], 5e-4, epsilon = 1e-15);
        assert_relative_eq!(target.snap_distances()[1], 3e-4, epsilon = 1e-15);
        let moved: Vec<_> = x.iter().map(|p| p * 2.0).collect();
        let [m1, _] = target.points(&moved).unwrap();
        assert_relative_eq!(m1, p1 * 2.0, epsilon = 1e-15);
    }

    #[test]
    fn rejects_coincident_off_surface_and_non_finite_targets() {
        let mesh = Arc::new(box_mesh([0.02, 0.02, 0.01], 0.005).unwrap());
        let x = mesh.vertices().to_vec();
        let q = Vector3::new(0.01, 0.01, 0.01);
        let err = Dissection::new(mesh.clone(), &x, q, q).unwrap_err();
        assert!(matches!(err, ExposureError::CoincidentTarget { .. }));
        // Both snap to the same top point: coincident after snapping.
        let above = Vector3::new(0.01, 0.01, 0.0115);
        assert!(matches!(
            Dissection::new(mesh.clone(), &x, q, above).unwrap_err(),
            ExposureError::CoincidentTarget { .. }
        ));
        let far = Vector3::new(0.01, 0.01, 0.05);
        let err = Dissection::new(mesh.clone(), &x, q, far).unwrap_err();
        assert!(matches!(err, ExposureError::OffSurface { end: 2, .. }));
        assert!(err.to_string().contains("off the mesh"));
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(matches!(
            Dissection::new(mesh.clone(), &x, nan, q).unwrap_err(),
            ExposureError::NonFiniteTarget { end: 1 }
        ));
        assert!(matches!(
            Dissection::new(mesh, &x[1..], q, far).unwrap_err(),
            ExposureError::InvalidState(_)
        ));
    }
}
