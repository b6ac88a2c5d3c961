//! Bindings of `medic_core::exposure`: `Dissection`, `ExposureObjective` and `Observation`
//! (DESIGN.md §4; paper §IV-A, Eq. 2, 5–10). Angles are degrees on this side (`*_deg`), radians in
//! the core; lengths are metres.
use medic_core::exposure::{
    Dissection, ExposureObjective, ExposureParams, Observation, SparseJacobian,
    DEFAULT_MAX_SNAP_DISTANCE,
};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;

use crate::arrays::{self, Arg};
use crate::error::detached;
use crate::mesh::PyTetMesh;

/// A dissection target D = (q1, q2) on the tissue surface, stored as material points.
#[pyclass(name = "Dissection", module = "medic", frozen)]
pub struct PyDissection {
    inner: Dissection,
    mesh: Py<PyTetMesh>,
}

#[pymethods]
impl PyDissection {
    /// Snaps q1, q2 (3,) m to the closest surface points of `mesh` at state `x` (N, 3) m; each
    /// may be at most `max_distance` m from the surface.
    #[new]
    #[pyo3(signature = (mesh, x, q1, q2, *, max_distance = DEFAULT_MAX_SNAP_DISTANCE))]
    fn new(
        py: Python<'_>,
        mesh: Py<PyTetMesh>,
        x: &Bound<'_, PyAny>,
        q1: &Bound<'_, PyAny>,
        q2: &Bound<'_, PyAny>,
        max_distance: f64,
    ) -> PyResult<Self> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let q1 = arrays::point(q1, "q1", Arg::Parameter)?;
        let q2 = arrays::point(q2, "q2", Arg::Parameter)?;
        let core_mesh = mesh.get().inner.clone();
        let inner = detached(py, || {
            Dissection::with_max_distance(core_mesh, &x, q1, q2, max_distance)
        })?;
        Ok(Self { inner, mesh })
    }

    /// q1, q2 (2, 3) m at state `x` (N, 3).
    fn points<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let target = &self.inner;
        let ends = detached(py, || target.points(&x))?;
        arrays::points_to_py(py, &ends)
    }

    /// The mesh.
    #[getter]
    fn mesh(&self, py: Python<'_>) -> Py<PyTetMesh> {
        self.mesh.clone_ref(py)
    }

    /// Surface faces (2,) int64 (indices into `mesh.surface_faces`) holding q1, q2.
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        arrays::indices_to_py(py, &self.inner.ends().map(|p| p.face))
    }

    /// Barycentric weights (2, 3) of q1, q2 in their faces.
    #[getter]
    fn barycentric<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f64> = self
            .inner
            .ends()
            .iter()
            .flat_map(|p| p.barycentric)
            .collect();
        Ok(PyArray1::from_vec(py, flat).reshape([2, 3])?.into_any())
    }

    /// Distances (2,) m from the requested points to where they were snapped.
    #[getter]
    fn snap_distances<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.snap_distances())
    }

    /// The accepted snapping distance (m).
    #[getter]
    fn max_distance(&self) -> f64 {
        self.inner.max_distance()
    }

    fn __repr__(&self) -> String {
        let [f1, f2] = self.inner.ends().map(|p| p.face);
        format!("Dissection(faces=({f1}, {f2}))")
    }
}

/// O(x) of one state: values [wedge, shear, stretch-v, stretch-w] and their validity.
#[pyclass(name = "Observation", module = "medic", frozen)]
pub struct PyObservation {
    inner: Observation,
}

#[pymethods]
impl PyObservation {
    /// The 4P values (P = |L||R|): [cos wedge (P), cos shear (P), |v-c|/|v0-c0| (P),
    /// |w-c|/|w0-c0| (P)], pair i = k_index * |R| + r_index; 0 where not valid, never NaN.
    #[getter]
    fn values<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.values)
    }

    /// Validity (4P,) bool of each value (shear rows are masked where |v^ x w^| is tiny).
    #[getter]
    fn valid<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.inner.valid)
    }

    /// Feature points v (P, 3) m; NaN where the ring missed at the request.
    #[getter]
    fn v<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::points_to_py(py, &self.inner.v)
    }

    /// Feature points w (P, 3) m; NaN where the ring missed at the request.
    #[getter]
    fn w<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::points_to_py(py, &self.inner.w)
    }

    /// Wedge angle (P,) in degrees; NaN exactly where the pair is invalid.
    #[getter]
    fn wedge_deg<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let degrees: Vec<f64> = self
            .inner
            .wedge_angle
            .iter()
            .map(|a| a.to_degrees())
            .collect();
        PyArray1::from_vec(py, degrees)
    }

    /// Per pair: None when its four values are valid, else the reason.
    #[getter]
    fn reasons(&self) -> Vec<Option<String>> {
        self.inner.reasons.clone()
    }

    /// Number of pairs P.
    #[getter]
    fn n_pairs(&self) -> usize {
        self.inner.v.len()
    }

    fn __repr__(&self) -> String {
        let valid = self.inner.valid.iter().filter(|&&v| v).count();
        format!(
            "Observation(n_pairs={}, valid_values={valid}/{})",
            self.inner.v.len(),
            self.inner.valid.len()
        )
    }
}

/// The exposure objective of one request: feature pairs fixed at x0, targets o*, O(x), the
/// error o* - O and J_O = dO/dx.
#[pyclass(name = "ExposureObjective", module = "medic", frozen)]
pub struct PyExposureObjective {
    pub(crate) inner: ExposureObjective,
    dissection: Py<PyDissection>,
}

fn to_dense<'py>(py: Python<'py>, j: &SparseJacobian) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, j.to_dense())
        .reshape([j.n_rows(), j.n_cols()])?
        .into_any())
}

fn per_pair<'py, T: numpy::Element + Copy>(
    py: Python<'py>,
    objective: &ExposureObjective,
    value: impl Fn(&medic_core::exposure::PairFeatures) -> T,
    missing: T,
) -> Bound<'py, PyArray1<T>> {
    let values: Vec<T> = objective
        .pairs()
        .iter()
        .map(|p| p.features.as_ref().map_or(missing, &value))
        .collect();
    PyArray1::from_vec(py, values)
}

#[pymethods]
impl PyExposureObjective {
    /// initObservation at the request's state `x0` (N, 3) m: one ring of radius r around D(k)
    /// with normal d for every k in `ks` and r in `radii` (m).
    #[new]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (dissection, x0, *, radii = ExposureParams::default().radii, ks = ExposureParams::default().ks, wedge_increase_deg = 45.0, wedge_max_deg = 170.0, stretch_gamma = 1.5))]
    fn new(
        py: Python<'_>,
        dissection: Py<PyDissection>,
        x0: &Bound<'_, PyAny>,
        radii: Vec<f64>,
        ks: Vec<f64>,
        wedge_increase_deg: f64,
        wedge_max_deg: f64,
        stretch_gamma: f64,
    ) -> PyResult<Self> {
        let x0 = arrays::points(x0, "x0", Arg::Parameter)?;
        let params = ExposureParams {
            radii,
            ks,
            wedge_increase: wedge_increase_deg.to_radians(),
            wedge_max: wedge_max_deg.to_radians(),
            stretch_gamma,
        };
        let target = dissection.get().inner.clone();
        let inner = detached(py, || ExposureObjective::new(target, &x0, params))?;
        Ok(Self { inner, dissection })
    }

    /// O(x) at state `x` (N, 3) m.
    fn observe(&self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<PyObservation> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let objective = &self.inner;
        let inner = detached(py, || objective.observe(&x))?;
        Ok(PyObservation { inner })
    }

    /// The error o* - O(x) (4P,), 0 where a value is not valid.
    fn error<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let objective = &self.inner;
        let error = detached(py, || objective.error(&x))?;
        Ok(PyArray1::from_vec(py, error))
    }

    /// J_O = dO/dx (4P, 3N) dense, 1/m; column 3 * vertex + axis; rows not valid are 0.
    fn jacobian<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let objective = &self.inner;
        let j = detached(py, || objective.jacobian(&x))?;
        to_dense(py, &j)
    }

    /// J_O in CSR form: (data float64, indices int64, indptr int64, shape), as
    /// `scipy.sparse.csr_array((data, indices, indptr), shape=shape)` takes it.
    #[allow(clippy::type_complexity)]
    fn jacobian_csr<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        (usize, usize),
    )> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let objective = &self.inner;
        let j = detached(py, || objective.jacobian(&x))?;
        Ok((
            PyArray1::from_slice(py, j.data()),
            arrays::indices_to_py(py, j.indices()),
            arrays::indices_to_py(py, j.indptr()),
            (j.n_rows(), j.n_cols()),
        ))
    }

    /// (2, 3N) rows d avg(wedge)/dx and d avg(shear)/dx over the values valid at `x` (zero
    /// rows where none is), for APS (paper Eq. 11, before the product with J_d).
    fn average_jacobian<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let x = arrays::points(x, "x", Arg::Parameter)?;
        let cols = 3 * x.len();
        let objective = &self.inner;
        let average = detached(py, || objective.average_jacobian(&x))?;
        let mut dense = vec![0.0; 2 * cols];
        for (r, row) in [&average.wedge, &average.shear].into_iter().enumerate() {
            for (&c, &v) in row.indices.iter().zip(&row.values) {
                dense[r * cols + c] = v;
            }
        }
        Ok(PyArray1::from_vec(py, dense).reshape([2, cols])?.into_any())
    }

    /// The target.
    #[getter]
    fn dissection(&self, py: Python<'_>) -> Py<PyDissection> {
        self.dissection.clone_ref(py)
    }

    /// Ring radii R (m).
    #[getter]
    fn radii(&self) -> Vec<f64> {
        self.inner.params().radii.clone()
    }

    /// Segment coordinates L.
    #[getter]
    fn ks(&self) -> Vec<f64> {
        self.inner.params().ks.clone()
    }

    /// Wedge increase (deg) of the wedge targets.
    #[getter]
    fn wedge_increase_deg(&self) -> f64 {
        self.inner.params().wedge_increase.to_degrees()
    }

    /// Widest wedge (deg) asked for.
    #[getter]
    fn wedge_max_deg(&self) -> f64 {
        self.inner.params().wedge_max.to_degrees()
    }

    /// Stretch target gamma.
    #[getter]
    fn stretch_gamma(&self) -> f64 {
        self.inner.params().stretch_gamma
    }

    /// Number of pairs P = |L||R|.
    #[getter]
    fn n_pairs(&self) -> usize {
        self.inner.n_pairs()
    }

    /// o* (4P,): wedge cos(min(theta0 + increase, max)) (NaN where the ring missed), shear 1,
    /// stretch gamma.
    #[getter]
    fn target<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.target())
    }

    /// Whether each pair's ring found its feature points at the request (P,) bool.
    #[getter]
    fn valid<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        per_pair(py, &self.inner, |_| true, false)
    }

    /// Per pair: None, or why its ring found no feature points.
    #[getter]
    fn reasons(&self) -> Vec<Option<String>> {
        self.inner
            .pairs()
            .iter()
            .map(|p| p.features.as_ref().err().map(|miss| miss.to_string()))
            .collect()
    }

    /// Whether each pair's wedge is reflex (a convex ridge) (P,) bool; False where invalid.
    #[getter]
    fn reflex<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        per_pair(py, &self.inner, |f| f.reflex, false)
    }

    /// Initial wedge angles theta0 (P,) deg; NaN where invalid.
    #[getter]
    fn initial_wedge_deg<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        per_pair(py, &self.inner, |f| f.initial_angle.to_degrees(), f64::NAN)
    }

    /// Initial lengths |v0 - c0|, |w0 - c0| (P, 2) m; NaN where invalid.
    #[getter]
    fn initial_lengths<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f64> = self
            .inner
            .pairs()
            .iter()
            .flat_map(|p| {
                p.features
                    .as_ref()
                    .map_or([f64::NAN; 2], |f| f.initial_lengths)
            })
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([self.inner.n_pairs(), 2])?
            .into_any())
    }

    /// Surface faces (P, 2) int64 of the material points v, w; -1 where invalid.
    #[getter]
    fn feature_faces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<i64> = self
            .inner
            .pairs()
            .iter()
            .flat_map(|p| {
                p.features
                    .as_ref()
                    .map_or([-1, -1], |f| [f.v.face as i64, f.w.face as i64])
            })
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([self.inner.n_pairs(), 2])?
            .into_any())
    }

    /// Barycentric weights (P, 2, 3) of v, w in their faces; NaN where invalid.
    #[getter]
    fn feature_barycentric<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f64> = self
            .inner
            .pairs()
            .iter()
            .flat_map(|p| {
                p.features.as_ref().map_or([f64::NAN; 6], |f| {
                    let [a, b, c] = f.v.barycentric;
                    let [d, e, g] = f.w.barycentric;
                    [a, b, c, d, e, g]
                })
            })
            .collect();
        Ok(PyArray1::from_vec(py, flat)
            .reshape([self.inner.n_pairs(), 2, 3])?
            .into_any())
    }

    fn __repr__(&self) -> String {
        let valid = self
            .inner
            .pairs()
            .iter()
            .filter(|p| p.features.is_ok())
            .count();
        format!(
            "ExposureObjective(n_pairs={}, valid_pairs={valid})",
            self.inner.n_pairs()
        )
    }
}

/// Adds the classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDissection>()?;
    m.add_class::<PyObservation>()?;
    m.add_class::<PyExposureObjective>()?;
    Ok(())
}
