//! The tissue simulator: an immutable model (mesh, material, attachment), the end-effector
//! coupling, and the forward model x_t = f(x_{t−1}, p_t) (paper Eq. 1).
use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};

use super::colouring::Colouring;
use super::{xpbd, Boundary, ElasticEnergy, Material, SolveReport, SolverError, SolverParams};
use crate::mesh::TetMesh;

/// Quasi-static simulator of one tissue mesh.
#[derive(Debug, Clone)]
pub struct Simulator {
    mesh: Arc<TetMesh>,
    material: Material,
    params: SolverParams,
    energy: ElasticEnergy,
    boundary: Boundary,
    colouring: Colouring,
    rotations: Vec<Matrix3<f64>>,
    last_report: Option<SolveReport>,
}

impl Simulator {
    /// A simulator with vertices `fixed` held at rest and nothing coupled.
    ///
    /// # Errors
    /// [`SolverError::InvalidParameter`] for a bad material or parameters,
    /// [`SolverError::InvalidInput`] for a fixed index out of range.
    pub fn new(
        mesh: Arc<TetMesh>,
        fixed: &[usize],
        material: Material,
        params: SolverParams,
    ) -> Result<Self, SolverError> {
        material.validate()?;
        params.validate()?;
        let energy = ElasticEnergy::new(&mesh, &material);
        let boundary = Boundary::new(mesh.n_vertices(), fixed)?;
        let colouring = Colouring::new(&mesh, energy.adjacency(), boundary.free());
        let rotations = vec![Matrix3::identity(); mesh.tets().len()];
        Ok(Self {
            mesh,
            material,
            params,
            energy,
            boundary,
            colouring,
            rotations,
            last_report: None,
        })
    }

    /// The mesh.
    pub fn mesh(&self) -> &Arc<TetMesh> {
        &self.mesh
    }

    /// The material.
    pub fn material(&self) -> Material {
        self.material
    }

    /// The solver settings.
    pub fn params(&self) -> SolverParams {
        self.params
    }

    /// Replaces the solver settings.
    ///
    /// # Errors
    /// [`SolverError::InvalidParameter`] for out-of-range settings.
    pub fn set_params(&mut self, params: SolverParams) -> Result<(), SolverError> {
        params.validate()?;
        self.params = params;
        Ok(())
    }

    /// The energy terms.
    pub fn energy_terms(&self) -> &ElasticEnergy {
        &self.energy
    }

    /// The boundary conditions.
    pub fn boundary(&self) -> &Boundary {
        &self.boundary
    }

    /// Couples surface face `face` (optionally every surface vertex within `radius` m of its
    /// centroid) at state `x` to the end effector; p₀ = the face centroid in `x`.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a bad state, face or radius.
    pub fn couple(
        &mut self,
        x: &[Vector3<f64>],
        face: usize,
        radius: Option<f64>,
    ) -> Result<(), SolverError> {
        self.check_state(x)?;
        self.boundary.couple(&self.mesh, x, face, radius)?;
        self.recolour();
        Ok(())
    }

    /// Removes the end-effector coupling.
    pub fn uncouple(&mut self) {
        self.boundary.uncouple();
        self.recolour();
    }

    /// f(x_prev, p): imposes the boundary conditions for end-effector position `p` (m) on
    /// `x_prev`, then minimises the energy over the free vertices from there. At the iteration
    /// cap the last iterate is returned with `last_report().converged == false`, unless
    /// `strict`.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position;
    /// [`SolverError::NotConverged`] at the cap when `strict`.
    pub fn solve(
        &mut self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        let mut x = self.constrained(x_prev, p)?;
        let report = xpbd::solve(
            &self.energy,
            &self.colouring,
            self.boundary.free(),
            &self.params,
            &mut x,
            &mut self.rotations,
        );
        let failed = self.params.strict && !report.converged;
        let (iterations, residual) = (report.iterations, report.residual);
        self.last_report = Some(report);
        if failed {
            return Err(SolverError::NotConverged {
                iterations,
                residual,
                tolerance: self.params.tolerance,
            });
        }
        Ok(x)
    }

    /// The report of the last [`Simulator::solve`].
    pub fn last_report(&self) -> Option<&SolveReport> {
        self.last_report.as_ref()
    }

    /// E (J) of `x` with the boundary conditions for `p` imposed.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position.
    pub fn energy(&self, x: &[Vector3<f64>], p: &Vector3<f64>) -> Result<f64, SolverError> {
        let x = self.constrained(x, p)?;
        let rotations = self.rotations_at(&x);
        Ok(self.energy.value(&x, &rotations))
    }

    /// ∂E/∂x (N) of `x` with the boundary conditions for `p` imposed, every vertex (rows of
    /// fixed and coupled vertices are the reactions on them).
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position.
    pub fn gradient(
        &self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        let x = self.constrained(x, p)?;
        let rotations = self.rotations_at(&x);
        Ok(self.energy.gradient(&x, &rotations))
    }

    /// The dimensionless residual max_free |∂E/∂x_v| / F of `x` with the conditions imposed.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position.
    pub fn residual(&self, x: &[Vector3<f64>], p: &Vector3<f64>) -> Result<f64, SolverError> {
        let x = self.constrained(x, p)?;
        let rotations = self.rotations_at(&x);
        Ok(self.energy.residual(&x, &rotations, self.boundary.free()))
    }

    fn rotations_at(&self, x: &[Vector3<f64>]) -> Vec<Matrix3<f64>> {
        let mut rotations = self.rotations.clone();
        self.energy.update_rotations(x, &mut rotations);
        rotations
    }

    fn constrained(
        &self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        self.check_state(x)?;
        if !p.iter().all(|c| c.is_finite()) {
            return Err(SolverError::InvalidInput(format!(
                "end-effector position has a non-finite coordinate: {p:?}"
            )));
        }
        let mut x = x.to_vec();
        self.boundary.apply(&mut x, self.mesh.vertices(), p);
        Ok(x)
    }

    fn check_state(&self, x: &[Vector3<f64>]) -> Result<(), SolverError> {
        let n = self.mesh.n_vertices();
        if x.len() != n {
            return Err(SolverError::InvalidInput(format!(
                "state has {} vertices, the mesh has {n}",
                x.len()
            )));
        }
        if let Some(v) = x.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(SolverError::InvalidInput(format!(
                "state vertex {v} has a non-finite coordinate"
            )));
        }
        Ok(())
    }

    fn recolour(&mut self) {
        self.colouring = Colouring::new(&self.mesh, self.energy.adjacency(), self.boundary.free());
    }
}
