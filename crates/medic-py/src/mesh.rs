//! Bindings of `medic_core::mesh`: the `TetMesh` class and the structured generators.
use std::sync::Arc;

use medic_core::mesh::{self as core, TetMesh};
use pyo3::prelude::*;

use crate::arrays::{self, Arg};
use crate::error::detached;
use crate::exceptions::MESH_WARNING;

/// A validated tetrahedral mesh (rest positions in metres, tets positively oriented).
#[pyclass(name = "TetMesh", module = "medic", frozen)]
pub struct PyTetMesh {
    pub inner: Arc<TetMesh>,
}

impl PyTetMesh {
    fn wrap(py: Python<'_>, mesh: TetMesh) -> PyResult<Self> {
        if !mesh.reoriented_tets().is_empty() {
            let ids = mesh.reoriented_tets();
            let message = format!(
                "{} inverted tets were reoriented (first: tet {})",
                ids.len(),
                ids[0]
            );
            let message = std::ffi::CString::new(message).expect("no NUL in message");
            PyErr::warn(py, MESH_WARNING.get(py).as_any(), &message, 1)?;
        }
        Ok(Self {
            inner: Arc::new(mesh),
        })
    }
}

#[pymethods]
impl PyTetMesh {
    #[new]
    fn new(py: Python<'_>, vertices: &Bound<'_, PyAny>, tets: &Bound<'_, PyAny>) -> PyResult<Self> {
        let vertices = arrays::points(vertices, "vertices", Arg::Mesh)?;
        let tets = arrays::index_rows::<4>(tets, "tets", Arg::Mesh)?;
        let mesh = detached(py, || TetMesh::new(vertices, &tets))?;
        Self::wrap(py, mesh)
    }

    /// Rest positions (N, 3) float64, metres.
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::points_to_py(py, self.inner.vertices())
    }

    /// Tets (M, 4) int64, positively oriented.
    #[getter]
    fn tets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::rows_to_py(py, self.inner.tets())
    }

    /// Unique edges (E, 2) int64, i < j, sorted.
    #[getter]
    fn edges<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::rows_to_py(py, self.inner.edges())
    }

    /// Boundary triangles (F, 3) int64, counter-clockwise seen from outside.
    #[getter]
    fn surface_faces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::rows_to_py(py, self.inner.surface_faces())
    }

    /// Sorted ids of the surface vertices, int64.
    #[getter]
    fn surface_vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        arrays::indices_to_py(py, self.inner.surface_vertices())
    }

    /// Ids of tets that were given inverted and reoriented, int64.
    #[getter]
    fn reoriented_tets<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        arrays::indices_to_py(py, self.inner.reoriented_tets())
    }

    /// Number of vertices.
    #[getter]
    fn n_vertices(&self) -> usize {
        self.inner.n_vertices()
    }

    /// Number of tets.
    #[getter]
    fn n_tets(&self) -> usize {
        self.inner.tets().len()
    }

    /// Total rest volume (m³).
    fn volume(&self) -> f64 {
        self.inner.volume()
    }

    fn __repr__(&self) -> String {
        format!(
            "TetMesh(n_vertices={}, n_tets={}, n_surface_faces={})",
            self.inner.n_vertices(),
            self.inner.tets().len(),
            self.inner.surface_faces().len()
        )
    }
}

/// Box [0, sx] × [0, sy] × [0, sz] (m) with cells of about `cell` m.
#[pyfunction]
fn box_mesh(py: Python<'_>, size: &Bound<'_, PyAny>, cell: f64) -> PyResult<PyTetMesh> {
    let size = arrays::point(size, "size", Arg::Mesh)?;
    let mesh = detached(py, || core::box_mesh([size.x, size.y, size.z], cell))?;
    PyTetMesh::wrap(py, mesh)
}

/// Tet mesh of the heightfield z (H, W) over columns xs (W,) and rows ys (H,).
#[pyfunction]
fn heightfield(
    py: Python<'_>,
    xs: &Bound<'_, PyAny>,
    ys: &Bound<'_, PyAny>,
    z: &Bound<'_, PyAny>,
    layers: usize,
) -> PyResult<PyTetMesh> {
    let (xs, _) = arrays::reals(xs, "xs", Arg::Mesh)?;
    let (ys, _) = arrays::reals(ys, "ys", Arg::Mesh)?;
    let (z, shape) = arrays::reals(z, "z", Arg::Mesh)?;
    if shape != [ys.len(), xs.len()] {
        return Err(crate::exceptions::MESH_ERROR.err(format!(
            "z must have shape (len(ys), len(xs)) = ({}, {}), got {shape:?}",
            ys.len(),
            xs.len()
        )));
    }
    let field = core::Heightfield {
        xs: &xs,
        ys: &ys,
        z: &z,
        layers,
    };
    let mesh = detached(py, || core::heightfield(&field))?;
    PyTetMesh::wrap(py, mesh)
}

/// The V-groove phantom: (mesh, fixed ids, crease end points (2, 3)).
#[pyfunction]
fn groove_phantom<'py>(
    py: Python<'py>,
    angle_deg: f64,
    size: &Bound<'py, PyAny>,
    depth: f64,
    cell: f64,
) -> PyResult<(PyTetMesh, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let size = arrays::point(size, "size", Arg::Mesh)?;
    let phantom = detached(py, || {
        core::groove_phantom(angle_deg, [size.x, size.y, size.z], depth, cell)
    })?;
    let fixed = arrays::indices_to_py(py, &phantom.fixed);
    let crease = arrays::points_to_py(py, &phantom.crease)?;
    Ok((PyTetMesh::wrap(py, phantom.mesh)?, fixed, crease))
}

/// Adds the class and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTetMesh>()?;
    m.add_function(wrap_pyfunction!(box_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(heightfield, m)?)?;
    m.add_function(wrap_pyfunction!(groove_phantom, m)?)?;
    Ok(())
}
