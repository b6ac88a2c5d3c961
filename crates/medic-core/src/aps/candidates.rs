//! J_avg of any candidate contact from one shared factorization (paper Eq. 11; DESIGN.md §3
//! "Many candidate faces").
//!
//! With H₀ the exact Hessian at x with only the attachment fixed and B the selector of the
//! coupled vertices' DOFs, J_d = H₀⁻¹Bᵀ (B H₀⁻¹ Bᵀ)⁻¹ E₃ (E₃ stacks one I₃ per coupled vertex) —
//! the same dx/dp as factoring with the contact pinned. Composed with the rows a = [∂avg(Θᵉ)/∂x;
//! ∂avg(Θˢ)/∂x] (restricted to the non-fixed DOFs, where J_d is not zero):
//!
//! J_avg = a J_d = (B z)ᵀ S⁻¹ E₃,  z = H₀⁻¹ aᵀ (two solves),  S = B H₀⁻¹ Bᵀ.
//!
//! S of a face lies in the structure of H₀'s Cholesky factor (the face's vertices share tets),
//! so one selected inversion gives S for every face.
use std::time::Instant;

use nalgebra::{DMatrix, Matrix2x3, Vector3};

use super::ApsError;
use crate::diff::{SelectedInverse, SupernodalCholesky, SupernodalSymbolic};
use crate::dynamics::Simulator;
use crate::exposure::AverageJacobian;

/// Wall times (s) of building the shared factorization.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShareTimings {
    /// Assembling H₀.
    pub assembly_seconds: f64,
    /// AMD ordering and supernodal symbolic analysis.
    pub symbolic_seconds: f64,
    /// Numeric Cholesky of H₀.
    pub factorization_seconds: f64,
    /// Selected inversion (Takahashi's recurrence).
    pub inversion_seconds: f64,
    /// The two solves z = H₀⁻¹ aᵀ.
    pub solve_seconds: f64,
}

/// H₀ factored and selectively inverted at one state, with z = H₀⁻¹ aᵀ for the objective's
/// average rows: J_avg of any contact patch in O(patch²) work.
#[derive(Debug, Clone)]
pub struct CandidateJacobians {
    /// DOF block of every vertex (`None` when fixed): DOFs 3·block + axis.
    vertex_block: Vec<Option<usize>>,
    /// Number of DOFs n.
    n: usize,
    inverse: SelectedInverse,
    /// z = H₀⁻¹ aᵀ, n × 2 column-major (column 0 wedge, 1 shear), 1/m · m²/N.
    z: Vec<f64>,
    timings: ShareTimings,
}

impl CandidateJacobians {
    /// Assembles H₀ of `simulator` at state `x` (m), factors it, inverts it on the factor's
    /// structure and solves for the average rows `average` (from the objective at the same x).
    ///
    /// # Errors
    /// [`ApsError::Solver`] for a malformed state or an H₀ that is not positive definite;
    /// [`ApsError::InvalidInput`] when `average` has columns beyond the mesh.
    pub fn new(
        simulator: &Simulator,
        x: &[Vector3<f64>],
        average: &AverageJacobian,
    ) -> Result<Self, ApsError> {
        let mut timings = ShareTimings::default();
        let start = Instant::now();
        let (pattern, matrix) = simulator.attachment_hessian(x)?;
        timings.assembly_seconds = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let symbolic = SupernodalSymbolic::new(pattern.symbolic().as_ref())?;
        timings.symbolic_seconds = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let factor = SupernodalCholesky::new(&symbolic, matrix.as_faer(pattern))?;
        timings.factorization_seconds = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let inverse = SelectedInverse::new(factor);
        timings.inversion_seconds = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let n = pattern.n_dofs();
        let mut z = vec![0.0; 2 * n];
        for (r, row) in [&average.wedge, &average.shear].into_iter().enumerate() {
            for (&column, &value) in row.indices.iter().zip(&row.values) {
                let vertex = column / 3;
                if vertex >= x.len() {
                    return Err(ApsError::InvalidInput(format!(
                        "average Jacobian column {column} is beyond the mesh's {} vertices",
                        x.len()
                    )));
                }
                if let Some(block) = pattern.vertex_block(vertex) {
                    z[r * n + 3 * block + column % 3] += value;
                }
            }
        }
        inverse.factor().solve_in_place(&mut z);
        timings.solve_seconds = start.elapsed().as_secs_f64();
        Ok(Self {
            vertex_block: (0..x.len()).map(|v| pattern.vertex_block(v)).collect(),
            n,
            inverse,
            z,
            timings,
        })
    }

    /// How long each stage took.
    pub fn timings(&self) -> ShareTimings {
        self.timings
    }

    /// The selected inverse of H₀ (entries on its factor's structure, DOF = 3·block + axis).
    pub fn inverse(&self) -> &SelectedInverse {
        &self.inverse
    }

    /// J_avg (2 × 3, rows wedge and shear, 1/m of end-effector motion) when `vertices` are
    /// coupled rigidly to the end effector.
    ///
    /// # Errors
    /// A message when a vertex is fixed or out of range, an entry of B H₀⁻¹ Bᵀ lies outside the
    /// factor's structure (a patch larger than one face), that block is not positive definite,
    /// or the result is not finite.
    pub fn jacobian(&self, vertices: &[usize]) -> Result<Matrix2x3<f64>, String> {
        if vertices.is_empty() {
            return Err("no coupled vertex".into());
        }
        let mut dofs = Vec::with_capacity(3 * vertices.len());
        for &v in vertices {
            let block = self
                .vertex_block
                .get(v)
                .ok_or_else(|| format!("vertex {v} out of range"))?
                .ok_or_else(|| format!("vertex {v} is fixed"))?;
            dofs.extend((0..3).map(|k| 3 * block + k));
        }
        let m = dofs.len();
        let s = self.inverse.block(&dofs).ok_or_else(|| {
            "an entry of B H0^-1 B^T lies outside the factor's structure".to_string()
        })?;
        let s = DMatrix::from_row_slice(m, m, &s);
        let e3 = DMatrix::from_fn(m, 3, |i, axis| if i % 3 == axis { 1.0 } else { 0.0 });
        let weights = s
            .cholesky()
            .ok_or_else(|| "B H0^-1 B^T is not positive definite".to_string())?
            .solve(&e3);
        let n = self.n;
        let jacobian = Matrix2x3::<f64>::from_fn(|r, axis| {
            dofs.iter()
                .enumerate()
                .map(|(i, &dof)| self.z[r * n + dof] * weights[(i, axis)])
                .sum()
        });
        if jacobian.iter().all(|v| v.is_finite()) {
            Ok(jacobian)
        } else {
            Err("J_avg is not finite".into())
        }
    }
}
