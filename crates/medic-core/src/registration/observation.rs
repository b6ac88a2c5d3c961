//! The observation a registered solve fits: a point cloud (world frame, m), which surface faces
//! the camera sees, and how strongly to fit.
use nalgebra::Vector3;

use super::RegistrationError;

/// A point cloud and the visible faces it constrains.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloudObservation {
    /// Finite cloud points (m, world frame); non-finite input points are dropped.
    pub points: Vec<Vector3<f64>>,
    /// Input points dropped because a coordinate was NaN or infinite.
    pub dropped: usize,
    /// Per surface face: whether the camera sees it (M^vis).
    pub visible: Vec<bool>,
    /// Dimensionless fit weight: each Chamfer direction's terms together are as stiff as
    /// `weight` × (E_d + E_s) × L̄ per model sample (L̄ the mean rest edge length).
    pub weight: f64,
    /// Pairs farther apart than this (m) are left out (outliers); `None` keeps all pairs, which
    /// makes every outer iteration lower the total energy.
    pub max_distance: Option<f64>,
    /// Cap on the outer (correspondence) iterations.
    pub max_outer_iterations: usize,
    /// Whether the model samples are pulled onto the cloud's surfels (a disc fitted to each
    /// point's neighbours) rather than onto its points: the fit then slides freely along the
    /// observed surface.
    pub surfels: bool,
}

impl PointCloudObservation {
    /// Checks the settings and drops non-finite points.
    ///
    /// # Errors
    /// [`RegistrationError::InvalidParameter`] for a weight that is not finite and ≥ 0, a
    /// non-positive distance, or zero outer iterations.
    pub fn new(
        points: Vec<Vector3<f64>>,
        visible: Vec<bool>,
        weight: f64,
        max_distance: Option<f64>,
        max_outer_iterations: usize,
        surfels: bool,
    ) -> Result<Self, RegistrationError> {
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(RegistrationError::InvalidParameter(format!(
                "weight must be finite and >= 0, got {weight}"
            )));
        }
        if let Some(d) = max_distance {
            if !(d.is_finite() && d > 0.0) {
                return Err(RegistrationError::InvalidParameter(format!(
                    "max_distance must be finite and > 0 m, got {d}"
                )));
            }
        }
        if max_outer_iterations == 0 {
            return Err(RegistrationError::InvalidParameter(
                "max_outer_iterations must be at least 1".into(),
            ));
        }
        let total = points.len();
        let points: Vec<Vector3<f64>> = points
            .into_iter()
            .filter(|p| p.iter().all(|c| c.is_finite()))
            .collect();
        let dropped = total - points.len();
        Ok(Self {
            dropped,
            points,
            visible,
            weight,
            max_distance,
            max_outer_iterations,
            surfels,
        })
    }
}

/// What a registered solve did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RegistrationReport {
    /// Outer (correspondence) iterations run.
    pub outer_iterations: usize,
    /// Total energy (elastic + Chamfer, J) at the start and the end of each outer iteration,
    /// with that iteration's correspondences: `[start₀, end₀, start₁, end₁, …]`.
    pub total_energy: Vec<f64>,
    /// Model-sample → cloud pairs in the last outer iteration.
    pub model_to_cloud: usize,
    /// Cloud → visible-surface pairs in the last outer iteration.
    pub cloud_to_model: usize,
    /// Input points dropped as non-finite.
    pub dropped_points: usize,
    /// True when no pair could be formed (empty cloud or nothing visible): the state is the
    /// model's prediction without registration.
    pub fell_back: bool,
}
