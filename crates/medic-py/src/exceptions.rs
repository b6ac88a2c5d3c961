//! The exception tree (DESIGN.md §6): `MedicError` and its subclasses, created once per
//! interpreter. Bad-input errors are also `ValueError`s so generic handlers still catch them.
use pyo3::exceptions::{PyException, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

/// One class of the tree.
pub struct ExceptionClass {
    name: &'static str,
    doc: &'static str,
    cell: PyOnceLock<Py<PyType>>,
}

impl ExceptionClass {
    const fn new(name: &'static str, doc: &'static str) -> Self {
        Self {
            name,
            doc,
            cell: PyOnceLock::new(),
        }
    }

    /// The class object (the module must have been initialised).
    pub fn get<'py>(&self, py: Python<'py>) -> Bound<'py, PyType> {
        self.cell
            .get(py)
            .expect("medic._core exceptions are registered at import")
            .bind(py)
            .clone()
    }

    /// An instance of this exception with `message`.
    pub fn err(&self, message: impl Into<String>) -> PyErr {
        let message = message.into();
        Python::attach(|py| PyErr::from_type(self.get(py), message))
    }

    fn create<'py>(&self, m: &Bound<'py, PyModule>, bases: &[Bound<'py, PyType>]) -> PyResult<()> {
        let py = m.py();
        let namespace = PyDict::new(py);
        namespace.set_item("__module__", "medic")?;
        namespace.set_item("__doc__", self.doc)?;
        let class = py
            .get_type::<PyType>()
            .call1((self.name, PyTuple::new(py, bases)?, namespace))?
            .cast_into::<PyType>()?;
        m.add(self.name, &class)?;
        let _ = self.cell.set(py, class.unbind());
        Ok(())
    }
}

/// Root of every error raised by medic.
pub static MEDIC_ERROR: ExceptionClass =
    ExceptionClass::new("MedicError", "Base class of every error raised by medic.");
/// Invalid mesh input or generator arguments.
pub static MESH_ERROR: ExceptionClass = ExceptionClass::new(
    "MeshError",
    "Invalid mesh: bad arrays, out-of-range indices, degenerate/duplicate tets, ... (also a ValueError).",
);
/// Invalid parameter or argument outside the mesh (material, solver settings, states).
pub static PARAMETER_ERROR: ExceptionClass = ExceptionClass::new(
    "ParameterError",
    "Invalid parameter or argument: out-of-range settings, malformed states or positions (also a ValueError).",
);
/// A solve that failed (not converged in strict mode).
pub static SOLVER_ERROR: ExceptionClass = ExceptionClass::new(
    "SolverError",
    "A solver failed: no convergence in strict mode, a factorization that is not positive definite.",
);
/// Invalid geometric input (targets, cameras, poses).
pub static GEOMETRY_ERROR: ExceptionClass = ExceptionClass::new(
    "GeometryError",
    "Invalid geometric input: coincident or off-surface targets, bad poses or cameras (also a ValueError).",
);
/// Stereo, segmentation or reconstruction failed on the data given.
pub static PERCEPTION_ERROR: ExceptionClass = ExceptionClass::new(
    "PerceptionError",
    "Perception failed: no valid disparity, no tissue in the mask, a point cloud too sparse to mesh.",
);
/// The robot (or its client) failed or is unavailable.
pub static ROBOT_ERROR: ExceptionClass = ExceptionClass::new(
    "RobotError",
    "The arm or its client failed: not installed, stale data, a command that was not executed.",
);
/// A command was refused by the safety limits.
pub static SAFETY_VIOLATION: ExceptionClass = ExceptionClass::new(
    "SafetyViolation",
    "A command was refused because it would break a safety limit (step, workspace, watchdog).",
);
/// A scene file is malformed.
pub static SCENE_ERROR: ExceptionClass = ExceptionClass::new(
    "SceneError",
    "A scene file is malformed or names unknown keys (also a ValueError).",
);
/// Warning: the mesh was repaired (tets reoriented).
pub static MESH_WARNING: ExceptionClass = ExceptionClass::new(
    "MeshWarning",
    "The mesh was accepted after a repair, e.g. inverted tets were reoriented.",
);

/// Creates the classes and adds them to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    MEDIC_ERROR.create(m, &[py.get_type::<PyException>()])?;
    let root = MEDIC_ERROR.get(py);
    let bad_input = [root.clone(), py.get_type::<PyValueError>()];
    for class in [&MESH_ERROR, &PARAMETER_ERROR, &GEOMETRY_ERROR, &SCENE_ERROR] {
        class.create(m, &bad_input)?;
    }
    for class in [
        &SOLVER_ERROR,
        &PERCEPTION_ERROR,
        &ROBOT_ERROR,
        &SAFETY_VIOLATION,
    ] {
        class.create(m, std::slice::from_ref(&root))?;
    }
    MESH_WARNING.create(m, &[py.get_type::<PyUserWarning>()])?;
    Ok(())
}
