//! The constraints of paper Eq. 15 on the candidate set (all surface-face centroids): the face
//! must be camera-visible and at least l_min from the dissection segment; beyond the paper, a
//! face touching an attachment vertex cannot be coupled rigidly (that vertex is fixed), and a
//! face whose Jacobian cannot be formed is dropped with the reason, and a face whose outward
//! normal meets the tissue within a clearance cannot be approached and pressed by the tool
//! (a unilateral frictional contact pushed far off its normal slips).
use std::fmt;

use nalgebra::Vector3;

use crate::mesh::TetMesh;
use crate::raycast::{RaycastError, RaycastScene};

/// Why a face is not a candidate.
#[derive(Debug, Clone, PartialEq)]
pub enum Exclusion {
    /// A vertex of the face is fixed (the attachment).
    TouchesFixed,
    /// The face is not in M^vis.
    NotVisible,
    /// The centroid is closer than l_min to the target segment.
    NearTarget {
        /// Distance (m) from the centroid to the segment.
        distance: f64,
        /// l_min (m).
        l_min: f64,
    },
    /// The outward normal from the centroid meets the surface within the clearance.
    Blocked {
        /// Distance (m) from the centroid to the surface along the normal.
        distance: f64,
        /// The clearance (m).
        clearance: f64,
    },
    /// J_avg could not be formed (B H₀⁻¹ Bᵀ not positive definite, or not finite).
    JacobianFailed(String),
}

impl Exclusion {
    /// A short fixed label per kind: "touches a fixed vertex", "not visible", "closer than
    /// l_min to the target segment", "Jacobian failed".
    pub fn label(&self) -> &'static str {
        match self {
            Exclusion::TouchesFixed => "touches a fixed vertex",
            Exclusion::NotVisible => "not visible",
            Exclusion::NearTarget { .. } => "closer than l_min to the target segment",
            Exclusion::Blocked { .. } => "approach blocked by the tissue",
            Exclusion::JacobianFailed(_) => "Jacobian failed",
        }
    }
}

impl fmt::Display for Exclusion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Exclusion::NearTarget { distance, l_min } => write!(
                f,
                "{} ({:.2} mm < {:.2} mm)",
                self.label(),
                distance * 1e3,
                l_min * 1e3
            ),
            Exclusion::Blocked {
                distance,
                clearance,
            } => write!(
                f,
                "{} ({:.2} mm along the normal < {:.2} mm)",
                self.label(),
                distance * 1e3,
                clearance * 1e3
            ),
            Exclusion::JacobianFailed(detail) => write!(f, "{}: {detail}", self.label()),
            _ => f.write_str(self.label()),
        }
    }
}

/// Distance (m) from `p` to the segment `q1`–`q2` (to `q1` when they coincide).
pub fn segment_distance(p: &Vector3<f64>, q1: &Vector3<f64>, q2: &Vector3<f64>) -> f64 {
    let d = q2 - q1;
    let length2 = d.norm_squared();
    let t = if length2 > 0.0 {
        ((p - q1).dot(&d) / length2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (q1 + d * t)).norm()
}

/// The exclusion of every surface face of `mesh` at state `x` (m), checked in the order fixed
/// vertex, visibility, distance: `is_fixed` per vertex, `visible` per face, the segment
/// `target` = [q₁, q₂] (m) and `l_min` (m). `None` = a candidate.
pub fn exclusions(
    mesh: &TetMesh,
    x: &[Vector3<f64>],
    is_fixed: &[bool],
    visible: &[bool],
    target: &[Vector3<f64>; 2],
    l_min: f64,
) -> Vec<Option<Exclusion>> {
    mesh.surface_faces()
        .iter()
        .zip(visible)
        .map(|(face, &seen)| {
            if face.iter().any(|&v| is_fixed[v]) {
                return Some(Exclusion::TouchesFixed);
            }
            if !seen {
                return Some(Exclusion::NotVisible);
            }
            let centroid = (x[face[0]] + x[face[1]] + x[face[2]]) / 3.0;
            let distance = segment_distance(&centroid, &target[0], &target[1]);
            (distance < l_min).then_some(Exclusion::NearTarget { distance, l_min })
        })
        .collect()
}

/// Marks every still-admissible face of `mesh` at state `x` (m) whose outward normal, cast
/// from its centroid, meets the surface within `clearance` (m) as [`Exclusion::Blocked`].
///
/// # Errors
/// [`RaycastError::InvalidState`] for a malformed `x`.
pub fn exclude_blocked(
    mesh: &TetMesh,
    x: &[Vector3<f64>],
    clearance: f64,
    excluded: &mut [Option<Exclusion>],
) -> Result<(), RaycastError> {
    if clearance <= 0.0 {
        return Ok(());
    }
    let scene = RaycastScene::with_state(mesh, x)?;
    for (f, reason) in excluded.iter_mut().enumerate() {
        if reason.is_some() {
            continue;
        }
        let normal = scene.normal(f);
        let centroid = scene.point(f, &[1.0 / 3.0; 3]);
        // Start a hair off the face so the ray does not report the face itself.
        let start = centroid + normal * OFFSET;
        if let Some(hit) = scene.cast(&start, &normal) {
            let distance = hit.t + OFFSET;
            if distance < clearance {
                *reason = Some(Exclusion::Blocked {
                    distance,
                    clearance,
                });
            }
        }
    }
    Ok(())
}

/// How far (m) off its face a blocked-approach ray starts.
const OFFSET: f64 = 1e-7;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::box_mesh;
    use approx::assert_relative_eq;

    #[test]
    fn segment_distance_cases() {
        let (q1, q2) = (Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0));
        assert_relative_eq!(
            segment_distance(&Vector3::new(0.5, 2.0, 0.0), &q1, &q2),
            2.0
        );
        assert_relative_eq!(
            segment_distance(&Vector3::new(-3.0, 4.0, 0.0), &q1, &q2),
            5.0
        );
        assert_relative_eq!(
            segment_distance(&Vector3::new(4.0, 0.0, 4.0), &q1, &q2),
            5.0
        );
        assert_relative_eq!(
            segment_distance(&Vector3::new(0.0, 1.0, 0.0), &q1, &q1),
            1.0
        );
    }

    #[test]
    fn reasons_in_order() {
        let mesh = box_mesh([0.02, 0.02, 0.01], 0.005).unwrap();
        let x = mesh.vertices().to_vec();
        let is_fixed: Vec<bool> = x.iter().map(|p| p.z == 0.0).collect();
        let faces = mesh.surface_faces();
        let mut visible = vec![true; faces.len()];
        let centroid = |f: usize| faces[f].iter().map(|&v| x[v]).sum::<Vector3<f64>>() / 3.0;
        // Hide one top face far from the target.
        let hidden = (0..faces.len())
            .find(|&f| (centroid(f).z - 0.01).abs() < 1e-12 && centroid(f).x > 0.015)
            .unwrap();
        visible[hidden] = false;
        let target = [
            Vector3::new(0.0, 0.01, 0.01),
            Vector3::new(0.005, 0.01, 0.01),
        ];
        let reasons = exclusions(&mesh, &x, &is_fixed, &visible, &target, 3e-3);
        for (f, reason) in reasons.iter().enumerate() {
            let c = centroid(f);
            let near = segment_distance(&c, &target[0], &target[1]) < 3e-3;
            let expected = if faces[f].iter().any(|&v| is_fixed[v]) {
                Some("touches a fixed vertex")
            } else if f == hidden {
                Some("not visible")
            } else if near {
                Some("closer than l_min to the target segment")
            } else {
                None
            };
            assert_eq!(reason.as_ref().map(Exclusion::label), expected, "face {f}");
        }
        assert!(reasons
            .iter()
            .any(|r| matches!(r, Some(Exclusion::NearTarget { .. }))));
        assert!(reasons.iter().any(Option::is_none));
        let text = Exclusion::NearTarget {
            distance: 1e-3,
            l_min: 5e-3,
        }
        .to_string();
        assert_eq!(
            text,
            "closer than l_min to the target segment (1.00 mm < 5.00 mm)"
        );
    }

    #[test]
    fn blocked_approaches_match_the_opposite_wall_analytically() {
        // The 45° groove: the right wall's normal n = (−cos 22.5°, 0, sin 22.5°) meets the left
        // wall (through the crease, normal (cos 22.5°, 0, sin 22.5°)) at a distance given by
        // the ray–plane formula; top faces (normal +z) are never blocked.
        let phantom = crate::mesh::groove_phantom(45.0, [0.08, 0.05, 0.03], 0.015, 0.005).unwrap();
        let (mesh, crease) = (phantom.mesh, phantom.crease);
        let x = mesh.vertices().to_vec();
        let clearance = 0.01;
        let mut excluded = vec![None; mesh.surface_faces().len()];
        exclude_blocked(&mesh, &x, clearance, &mut excluded).unwrap();
        let half = 22.5f64.to_radians();
        let left_normal = Vector3::new(half.cos(), 0.0, half.sin());
        let c0 = crease[0];
        let mut checked = 0;
        for (f, face) in mesh.surface_faces().iter().enumerate() {
            let corners = face.map(|v| x[v]);
            let centroid = (corners[0] + corners[1] + corners[2]) / 3.0;
            let n = (corners[1] - corners[0])
                .cross(&(corners[2] - corners[0]))
                .normalize();
            if n.z > 1.0 - 1e-12 {
                assert!(excluded[f].is_none(), "top face {f} blocked");
            }
            let right_wall = (n.x + half.cos()).abs() < 1e-9 && centroid.x > c0.x;
            if right_wall {
                let t = -(centroid - c0).dot(&left_normal) / n.dot(&left_normal);
                match &excluded[f] {
                    Some(Exclusion::Blocked { distance, .. }) => {
                        assert_relative_eq!(*distance, t, epsilon = 1e-9);
                        checked += 1;
                    }
                    None => assert!(t >= clearance - 1e-9, "face {f}: wall {t} m away"),
                    other => panic!("face {f}: {other:?}"),
                }
            }
        }
        assert!(checked > 0, "some right-wall faces are blocked");
    }
}
