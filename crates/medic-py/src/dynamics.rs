//! Bindings of `medic_core::dynamics` and `medic_core::diff`: `Material`, `SolverParams`,
//! `SolveReport`, `Simulator` (with its Jacobians), `JacobianReport`, `AttachmentJacobian`.
use medic_core::diff::{AttachmentJacobian, Curvature, LinearSolveReport};
use medic_core::dynamics::{Material, Method, Simulator, SolveReport, SolverParams};
use nalgebra::Matrix3;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;

use crate::arrays::{self, Arg};
use crate::error::{detached, to_py};
use crate::exceptions::PARAMETER_ERROR;
use crate::mesh::PyTetMesh;
use crate::registration::{PyPointCloudObservation, PyRegistrationReport};

/// Moduli (Pa) of the distance, shape-matching and volume terms (DESIGN.md §3); a volume
/// modulus of 0 (the default) leaves the volume terms out, the paper's model.
#[pyclass(name = "Material", module = "medic", frozen)]
#[derive(Clone)]
pub struct PyMaterial {
    inner: Material,
}

#[pymethods]
impl PyMaterial {
    #[new]
    #[pyo3(signature = (
        distance_modulus = Material::default().distance_modulus,
        shape_modulus = Material::default().shape_modulus,
        *,
        volume_modulus = Material::default().volume_modulus
    ))]
    fn new(distance_modulus: f64, shape_modulus: f64, volume_modulus: f64) -> PyResult<Self> {
        let inner = Material {
            distance_modulus,
            shape_modulus,
            volume_modulus,
        };
        inner.validate().map_err(to_py)?;
        Ok(Self { inner })
    }

    /// E_d (Pa).
    #[getter]
    fn distance_modulus(&self) -> f64 {
        self.inner.distance_modulus
    }

    /// E_s (Pa).
    #[getter]
    fn shape_modulus(&self) -> f64 {
        self.inner.shape_modulus
    }

    /// E_v (Pa).
    #[getter]
    fn volume_modulus(&self) -> f64 {
        self.inner.volume_modulus
    }

    fn __repr__(&self) -> String {
        format!(
            "Material(distance_modulus={}, shape_modulus={}, volume_modulus={})",
            self.inner.distance_modulus, self.inner.shape_modulus, self.inner.volume_modulus
        )
    }
}

/// Solver settings: method, iteration cap, residual tolerance, strict mode.
#[pyclass(name = "SolverParams", module = "medic", frozen)]
#[derive(Clone)]
pub struct PySolverParams {
    inner: SolverParams,
}

#[pymethods]
impl PySolverParams {
    #[new]
    #[pyo3(signature = (*, method = SolverParams::default().method.name(), max_iterations = None, tolerance = SolverParams::default().tolerance, strict = false, relaxation = SolverParams::default().relaxation))]
    fn new(
        method: &str,
        max_iterations: Option<usize>,
        tolerance: f64,
        strict: bool,
        relaxation: f64,
    ) -> PyResult<Self> {
        let method = Method::from_name(method).map_err(to_py)?;
        let inner = SolverParams {
            method,
            max_iterations: max_iterations.unwrap_or_else(|| method.default_max_iterations()),
            tolerance,
            strict,
            relaxation,
        };
        inner.validate().map_err(to_py)?;
        Ok(Self { inner })
    }

    /// Algorithm name.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method.name()
    }

    /// Iteration cap.
    #[getter]
    fn max_iterations(&self) -> usize {
        self.inner.max_iterations
    }

    /// Dimensionless residual tolerance.
    #[getter]
    fn tolerance(&self) -> f64 {
        self.inner.tolerance
    }

    /// Raise `SolverError` at the cap instead of returning the last iterate.
    #[getter]
    fn strict(&self) -> bool {
        self.inner.strict
    }

    /// Over-relaxation factor of the XPBD sweeps, in (0, 2).
    #[getter]
    fn relaxation(&self) -> f64 {
        self.inner.relaxation
    }

    fn __repr__(&self) -> String {
        let p = &self.inner;
        format!(
            "SolverParams(method={:?}, max_iterations={}, tolerance={:e}, strict={}, relaxation={})",
            p.method.name(),
            p.max_iterations,
            p.tolerance,
            if p.strict { "True" } else { "False" },
            p.relaxation
        )
    }
}

/// What the last solve did.
#[pyclass(name = "SolveReport", module = "medic", frozen)]
pub struct PySolveReport {
    inner: SolveReport,
}

#[pymethods]
impl PySolveReport {
    /// Algorithm name.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method.name()
    }

    /// Iterations run.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }

    /// Whether the residual reached the tolerance.
    #[getter]
    fn converged(&self) -> bool {
        self.inner.converged
    }

    /// Final dimensionless residual.
    #[getter]
    fn residual(&self) -> f64 {
        self.inner.residual
    }

    /// Residual before the first iteration and after each one (float64, iterations + 1).
    #[getter]
    fn residual_history<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.residual_history)
    }

    /// Seconds since the solve started at each entry of `residual_history`.
    #[getter]
    fn time_history<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.time_history)
    }

    /// CG iterations of Newton's linear solves (0 for XPBD).
    #[getter]
    fn linear_iterations(&self) -> usize {
        self.inner.linear_iterations
    }

    /// Fresh numeric factorizations made during the solve (0 for XPBD).
    #[getter]
    fn factorizations(&self) -> usize {
        self.inner.factorizations
    }

    /// Of the iterations, Newton's local steps on the few vertices that still held the
    /// residual (0 for XPBD).
    #[getter]
    fn local_steps(&self) -> usize {
        self.inner.local_steps
    }

    fn __repr__(&self) -> String {
        let r = &self.inner;
        format!(
            "SolveReport(method={:?}, iterations={}, converged={}, residual={:e}, \
             linear_iterations={}, factorizations={}, local_steps={})",
            r.method.name(),
            r.iterations,
            if r.converged { "True" } else { "False" },
            r.residual,
            r.linear_iterations,
            r.factorizations,
            r.local_steps
        )
    }
}

/// (data, indices, indptr, n) of a lower-triangle compressed-column matrix.
type HessianArrays<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<i64>>,
    usize,
);

/// "exact" or "projected".
fn parse_curvature(name: &str) -> PyResult<Curvature> {
    match name {
        "exact" => Ok(Curvature::Exact),
        "projected" => Ok(Curvature::Projected),
        other => Err(PARAMETER_ERROR.err(format!(
            "curvature must be \"exact\" or \"projected\", got {other:?}"
        ))),
    }
}

/// What the last `Simulator.jacobian` did.
#[pyclass(name = "JacobianReport", module = "medic", frozen)]
pub struct PyJacobianReport {
    inner: LinearSolveReport,
}

#[pymethods]
impl PyJacobianReport {
    /// CG iterations over the three right-hand sides (0 when freshly factored).
    #[getter]
    fn cg_iterations(&self) -> usize {
        self.inner.cg_iterations
    }

    /// Whether a fresh factorization was made.
    #[getter]
    fn factorized(&self) -> bool {
        self.inner.factorized
    }

    /// Seconds spent in the fresh numeric factorization (0 when none).
    #[getter]
    fn factorization_seconds(&self) -> f64 {
        self.inner.factorization_seconds
    }

    /// Seconds of the linear solve (CG and any factorization).
    #[getter]
    fn seconds(&self) -> f64 {
        self.inner.seconds
    }

    fn __repr__(&self) -> String {
        format!(
            "JacobianReport(cg_iterations={}, factorized={})",
            self.inner.cg_iterations,
            if self.inner.factorized {
                "True"
            } else {
                "False"
            }
        )
    }
}

/// H0, the exact Hessian with only the attachment fixed, factored once at a state: the J_d of
/// any candidate contact without refactoring (`Simulator.attachment_jacobian`).
#[pyclass(name = "AttachmentJacobian", module = "medic", frozen)]
pub struct PyAttachmentJacobian {
    inner: AttachmentJacobian,
    x: Vec<nalgebra::Vector3<f64>>,
}

/// (N, 3, 3) float64 from one 3×3 block per vertex.
fn blocks_to_py<'py>(py: Python<'py>, blocks: &[Matrix3<f64>]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = blocks
        .iter()
        .flat_map(|m| (0..3).flat_map(move |r| (0..3).map(move |c| m[(r, c)])))
        .collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([blocks.len(), 3, 3])?
        .into_any())
}

/// Quasi-static simulator of a tissue mesh with a fixed attachment and an end-effector coupling.
#[pyclass(name = "Simulator", module = "medic")]
pub struct PySimulator {
    pub(crate) inner: Simulator,
    mesh: Py<PyTetMesh>,
}

#[pymethods]
impl PySimulator {
    #[new]
    #[pyo3(signature = (mesh, fixed, *, material = None, params = None, stiffness_scale = None))]
    fn new(
        py: Python<'_>,
        mesh: Py<PyTetMesh>,
        fixed: &Bound<'_, PyAny>,
        material: Option<PyRef<'_, PyMaterial>>,
        params: Option<PyRef<'_, PySolverParams>>,
        stiffness_scale: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let fixed = arrays::indices(fixed, "fixed", Arg::Parameter)?;
        let scale = stiffness_scale
            .map(|s| arrays::reals(s, "stiffness_scale", Arg::Parameter))
            .transpose()?;
        if let Some((_, shape)) = &scale {
            if shape.len() != 1 {
                return Err(Arg::Parameter.err(format!(
                    "stiffness_scale must be 1-D (one factor per tet), got shape {shape:?}"
                )));
            }
        }
        let core_mesh = mesh.get().inner.clone();
        let material = material.map_or_else(Material::default, |m| m.inner);
        let params = params.map_or_else(SolverParams::default, |p| p.inner);
        let inner = detached(py, || {
            let mut sim = Simulator::new(core_mesh, &fixed, material, params)?;
            if let Some((scale, _)) = &scale {
                sim.set_stiffness_scale(scale)?;
            }
            Ok::<_, medic_core::dynamics::SolverError>(sim)
        })?;
        Ok(Self { inner, mesh })
    }

    /// Per-tet stiffness factors (M,), dimensionless (all 1 unless given).
    #[getter]
    fn stiffness_scale<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.stiffness_scale())
    }

    /// The mesh.
    #[getter]
    fn mesh(&self, py: Python<'_>) -> Py<PyTetMesh> {
        self.mesh.clone_ref(py)
    }

    /// The material.
    #[getter]
    fn material(&self) -> PyMaterial {
        PyMaterial {
            inner: self.inner.material(),
        }
    }

    /// The solver settings (assignable).
    #[getter]
    fn params(&self) -> PySolverParams {
        PySolverParams {
            inner: self.inner.params(),
        }
    }

    #[setter]
    fn set_params(&mut self, params: PyRef<'_, PySolverParams>) -> PyResult<()> {
        self.inner.set_params(params.inner).map_err(to_py)
    }

    /// Couples surface face `face` (or every surface vertex within `radius` m of its centroid)
    /// to the end effector at state `x` (default: rest); p0 becomes the face centroid.
    #[pyo3(signature = (face, *, radius = None, x = None))]
    fn couple(
        &mut self,
        py: Python<'_>,
        face: usize,
        radius: Option<f64>,
        x: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let x = match x {
            Some(x) => arrays::points(x, "x", Arg::Parameter)?,
            None => self.inner.mesh().vertices().to_vec(),
        };
        let sim = &mut self.inner;
        detached(py, || sim.couple(&x, face, radius))
    }

    /// Removes the coupling.
    fn uncouple(&mut self) {
        self.inner.uncouple();
    }

    /// p0 (3,) in metres, or None when nothing is coupled.
    #[getter]
    fn p0<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner
            .boundary()
            .contact_origin()
            .map(|p| PyArray1::from_slice(py, p.as_slice()))
    }

    /// Ids of the coupled vertices.
    #[getter]
    fn coupled_vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        arrays::indices_to_py(py, self.inner.boundary().coupled())
    }

    /// Ids of the free vertices (neither fixed nor coupled).
    #[getter]
    fn free_vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        arrays::indices_to_py(py, self.inner.boundary().free())
    }

    /// x = f(x_prev, p): the equilibrium reached from `x_prev` (N, 3) with the end effector at
    /// `p` (3,), metres; with `observation`, the state registered to its point cloud
    /// (Algorithm 1 line 11; see `last_registration_report`). `hold_correspondences=True`
    /// (no observation) solves with the last registered solve's Chamfer terms, their
    /// correspondences held: the map `jacobian(..., registered=True)` differentiates.
    #[pyo3(signature = (x_prev, p, *, observation = None, hold_correspondences = false))]
    fn solve<'py>(
        &mut self,
        py: Python<'py>,
        x_prev: &Bound<'py, PyAny>,
        p: &Bound<'py, PyAny>,
        observation: Option<PyRef<'py, PyPointCloudObservation>>,
        hold_correspondences: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let x_prev = arrays::points(x_prev, "x_prev", Arg::Parameter)?;
        let p = arrays::point(p, "p", Arg::Parameter)?;
        let sim = &mut self.inner;
        let x = match (observation, hold_correspondences) {
            (None, false) => detached(py, || sim.solve(&x_prev, &p))?,
            (None, true) => detached(py, || sim.solve_held(&x_prev, &p))?,
            (Some(observation), false) => {
                let observation = &observation.inner;
                detached(py, || sim.solve_observed(&x_prev, &p, observation))?
            }
            (Some(_), true) => {
                return Err(PARAMETER_ERROR.err(
                    "hold_correspondences re-solves the last registration: pass no observation",
                ))
            }
        };
        arrays::points_to_py(py, &x)
    }

    /// Report of the last registered solve (None before the first).
    #[getter]
    fn last_registration_report(&self) -> Option<PyRegistrationReport> {
        self.inner
            .last_registration_report()
            .map(|r| PyRegistrationReport { inner: r.clone() })
    }

    /// Report of the last solve (None before the first).
    #[getter]
    fn last_report(&self) -> Option<PySolveReport> {
        self.inner
            .last_report()
            .map(|r| PySolveReport { inner: r.clone() })
    }

    /// Energy (J) of `x` with the boundary conditions for `p` imposed.
    fn energy(&self, py: Python<'_>, x: &Bound<'_, PyAny>, p: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let p = arrays::point(p, "p", Arg::Parameter)?;
        let sim = &self.inner;
        detached(py, || sim.energy(&x, &p))
    }

    /// dE/dx (N, 3) in newtons with the boundary conditions for `p` imposed (rows of fixed and
    /// coupled vertices are the reactions on them).
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        p: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let p = arrays::point(p, "p", Arg::Parameter)?;
        let sim = &self.inner;
        let g = detached(py, || sim.gradient(&x, &p))?;
        arrays::points_to_py(py, &g)
    }

    /// Dimensionless residual: max free-vertex |dE/dx| / characteristic edge force.
    fn residual(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        p: &Bound<'_, PyAny>,
    ) -> PyResult<f64> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let p = arrays::point(p, "p", Arg::Parameter)?;
        let sim = &self.inner;
        detached(py, || sim.residual(&x, &p))
    }

    /// dx/dp (N, 3, 3) at `x` with the boundary conditions for `p` imposed: `[v, k, a]` =
    /// dx_{v,k}/dp_a, by implicit differentiation with the exact Hessian; coupled rows I, fixed 0.
    /// `curvature="projected"` uses the per-element PSD-projected Hessian instead.
    /// `registered=True` differentiates the last registered solve at its result `x`: the
    /// elastic energy plus that solve's Chamfer terms, correspondences held (exact curvature
    /// only; the loop's J_d).
    #[pyo3(signature = (x, p, *, curvature = "exact", registered = false))]
    fn jacobian<'py>(
        &mut self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        p: &Bound<'py, PyAny>,
        curvature: &str,
        registered: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let curvature = parse_curvature(curvature)?;
        if registered && curvature != Curvature::Exact {
            return Err(PARAMETER_ERROR.err(
                "the registered J_d takes the exact curvature (it is positive definite at the \
                 registered minimum)",
            ));
        }
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let p = arrays::point(p, "p", Arg::Parameter)?;
        let sim = &mut self.inner;
        let jacobian = detached(py, || {
            if registered {
                sim.registered_jacobian(&x, &p)
            } else {
                sim.jacobian_with(&x, &p, curvature)
            }
        })?;
        blocks_to_py(py, &jacobian)
    }

    /// Report of the last `jacobian` call (None before the first).
    #[getter]
    fn last_jacobian_report(&self) -> Option<PyJacobianReport> {
        self.inner
            .last_jacobian_report()
            .map(|r| PyJacobianReport { inner: *r })
    }

    /// The Hessian (N/m) at `x` with the conditions for `p` imposed, over the DOFs of the
    /// non-fixed vertices (3 per vertex, in vertex order; coupled rows/columns identity), as the
    /// lower triangle in compressed columns: `(data, indices, indptr, n)`. `curvature` is
    /// "exact" or "projected" (per-element PSD projection: Newton's preconditioner where the
    /// exact one is not positive definite).
    #[pyo3(signature = (x, p, *, curvature = "exact"))]
    fn hessian<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        p: &Bound<'py, PyAny>,
        curvature: &str,
    ) -> PyResult<HessianArrays<'py>> {
        let curvature = parse_curvature(curvature)?;
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let p = arrays::point(p, "p", Arg::Parameter)?;
        let sim = &self.inner;
        let (pattern, matrix) = detached(py, || sim.hessian(&x, &p, curvature))?;
        let symbolic = pattern.symbolic();
        let as_i64 = |v: &[usize]| v.iter().map(|&i| i as i64).collect::<Vec<_>>();
        Ok((
            PyArray1::from_vec(py, matrix.values),
            PyArray1::from_vec(py, as_i64(symbolic.row_idx())),
            PyArray1::from_vec(py, as_i64(symbolic.col_ptr())),
            pattern.n_dofs(),
        ))
    }

    /// Factors H0 at state `x` (default rest) for `AttachmentJacobian.candidate`.
    #[pyo3(signature = (x = None))]
    fn attachment_jacobian(
        &self,
        py: Python<'_>,
        x: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyAttachmentJacobian> {
        let x = match x {
            Some(x) => arrays::points(x, "x", Arg::Parameter)?,
            None => self.inner.mesh().vertices().to_vec(),
        };
        let sim = &self.inner;
        let inner = detached(py, || sim.attachment_jacobian(&x))?;
        Ok(PyAttachmentJacobian { inner, x })
    }

    /// J_d (N, 3, 3) of a contact at `face` (or the surface patch within `radius` m), from the
    /// factored H0 `h0` and at its state, by the Schur identity of DESIGN.md §3.
    #[pyo3(signature = (h0, face, *, radius = None))]
    fn candidate_jacobian<'py>(
        &self,
        py: Python<'py>,
        h0: &PyAttachmentJacobian,
        face: usize,
        radius: Option<f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let sim = &self.inner;
        let jacobian = detached(py, || {
            sim.candidate_jacobian(&h0.inner, &h0.x, face, radius)
        })?;
        blocks_to_py(py, &jacobian)
    }

    /// The force (N) that strains an edge by 100 %, the residual's scale.
    #[getter]
    fn characteristic_force(&self) -> f64 {
        self.inner.energy_terms().characteristic_force()
    }
}

/// Adds the classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMaterial>()?;
    m.add_class::<PySolverParams>()?;
    m.add_class::<PySolveReport>()?;
    m.add_class::<PySimulator>()?;
    m.add_class::<PyJacobianReport>()?;
    m.add_class::<PyAttachmentJacobian>()?;
    Ok(())
}
