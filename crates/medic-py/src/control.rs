//! Bindings of `medic_core::control`: the PD visual-servoing law (`Controller`) and one step's
//! output (`ControlStep`).
use medic_core::control::{ControlParams, ControlStep, Controller};
use numpy::PyArray1;
use pyo3::prelude::*;

use crate::arrays::{self, Arg};
use crate::error::to_py;

/// Damped-least-squares PD servoing on J = J_O J_d (paper Eq. 3–4, DESIGN.md §4 "Control"):
/// Δp = kp·G𝓔 + kd·G(𝓔 − 𝓔_prev), G = (JᵀWJ + damping·λ_max·I)⁻¹JᵀW, ‖Δp‖ ≤ max_step (m).
/// `weights` = (wedge, shear, stretch) group weights; converged when the RMS weighted error is
/// ≤ `tolerance`, stalled after `stall_steps` steps without a `stall_ratio` relative decrease.
#[pyclass(name = "Controller", module = "medic")]
pub struct PyController {
    inner: Controller,
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (*, kp = ControlParams::default().kp, kd = ControlParams::default().kd, weights = ControlParams::default().weights, damping = ControlParams::default().damping, max_step = ControlParams::default().max_step, tolerance = ControlParams::default().tolerance, stall_steps = ControlParams::default().stall_steps, stall_ratio = ControlParams::default().stall_ratio))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        kp: f64,
        kd: f64,
        weights: [f64; 3],
        damping: f64,
        max_step: f64,
        tolerance: f64,
        stall_steps: usize,
        stall_ratio: f64,
    ) -> PyResult<Self> {
        let params = ControlParams {
            kp,
            kd,
            weights,
            damping,
            max_step,
            tolerance,
            stall_steps,
            stall_ratio,
        };
        Ok(Self {
            inner: Controller::new(params).map_err(to_py)?,
        })
    }

    /// One step: `error` (4P,) = o* − O, `jacobian` (4P, 3) = J_O J_d (per metre), `valid`
    /// (4P,) bool. Raises ParameterError for mismatched shapes, no weighted row, or a
    /// non-finite value on a valid row.
    fn step(
        &mut self,
        error: &Bound<'_, PyAny>,
        jacobian: &Bound<'_, PyAny>,
        valid: &Bound<'_, PyAny>,
    ) -> PyResult<PyControlStep> {
        let (error, error_shape) = arrays::raw_reals(error, "error", Arg::Parameter)?;
        let (jacobian, shape) = arrays::raw_reals(jacobian, "jacobian", Arg::Parameter)?;
        if error_shape.len() != 1 || shape != [error.len(), 3] {
            return Err(Arg::Parameter.err(format!(
                "error must be (4P,) and jacobian (4P, 3), got {error_shape:?} and {shape:?}"
            )));
        }
        let valid = arrays::face_mask(valid, "valid", Arg::Parameter)?;
        let inner = self.inner.step(&error, &jacobian, &valid).map_err(to_py)?;
        Ok(PyControlStep { inner })
    }

    /// Forgets the last error and the progress (a new request).
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Steps taken since creation or the last reset.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }

    /// The parameters as a dict.
    #[getter]
    fn params(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let p = self.inner.params();
        let d = pyo3::types::PyDict::new(py);
        d.set_item("kp", p.kp)?;
        d.set_item("kd", p.kd)?;
        d.set_item("weights", p.weights.to_vec())?;
        d.set_item("damping", p.damping)?;
        d.set_item("max_step", p.max_step)?;
        d.set_item("tolerance", p.tolerance)?;
        d.set_item("stall_steps", p.stall_steps)?;
        d.set_item("stall_ratio", p.stall_ratio)?;
        Ok(d.into_any().unbind())
    }
}

/// What one control step decided.
#[pyclass(name = "ControlStep", module = "medic", frozen)]
pub struct PyControlStep {
    inner: ControlStep,
}

#[pymethods]
impl PyControlStep {
    /// Δp (3,) m, world frame, after the clamp.
    #[getter]
    fn dp<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.dp.as_slice())
    }

    /// ‖Δp‖ before the clamp (m).
    #[getter]
    fn unclamped_norm(&self) -> f64 {
        self.inner.unclamped_norm
    }

    /// Whether the clamp shortened Δp.
    #[getter]
    fn clamped(&self) -> bool {
        self.inner.clamped
    }

    /// RMS weighted error over the weighted rows (dimensionless).
    #[getter]
    fn error_rms(&self) -> f64 {
        self.inner.error_rms
    }

    /// Rows that carried weight.
    #[getter]
    fn active_rows(&self) -> usize {
        self.inner.active_rows
    }

    /// "running", "converged" or "stalled".
    #[getter]
    fn status(&self) -> &'static str {
        self.inner.status.name()
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyController>()?;
    m.add_class::<PyControlStep>()?;
    Ok(())
}
