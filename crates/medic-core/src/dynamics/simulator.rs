//! The tissue simulator: an immutable model (mesh, material, attachment), the end-effector
//! coupling, and the forward model x_t = f(x_{t−1}, p_t) (paper Eq. 1).
use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};

use super::boundary::contact_patch;
use super::colouring::Colouring;
use super::constraints::Attachments;
use super::newton::{self, NewtonProblem};
use super::{
    xpbd, Boundary, ElasticEnergy, Material, Method, SolveReport, SolverError, SolverParams,
};
use crate::diff::{
    jacobian_rhs, per_vertex, AttachmentJacobian, Curvature, HessianMatrix, HessianPattern,
    LinearSolveReport, ReusingSolver,
};
use crate::mesh::TetMesh;
use crate::parallel::on_worker;
use crate::registration::{
    chamfer_attachments, CloudIndex, PointCloudObservation, RegistrationReport,
};
use crate::CoreError;

/// A registered solve stops its outer iterations when the total energy fell by at most this
/// fraction in the last one.
pub const OUTER_TOLERANCE: f64 = 1e-4;

/// Relative residual to which CG solves the Jacobian system (on the stale factor or a fresh
/// single-precision one) — or the solver's residual tolerance where that is looser: J_d taken
/// at a state converged to relative residual r is itself off by about r (the loop's solves stop
/// at 1e-3), so a tighter linear solve buys nothing.
pub const JACOBIAN_TOLERANCE: f64 = 1e-6;

/// The last J_d with the state and end-effector position it was taken at: the next J_d's CG
/// starts from it, and a solve from that state starts from the first-order prediction.
#[derive(Debug, Clone)]
struct JacobianMemo {
    x: Vec<Vector3<f64>>,
    p: Vector3<f64>,
    columns: Vec<f64>,
}

/// CG iterations a registered Newton step may take on a stale factor before the next step
/// factors afresh: its single right-hand side makes a CG iteration cheap (≈0.8 ms on the
/// default model against ≈7 ms for a factorization), unlike J_d's three.
const REGISTERED_REFACTOR_AFTER: usize = 8;

/// The reusing linear solvers of a [`Simulator`], one per kind of matrix.
#[derive(Debug, Clone)]
struct LinearSolvers {
    /// Forward Newton steps and J_d from the exact Hessian: at a forward equilibrium the last
    /// Newton step's (projected) Hessian is close to the exact one and freshest.
    forward: ReusingSolver,
    /// Registered Newton steps (the Chamfer terms added): in the loop (Algorithm 1 line 11)
    /// J_d's matrix lacks those terms, so sharing one factor made J_d's CG fail every step.
    registered: ReusingSolver,
    /// J_d from the projected Hessian (the loop's fall-back, DESIGN.md §3).
    projected_jacobian: ReusingSolver,
}

impl Default for LinearSolvers {
    fn default() -> Self {
        let mut registered = ReusingSolver::default();
        registered.policy.refactor_after = REGISTERED_REFACTOR_AFTER;
        Self {
            forward: ReusingSolver::default(),
            registered,
            projected_jacobian: ReusingSolver::default(),
        }
    }
}

/// Quasi-static simulator of one tissue mesh.
#[derive(Debug, Clone)]
pub struct Simulator {
    mesh: Arc<TetMesh>,
    material: Material,
    stiffness_scale: Vec<f64>,
    params: SolverParams,
    energy: ElasticEnergy,
    boundary: Boundary,
    colouring: Colouring,
    rotations: Vec<Matrix3<f64>>,
    pattern: HessianPattern,
    /// The factorizations reused across calls, one per kind of matrix: each is a good
    /// preconditioner for the next matrix of its kind, rarely for the others (a registered
    /// Newton step's Hessian carries the Chamfer terms, J_d's does not).
    linear: LinearSolvers,
    last_report: Option<SolveReport>,
    last_jacobian_report: Option<LinearSolveReport>,
    last_jacobian: Option<JacobianMemo>,
    last_registration_report: Option<RegistrationReport>,
    /// The Chamfer terms of the last registered solve's final outer iteration (its
    /// correspondences), for [`Simulator::registered_jacobian`].
    registration_terms: Option<Attachments>,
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
        let stiffness_scale = vec![1.0; mesh.tets().len()];
        let energy = ElasticEnergy::new(&mesh, &material, &stiffness_scale);
        let boundary = Boundary::new(mesh.n_vertices(), fixed)?;
        let colouring = Colouring::new(&mesh, energy.adjacency(), boundary.free());
        let rotations = vec![Matrix3::identity(); mesh.tets().len()];
        let pattern = HessianPattern::new(&mesh, boundary.fixed_mask())?;
        Ok(Self {
            mesh,
            material,
            stiffness_scale,
            params,
            energy,
            boundary,
            colouring,
            rotations,
            pattern,
            linear: LinearSolvers::default(),
            last_report: None,
            last_jacobian_report: None,
            last_jacobian: None,
            last_registration_report: None,
            registration_terms: None,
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

    /// The per-tet stiffness factors (dimensionless; all 1 unless set).
    pub fn stiffness_scale(&self) -> &[f64] {
        &self.stiffness_scale
    }

    /// Scales both moduli in each tet by `scale[t]` (a spatial stiffness field, DESIGN.md §3)
    /// and forgets the cached factorization and Jacobian.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] unless there is one finite factor > 0 per tet.
    pub fn set_stiffness_scale(&mut self, scale: &[f64]) -> Result<(), SolverError> {
        if scale.len() != self.mesh.tets().len() {
            return Err(SolverError::InvalidInput(format!(
                "stiffness_scale needs one factor per tet ({}), got {}",
                self.mesh.tets().len(),
                scale.len()
            )));
        }
        if let Some(t) = scale.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(SolverError::InvalidInput(format!(
                "stiffness_scale[{t}] must be finite and > 0, got {}",
                scale[t]
            )));
        }
        self.stiffness_scale = scale.to_vec();
        self.energy = ElasticEnergy::new(&self.mesh, &self.material, scale);
        self.linear = LinearSolvers::default();
        self.last_jacobian = None;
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
        self.coupling_changed();
        Ok(())
    }

    /// Removes the end-effector coupling.
    pub fn uncouple(&mut self) {
        self.boundary.uncouple();
        self.coupling_changed();
    }

    /// f(x_prev, p): imposes the boundary conditions for end-effector position `p` (m) on
    /// `x_prev`, then minimises the energy over the free vertices from there. When the last
    /// [`Simulator::jacobian`] was taken at `x_prev` (the control loop's order), the start is
    /// the first-order prediction x_prev + J_d (p − p_prev) if its energy is lower. At the
    /// iteration cap the last iterate is returned with `last_report().converged == false`,
    /// unless `strict`.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position;
    /// [`SolverError::NotConverged`] at the cap when `strict`.
    pub fn solve(
        &mut self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        on_worker(|| self.solve_on_worker(x_prev, p))
    }

    fn solve_on_worker(
        &mut self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        let mut x = self.start(x_prev, p)?;
        let report = match self.params.method {
            Method::Xpbd => xpbd::solve(
                &self.energy,
                &self.colouring,
                self.boundary.free(),
                &self.params,
                &mut x,
                &mut self.rotations,
            ),
            Method::Newton => self.newton(&mut x, None)?.0,
        };
        self.finish(report)?;
        Ok(x)
    }

    /// The registered state x_t (Algorithm 1 line 11, paper Eq. 17): f(x_prev, p) with the
    /// Chamfer terms of `observation` added to the energy, their correspondences recomputed at
    /// the start of each outer iteration until the total energy stops falling (relative
    /// decrease ≤ [`OUTER_TOLERANCE`]) or the cap. Each inner minimisation is a Newton solve
    /// reusing the factorization. With no pair to fit (empty cloud, nothing visible) the result
    /// is the plain forward model, reported as a fall-back in
    /// [`Simulator::last_registration_report`].
    ///
    /// # Errors
    /// [`SolverError::InvalidParameter`] unless the method is Newton; the errors of
    /// [`Simulator::solve`]; `RegistrationError::InvalidMask` for a mask of the wrong length.
    pub fn solve_observed(
        &mut self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
        observation: &PointCloudObservation,
    ) -> Result<Vec<Vector3<f64>>, CoreError> {
        on_worker(|| self.solve_observed_on_worker(x_prev, p, observation))
    }

    fn solve_observed_on_worker(
        &mut self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
        observation: &PointCloudObservation,
    ) -> Result<Vec<Vector3<f64>>, CoreError> {
        if self.params.method != Method::Newton {
            return Err(SolverError::InvalidParameter(
                "registration needs method \"newton\"".into(),
            )
            .into());
        }
        // The cloud's KD-tree (one thread) is built while the start is computed.
        let (index, start) = rayon::join(
            || CloudIndex::new(&observation.points, observation.surfels),
            || self.start(x_prev, p),
        );
        let mut x = start?;
        let mut registration = RegistrationReport {
            dropped_points: observation.dropped,
            ..RegistrationReport::default()
        };
        let sample_stiffness =
            observation.weight * self.energy.characteristic_force() / self.mesh.mean_edge_length();
        let mut last = None;
        let mut final_terms = None;
        let mut held = vec![None; observation.points.len()];
        for _ in 0..observation.max_outer_iterations {
            let Some(index) = &index else { break };
            let (terms, counts) = chamfer_attachments(
                &self.mesh,
                &x,
                observation,
                index,
                sample_stiffness,
                &mut held,
            )?;
            if terms.is_empty() {
                break;
            }
            registration.model_to_cloud = counts.model_to_cloud;
            registration.cloud_to_model = counts.cloud_to_model;
            // New correspondences: the last factor preconditions their matrix poorly (17–21
            // CG iterations in the loop against one after a fresh factorization).
            self.linear.registered.refactor_next();
            let (report, [before, after]) = self.newton(&mut x, Some(&terms))?;
            last = Some(report);
            final_terms = Some(terms);
            registration.total_energy.extend([before, after]);
            registration.outer_iterations += 1;
            if before - after <= OUTER_TOLERANCE * before.abs() {
                break;
            }
        }
        self.registration_terms = final_terms;
        let report = match last {
            Some(report) => report,
            None => {
                registration.fell_back = true;
                self.newton(&mut x, None)?.0
            }
        };
        self.last_registration_report = Some(registration);
        self.finish(report)?;
        Ok(x)
    }

    /// f(x_prev, p) with the Chamfer terms of the last registered solve, its correspondences
    /// held (one Newton solve, no re-pairing): the map whose derivative
    /// [`Simulator::registered_jacobian`] is.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position, or no registered
    /// solve before; [`SolverError::NotConverged`] at the cap when `strict`.
    pub fn solve_held(
        &mut self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        let Some(terms) = self.registration_terms.take() else {
            return Err(no_registered_solve());
        };
        let result = on_worker(|| {
            let mut x = self.start(x_prev, p)?;
            let (report, _) = self.newton(&mut x, Some(&terms))?;
            self.finish(report)?;
            Ok(x)
        });
        self.registration_terms = Some(terms);
        result
    }

    /// What the last [`Simulator::solve_observed`] did.
    pub fn last_registration_report(&self) -> Option<&RegistrationReport> {
        self.last_registration_report.as_ref()
    }

    /// The boundary conditions for `p` imposed on `x_prev`, replaced by the first-order
    /// prediction x_prev + J_d (p − p_prev) when the last J_d was taken at `x_prev` and the
    /// prediction has the lower energy; the rotations become polar(A_t) of the chosen start
    /// (Newton starts from them; XPBD as warm starts).
    fn start(
        &mut self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        let x = self.constrained(x_prev, p)?;
        let plain = self.rotations_at(&x);
        if let Some(predicted) = self.predicted_start(x_prev, p) {
            let rotations = self.rotations_at(&predicted);
            if self.energy.value(&predicted, &rotations) < self.energy.value(&x, &plain) {
                self.rotations = rotations;
                return Ok(predicted);
            }
        }
        self.rotations = plain;
        Ok(x)
    }

    /// Newton from `x` with the current coupling and optional extra attachments; the report
    /// and the total energy (J) before and after.
    fn newton(
        &mut self,
        x: &mut [Vector3<f64>],
        attachments: Option<&Attachments>,
    ) -> Result<(SolveReport, [f64; 2]), SolverError> {
        let problem = NewtonProblem {
            energy: &self.energy,
            pattern: &self.pattern,
            free: self.boundary.free(),
            is_coupled: &self.boundary.coupled_mask(),
            attachments,
        };
        newton::solve(
            &problem,
            &self.params,
            if attachments.is_some() {
                &mut self.linear.registered
            } else {
                &mut self.linear.forward
            },
            x,
            &mut self.rotations,
        )
    }

    /// Stores the report; in strict mode a solve that did not converge is an error.
    fn finish(&mut self, report: SolveReport) -> Result<(), SolverError> {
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
        Ok(())
    }

    /// The report of the last [`Simulator::solve`].
    pub fn last_report(&self) -> Option<&SolveReport> {
        self.last_report.as_ref()
    }

    /// J_d = dx/dp (one 3×3 block per vertex, `[v][(k, axis)] = ∂x_{v,k}/∂p_axis`) at `x` with
    /// the boundary conditions for `p` imposed, by implicit differentiation with the exact
    /// Hessian (DESIGN.md §3). Coupled rows are I, fixed rows 0. The last factorization is
    /// reused as a CG preconditioner (to [`JACOBIAN_TOLERANCE`], or the solver's tolerance where
    /// looser) and renewed when CG struggles.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or when nothing is coupled;
    /// [`SolverError::NotPositiveDefinite`] when the exact Hessian is not positive definite.
    pub fn jacobian(
        &mut self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Matrix3<f64>>, SolverError> {
        self.jacobian_with(x, p, Curvature::Exact)
    }

    /// [`Simulator::jacobian`] from the chosen Hessian: `Curvature::Projected` is the loop's
    /// documented fall-back at a registered state whose exact Hessian is not positive definite
    /// (DESIGN.md §3) — an approximation of dx/dp, not its value.
    ///
    /// # Errors
    /// As [`Simulator::jacobian`].
    pub fn jacobian_with(
        &mut self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
        curvature: Curvature,
    ) -> Result<Vec<Matrix3<f64>>, SolverError> {
        on_worker(|| self.jacobian_on_worker(x, p, curvature, false))
    }

    /// dx/dp of the last registered solve ([`Simulator::solve_observed`]) at its result `x`:
    /// the derivative of the registered problem — elastic energy plus the Chamfer terms of its
    /// final outer iteration, correspondences held — by implicit differentiation with the exact
    /// Hessian of both (docs/decisions.md). At the registered minimum that Hessian is positive
    /// definite, unlike the elastic one alone, which the registration holds away from its own
    /// equilibrium.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state, nothing coupled, or no registered
    /// solve before; [`SolverError::NotPositiveDefinite`] when the Hessian is not positive
    /// definite (`x` is not that solve's minimum).
    pub fn registered_jacobian(
        &mut self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Matrix3<f64>>, SolverError> {
        on_worker(|| self.jacobian_on_worker(x, p, Curvature::Exact, true))
    }

    fn jacobian_on_worker(
        &mut self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
        curvature: Curvature,
        registered: bool,
    ) -> Result<Vec<Matrix3<f64>>, SolverError> {
        if self.boundary.coupled().is_empty() {
            return Err(SolverError::InvalidInput(
                "nothing is coupled: call couple() before jacobian()".into(),
            ));
        }
        let terms = match (registered, &self.registration_terms) {
            (false, _) => None,
            (true, Some(terms)) => Some(terms),
            (true, None) => return Err(no_registered_solve()),
        };
        let x = self.constrained(x, p)?;
        let matrix = self.assemble(&x, curvature, terms);
        let mut columns = jacobian_rhs(&matrix);
        let guess = self
            .last_jacobian
            .as_ref()
            .map(|memo| memo.columns.as_slice());
        // Each kind of matrix reuses the factor of its own kind: the registered Newton's last
        // one was made at almost exactly the registered J_d's matrix.
        let solver = match (registered, curvature) {
            (true, _) => &mut self.linear.registered,
            (false, Curvature::Exact) => &mut self.linear.forward,
            (false, Curvature::Projected) => &mut self.linear.projected_jacobian,
        };
        let report = solver.solve(
            &self.pattern,
            &matrix,
            &mut columns,
            guess,
            JACOBIAN_TOLERANCE.max(self.params.tolerance),
        )?;
        self.last_jacobian_report = Some(report);
        let mut jacobian = per_vertex(&self.pattern, x.len(), &columns);
        self.last_jacobian = Some(JacobianMemo {
            x: x.clone(),
            p: *p,
            columns,
        });
        // Exactly I by definition (CG leaves them at I only to its tolerance).
        for &v in self.boundary.coupled() {
            jacobian[v] = Matrix3::identity();
        }
        Ok(jacobian)
    }

    /// The Hessian at `x` with the conditions for `p` imposed (`curvature` exact or projected),
    /// in the pattern's lower-triangle compressed columns, coupled rows/columns identity: the
    /// matrix [`Simulator::jacobian`] and Newton solve with.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position.
    pub fn hessian(
        &self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
        curvature: Curvature,
    ) -> Result<(&HessianPattern, HessianMatrix), SolverError> {
        let x = self.constrained(x, p)?;
        Ok((&self.pattern, self.assemble(&x, curvature, None)))
    }

    /// The Hessian at `x` (conditions already imposed), with the extra `terms` if any, with
    /// the current coupling prescribed.
    fn assemble(
        &self,
        x: &[Vector3<f64>],
        curvature: Curvature,
        terms: Option<&Attachments>,
    ) -> HessianMatrix {
        let rotations = self.rotations_at(x);
        HessianMatrix::assemble_with(
            &self.pattern,
            &self.energy,
            terms,
            x,
            &rotations,
            &self.boundary.coupled_mask(),
            curvature,
        )
    }

    /// What the last [`Simulator::jacobian`] did (CG iterations, fresh factorization).
    pub fn last_jacobian_report(&self) -> Option<&LinearSolveReport> {
        self.last_jacobian_report.as_ref()
    }

    /// H₀ — the exact Hessian at `x` with only the attachment fixed — factored once, for the
    /// J_d of any candidate contact (the Schur identity of DESIGN.md §3).
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state;
    /// [`SolverError::NotPositiveDefinite`] when H₀ is not positive definite.
    pub fn attachment_jacobian(
        &self,
        x: &[Vector3<f64>],
    ) -> Result<AttachmentJacobian, SolverError> {
        let (pattern, matrix) = self.attachment_hessian(x)?;
        AttachmentJacobian::new(pattern, &matrix)
    }

    /// H₀ assembled but not factored: the exact Hessian at `x` (fixed vertices put at rest)
    /// with only the attachment fixed, whatever is coupled — the matrix of
    /// [`Simulator::attachment_jacobian`], for factorizations of the caller's own (APS).
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state.
    pub fn attachment_hessian(
        &self,
        x: &[Vector3<f64>],
    ) -> Result<(&HessianPattern, HessianMatrix), SolverError> {
        self.check_state(x)?;
        let mut x = x.to_vec();
        self.boundary.apply_fixed(&mut x, self.mesh.vertices());
        let rotations = self.rotations_at(&x);
        let nothing = vec![false; x.len()];
        let matrix = HessianMatrix::assemble(
            &self.pattern,
            &self.energy,
            &x,
            &rotations,
            &nothing,
            Curvature::Exact,
        );
        Ok((&self.pattern, matrix))
    }

    /// J_d of a contact at `face` (optionally with `radius`) at state `x`, from the factored H₀
    /// of [`Simulator::attachment_jacobian`] at the same `x`, without refactoring.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a bad face or radius, or a patch of fixed vertices.
    pub fn candidate_jacobian(
        &self,
        h0: &AttachmentJacobian,
        x: &[Vector3<f64>],
        face: usize,
        radius: Option<f64>,
    ) -> Result<Vec<Matrix3<f64>>, SolverError> {
        self.check_state(x)?;
        let (vertices, _) = contact_patch(&self.mesh, x, face, radius)?;
        h0.candidate(&self.pattern, x.len(), &vertices)
    }

    /// E (J) of `x` with the boundary conditions for `p` imposed.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position, or one so far out that
    /// the energy overflows.
    pub fn energy(&self, x: &[Vector3<f64>], p: &Vector3<f64>) -> Result<f64, SolverError> {
        let x = self.constrained(x, p)?;
        let rotations = self.rotations_at(&x);
        let energy = self.energy.value(&x, &rotations);
        finite_at_state(energy, energy.is_finite(), "energy")
    }

    /// ∂E/∂x (N) of `x` with the boundary conditions for `p` imposed, every vertex (rows of
    /// fixed and coupled vertices are the reactions on them).
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position, or one so far out that
    /// the gradient overflows.
    pub fn gradient(
        &self,
        x: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Result<Vec<Vector3<f64>>, SolverError> {
        let x = self.constrained(x, p)?;
        let rotations = self.rotations_at(&x);
        let gradient = self.energy.gradient(&x, &rotations);
        let finite = gradient.iter().all(|g| g.iter().all(|c| c.is_finite()));
        finite_at_state(gradient, finite, "gradient")
    }

    /// The dimensionless residual max_free |∂E/∂x_v| / F of `x` with the conditions imposed.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a malformed state or position, or one so far out that
    /// the gradient overflows.
    pub fn residual(&self, x: &[Vector3<f64>], p: &Vector3<f64>) -> Result<f64, SolverError> {
        let x = self.constrained(x, p)?;
        let rotations = self.rotations_at(&x);
        let residual = self.energy.residual(&x, &rotations, self.boundary.free());
        finite_at_state(residual, residual.is_finite(), "residual")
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

    fn coupling_changed(&mut self) {
        self.colouring = Colouring::new(&self.mesh, self.energy.adjacency(), self.boundary.free());
        self.linear = LinearSolvers::default();
        self.last_jacobian = None;
    }

    /// x_prev + J_d (p − p_prev) on the free vertices, boundary conditions for `p` imposed, when
    /// the last J_d was taken at exactly `x_prev`.
    fn predicted_start(
        &self,
        x_prev: &[Vector3<f64>],
        p: &Vector3<f64>,
    ) -> Option<Vec<Vector3<f64>>> {
        let memo = self
            .last_jacobian
            .as_ref()
            .filter(|memo| memo.x == x_prev)?;
        let jacobian = per_vertex(&self.pattern, x_prev.len(), &memo.columns);
        let shift = p - memo.p;
        let mut x: Vec<Vector3<f64>> = x_prev
            .iter()
            .zip(&jacobian)
            .map(|(x, j)| x + j * shift)
            .collect();
        self.boundary.apply(&mut x, self.mesh.vertices(), p);
        Some(x)
    }
}

/// `value` if `finite`, else the error that the `what` overflowed at a state whose finite
/// coordinates are too large (about 1e150 m and beyond: the energy squares lengths).
fn finite_at_state<T>(value: T, finite: bool, what: &str) -> Result<T, SolverError> {
    if finite {
        Ok(value)
    } else {
        Err(SolverError::InvalidInput(format!(
            "the {what} is not finite at this state: its coordinates are too large"
        )))
    }
}

fn no_registered_solve() -> SolverError {
    SolverError::InvalidInput(
        "no registered solve before: call solve() with an observation first".into(),
    )
}
