//! Bindings of `medic_core::registration`: `PointCloudObservation` (what a registered solve
//! fits) and `RegistrationReport` (what it did).
use medic_core::registration::{PointCloudObservation, RegistrationReport};
use numpy::PyArray1;
use pyo3::prelude::*;

use crate::arrays::{self, Arg};
use crate::error::to_py;

/// A point cloud (world frame, m) and the surface faces the camera sees, for
/// `Simulator.solve(x_prev, p, observation=...)`. Non-finite points are dropped (counted in
/// `dropped`). With `surfels` (the default) both directions' terms pull onto discs fitted to
/// each cloud point's 10 nearest neighbours instead of onto points, so the fit can slide along
/// the observed surface; fitting them takes about 1 ms per 1000 points on two cores, and the
/// solve more Newton steps (the loop turns them off for speed: `AssistantParams`).
#[pyclass(name = "PointCloudObservation", module = "medic", frozen)]
pub struct PyPointCloudObservation {
    pub(crate) inner: PointCloudObservation,
}

#[pymethods]
impl PyPointCloudObservation {
    #[new]
    #[pyo3(signature = (
        points, visible, *, weight = 1.0, max_distance = None, max_outer_iterations = 10,
        surfels = true
    ))]
    fn new(
        points: &Bound<'_, PyAny>,
        visible: &Bound<'_, PyAny>,
        weight: f64,
        max_distance: Option<f64>,
        max_outer_iterations: usize,
        surfels: bool,
    ) -> PyResult<Self> {
        let points = arrays::raw_points(points, "points", Arg::Parameter)?;
        let visible = arrays::face_mask(visible, "visible", Arg::Parameter)?;
        let inner = PointCloudObservation::new(
            points,
            visible,
            weight,
            max_distance,
            max_outer_iterations,
            surfels,
        )
        .map_err(to_py)?;
        Ok(Self { inner })
    }

    /// Finite cloud points used (P, 3), metres.
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::points_to_py(py, &self.inner.points)
    }

    /// Input points dropped because a coordinate was not finite.
    #[getter]
    fn dropped(&self) -> usize {
        self.inner.dropped
    }

    /// Dimensionless fit weight.
    #[getter]
    fn weight(&self) -> f64 {
        self.inner.weight
    }

    /// Whether model samples are pulled onto surfels rather than points.
    #[getter]
    fn surfels(&self) -> bool {
        self.inner.surfels
    }
}

/// What the last registered solve did.
#[pyclass(name = "RegistrationReport", module = "medic", frozen)]
pub struct PyRegistrationReport {
    pub(crate) inner: RegistrationReport,
}

#[pymethods]
impl PyRegistrationReport {
    /// Outer (correspondence) iterations run.
    #[getter]
    fn outer_iterations(&self) -> usize {
        self.inner.outer_iterations
    }

    /// Total energy (J) at the start and end of each outer iteration: [start0, end0, start1, ...].
    #[getter]
    fn total_energy<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.total_energy)
    }

    /// Model-sample → cloud pairs in the last outer iteration.
    #[getter]
    fn model_to_cloud(&self) -> usize {
        self.inner.model_to_cloud
    }

    /// Cloud → surface pairs in the last outer iteration.
    #[getter]
    fn cloud_to_model(&self) -> usize {
        self.inner.cloud_to_model
    }

    /// Input points dropped as non-finite.
    #[getter]
    fn dropped_points(&self) -> usize {
        self.inner.dropped_points
    }

    /// True when nothing could be fitted and the state is the plain model prediction.
    #[getter]
    fn fell_back(&self) -> bool {
        self.inner.fell_back
    }

    fn __repr__(&self) -> String {
        let r = &self.inner;
        format!(
            "RegistrationReport(outer_iterations={}, model_to_cloud={}, cloud_to_model={}, \
             dropped_points={}, fell_back={})",
            r.outer_iterations,
            r.model_to_cloud,
            r.cloud_to_model,
            r.dropped_points,
            if r.fell_back { "True" } else { "False" }
        )
    }
}

/// Adds the classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPointCloudObservation>()?;
    m.add_class::<PyRegistrationReport>()?;
    Ok(())
}
