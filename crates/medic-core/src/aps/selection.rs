//! APS end to end (paper Eq. 15, Algorithm 1 line 7): exclusions, J_avg of every remaining
//! surface face from the shared factorization (in parallel), scores, greedy argmax.
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Matrix2x3, Vector3};
use rayon::prelude::*;

use super::{
    exclude_blocked, exclusions, score, ApsError, CandidateJacobians, CandidateScore, Exclusion,
};
use crate::dynamics::Simulator;
use crate::exposure::ExposureObjective;

/// The parameters of Eq. 14–15.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApsParams {
    /// l_min (m): smallest distance from a candidate's centroid to the target segment.
    pub l_min: f64,
    /// α (dimensionless): weight of the shear term in M.
    pub alpha: f64,
    /// Clearance (m) the outward normal of a candidate must have before it meets the tissue,
    /// so the tool can approach and press it (beyond the paper); 0 disables the test.
    pub clearance: f64,
}

impl Default for ApsParams {
    /// l_min = 5 mm, α = 0.1, clearance 0 (the paper's candidate set).
    fn default() -> Self {
        Self {
            l_min: 5e-3,
            alpha: 0.1,
            clearance: 0.0,
        }
    }
}

impl ApsParams {
    /// Checks the ranges: l_min, α and the clearance finite and ≥ 0.
    ///
    /// # Errors
    /// [`ApsError::InvalidParameter`] naming the bad value.
    pub fn validate(&self) -> Result<(), ApsError> {
        for (name, value) in [
            ("l_min", self.l_min),
            ("alpha", self.alpha),
            ("clearance", self.clearance),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ApsError::InvalidParameter(format!(
                    "{name} must be finite and >= 0, got {value}"
                )));
            }
        }
        Ok(())
    }
}

/// Wall times (s) of one selection.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ApsTimings {
    /// Assembling H₀.
    pub assembly_seconds: f64,
    /// AMD ordering and supernodal symbolic analysis of H₀'s pattern.
    pub symbolic_seconds: f64,
    /// Numeric Cholesky of H₀.
    pub factorization_seconds: f64,
    /// Selected inversion of H₀ on its factor's structure.
    pub inversion_seconds: f64,
    /// z = H₀⁻¹ aᵀ (two solves).
    pub solve_seconds: f64,
    /// J_avg and M of every candidate (parallel).
    pub candidates_seconds: f64,
    /// The whole call, objective rows and exclusions included.
    pub total_seconds: f64,
}

/// The outcome of APS.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// The chosen surface face (index into `mesh.surface_faces()`).
    pub face: usize,
    /// p₀* (m): its centroid at the state.
    pub point: Vector3<f64>,
    /// Its score M (1/m).
    pub score: f64,
    /// M of every surface face, NaN where excluded.
    pub scores: Vec<f64>,
    /// J_avg (rows wedge, shear; 1/m) of every candidate, `None` where excluded.
    pub jacobians: Vec<Option<Matrix2x3<f64>>>,
    /// The parts of M of every candidate, `None` where excluded.
    pub details: Vec<Option<CandidateScore>>,
    /// Why each face is excluded, `None` for candidates.
    pub exclusions: Vec<Option<Exclusion>>,
    /// Number of candidates scored.
    pub n_candidates: usize,
    /// Where the time went.
    pub timings: ApsTimings,
}

/// APS at state `x` (m) of `simulator`'s tissue for the request `objective`, with the visible
/// faces `visible` (one per surface face, M^vis): J_avg of every admissible face from one
/// factorization and selected inversion of H₀, M (Eq. 14), and the greedy argmax (Eq. 15; ties
/// go to the lowest face index). Candidates run in parallel; the result does not depend on the
/// thread count. The contact is the face alone (the paper's coupling), whatever the radius the
/// loop later couples with.
///
/// # Errors
/// [`ApsError::InvalidParameter`] for bad `params`; [`ApsError::InvalidInput`] for a mask of the
/// wrong length, an objective on a different mesh or with no valid wedge value at `x`;
/// [`ApsError::Solver`] for a malformed state or an H₀ that is not positive definite;
/// [`ApsError::NoCandidate`] when every face is excluded.
pub fn select_assistance_position(
    simulator: &Simulator,
    x: &[Vector3<f64>],
    objective: &ExposureObjective,
    visible: &[bool],
    params: &ApsParams,
) -> Result<Selection, ApsError> {
    let start = Instant::now();
    params.validate()?;
    let mesh = simulator.mesh();
    let faces = mesh.surface_faces();
    if visible.len() != faces.len() {
        return Err(ApsError::InvalidInput(format!(
            "visible has {} entries, the surface has {} faces",
            visible.len(),
            faces.len()
        )));
    }
    let target_mesh = objective.dissection().mesh();
    let same_mesh = Arc::ptr_eq(target_mesh, mesh)
        || (target_mesh.vertices() == mesh.vertices() && target_mesh.tets() == mesh.tets());
    if !same_mesh {
        return Err(ApsError::InvalidInput(
            "the objective's dissection lives on a different mesh than the simulator's".into(),
        ));
    }
    if x.len() != mesh.n_vertices() {
        return Err(ApsError::InvalidInput(format!(
            "x has {} positions, the mesh has {} vertices",
            x.len(),
            mesh.n_vertices()
        )));
    }
    let average = objective.average_jacobian(x)?;
    if average.wedge_rows == 0 {
        return Err(ApsError::InvalidInput(
            "no wedge value of the objective is valid at x: candidates cannot be scored".into(),
        ));
    }
    let target = objective.dissection().points(x)?;
    let mut excluded = exclusions(
        mesh,
        x,
        simulator.boundary().fixed_mask(),
        visible,
        &target,
        params.l_min,
    );
    exclude_blocked(mesh, x, params.clearance, &mut excluded)
        .map_err(|e| ApsError::InvalidInput(e.to_string()))?;
    if excluded.iter().all(Option::is_some) {
        return Err(ApsError::NoCandidate(summary(&excluded)));
    }
    let shared = CandidateJacobians::new(simulator, x, &average)?;
    let candidates_start = Instant::now();
    let results: Vec<Option<Result<Matrix2x3<f64>, String>>> = (0..faces.len())
        .into_par_iter()
        .map(|f| excluded[f].is_none().then(|| shared.jacobian(&faces[f])))
        .collect();
    let mut scores = vec![f64::NAN; faces.len()];
    let mut jacobians = vec![None; faces.len()];
    let mut details = vec![None; faces.len()];
    for (f, result) in results.into_iter().enumerate() {
        match result {
            None => {}
            Some(Err(message)) => excluded[f] = Some(Exclusion::JacobianFailed(message)),
            Some(Ok(j)) => {
                let s = score(&j, params.alpha);
                scores[f] = s.value;
                jacobians[f] = Some(j);
                details[f] = Some(s);
            }
        }
    }
    let candidates_seconds = candidates_start.elapsed().as_secs_f64();
    let mut best: Option<usize> = None;
    for (f, &value) in scores.iter().enumerate() {
        if !value.is_nan() && best.is_none_or(|b| value > scores[b]) {
            best = Some(f);
        }
    }
    let Some(face) = best else {
        return Err(ApsError::NoCandidate(summary(&excluded)));
    };
    let tri = faces[face];
    let share = shared.timings();
    let n_candidates = jacobians.iter().filter(|j| j.is_some()).count();
    Ok(Selection {
        face,
        point: (x[tri[0]] + x[tri[1]] + x[tri[2]]) / 3.0,
        score: scores[face],
        scores,
        jacobians,
        details,
        exclusions: excluded,
        n_candidates,
        timings: ApsTimings {
            assembly_seconds: share.assembly_seconds,
            symbolic_seconds: share.symbolic_seconds,
            factorization_seconds: share.factorization_seconds,
            inversion_seconds: share.inversion_seconds,
            solve_seconds: share.solve_seconds,
            candidates_seconds,
            total_seconds: start.elapsed().as_secs_f64(),
        },
    })
}

/// "n faces: k label, ..." for the error message.
fn summary(excluded: &[Option<Exclusion>]) -> String {
    let mut counts: BTreeMap<&'static str, usize> = BTreeMap::new();
    for e in excluded.iter().flatten() {
        *counts.entry(e.label()).or_default() += 1;
    }
    let parts: Vec<String> = counts.iter().map(|(k, v)| format!("{v} {k}")).collect();
    format!(
        "{} faces, all excluded: {}",
        excluded.len(),
        parts.join(", ")
    )
}
