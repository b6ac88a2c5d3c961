//! Binding of `medic_core::aps`: `select_assistance_position` and its `Selection` (paper §IV-B,
//! Eq. 11–15). Lengths are metres, scores 1/m of end-effector motion.
use medic_core::aps::{self, ApsParams, Selection};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{self, Arg};
use crate::dynamics::PySimulator;
use crate::error::detached;
use crate::exposure::PyExposureObjective;

/// The outcome of APS: the chosen face and point, every face's score (NaN where excluded) and
/// why each excluded face is, the candidates' J_avg, and the timings.
#[pyclass(name = "Selection", module = "medic", frozen)]
pub struct PySelection {
    inner: Selection,
}

#[pymethods]
impl PySelection {
    /// The chosen surface face (index into mesh.surface_faces).
    #[getter]
    fn face(&self) -> usize {
        self.inner.face
    }

    /// p0* (3,) m: the chosen face's centroid at the state.
    #[getter]
    fn point<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.point.as_slice())
    }

    /// Its score M (1/m).
    #[getter]
    fn score(&self) -> f64 {
        self.inner.score
    }

    /// M of every surface face (F,) float64, NaN where excluded.
    #[getter]
    fn scores<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.scores)
    }

    /// Per face: None for a candidate, else "not visible", "closer than l_min to the target
    /// segment", "touches a fixed vertex" or "Jacobian failed".
    #[getter]
    fn reasons(&self) -> Vec<Option<&'static str>> {
        self.inner
            .exclusions
            .iter()
            .map(|e| e.as_ref().map(|e| e.label()))
            .collect()
    }

    /// Per face: None for a candidate, else the reason with its detail (distance, failure).
    #[getter]
    fn reason_details(&self) -> Vec<Option<String>> {
        self.inner
            .exclusions
            .iter()
            .map(|e| e.as_ref().map(ToString::to_string))
            .collect()
    }

    /// J_avg (F, 2, 3) 1/m: rows d avg(wedge)/dp and d avg(shear)/dp of every candidate, NaN
    /// where excluded.
    #[getter]
    fn jacobians<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f64> = self
            .inner
            .jacobians
            .iter()
            .flat_map(|j| match j {
                Some(j) => [
                    j[(0, 0)],
                    j[(0, 1)],
                    j[(0, 2)],
                    j[(1, 0)],
                    j[(1, 1)],
                    j[(1, 2)],
                ],
                None => [f64::NAN; 6],
            })
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([self.inner.jacobians.len(), 2, 3])?
            .into_any())
    }

    /// (F, 2) [sigma_w, sigma_s] of every candidate (1/m), NaN where excluded.
    #[getter]
    fn singular_values<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f64> = self
            .inner
            .details
            .iter()
            .flat_map(|d| d.map_or([f64::NAN; 2], |d| [d.sigma_w, d.sigma_s]))
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([self.inner.details.len(), 2])?
            .into_any())
    }

    /// Number of faces scored.
    #[getter]
    fn n_candidates(&self) -> usize {
        self.inner.n_candidates
    }

    /// Seconds of the numeric Cholesky of H0.
    #[getter]
    fn factorization_seconds(&self) -> f64 {
        self.inner.timings.factorization_seconds
    }

    /// Seconds of the selected inversion of H0.
    #[getter]
    fn inversion_seconds(&self) -> f64 {
        self.inner.timings.inversion_seconds
    }

    /// Seconds of the whole selection.
    #[getter]
    fn total_seconds(&self) -> f64 {
        self.inner.timings.total_seconds
    }

    /// Seconds per stage: assembly, symbolic, factorization, inversion, solve, candidates, total.
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.inner.timings;
        let dict = PyDict::new(py);
        for (key, value) in [
            ("assembly", t.assembly_seconds),
            ("symbolic", t.symbolic_seconds),
            ("factorization", t.factorization_seconds),
            ("inversion", t.inversion_seconds),
            ("solve", t.solve_seconds),
            ("candidates", t.candidates_seconds),
            ("total", t.total_seconds),
        ] {
            dict.set_item(key, value)?;
        }
        Ok(dict)
    }

    fn __repr__(&self) -> String {
        let p = self.inner.point * 1e3;
        format!(
            "Selection(face={}, point_mm=({:.2}, {:.2}, {:.2}), score={:.4}, n_candidates={})",
            self.inner.face, p.x, p.y, p.z, self.inner.score, self.inner.n_candidates
        )
    }
}

/// APS (paper Eq. 15) at state `x` (N, 3) m of `simulator`'s tissue for the request
/// `objective`, among the faces `visible` (F,) bool: every admissible face's J_avg from one
/// factorization and selected inversion of H0, its score M, and the argmax. Candidates must be
/// at least `l_min` m from the target segment; `alpha` weighs the shear term; with `clearance`
/// > 0 (m), faces whose outward normal meets the tissue closer than that cannot be approached
/// and are excluded ("approach blocked by the tissue").
#[pyfunction]
#[pyo3(signature = (simulator, x, objective, visible, *, l_min = 5e-3, alpha = 0.1, clearance = 0.0))]
#[allow(clippy::too_many_arguments)] // a Python function with keyword arguments
fn select_assistance_position(
    py: Python<'_>,
    simulator: PyRef<'_, PySimulator>,
    x: &Bound<'_, PyAny>,
    objective: &PyExposureObjective,
    visible: &Bound<'_, PyAny>,
    l_min: f64,
    alpha: f64,
    clearance: f64,
) -> PyResult<PySelection> {
    let x = arrays::points(x, "x", Arg::Parameter)?;
    let visible = arrays::face_mask(visible, "visible", Arg::Parameter)?;
    let params = ApsParams {
        l_min,
        alpha,
        clearance,
    };
    let sim = &simulator.inner;
    let objective = &objective.inner;
    let inner = detached(py, || {
        aps::select_assistance_position(sim, &x, objective, &visible, &params)
    })?;
    Ok(PySelection { inner })
}

/// Adds the class and the function.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySelection>()?;
    m.add_function(wrap_pyfunction!(select_assistance_position, m)?)?;
    Ok(())
}
