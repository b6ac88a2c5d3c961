//! `medic._core`: thin PyO3 wrappers over medic-core, one file per core module. Every call that
//! takes more than microseconds releases the GIL; every core error becomes an exception of the
//! `medic.MedicError` tree (exceptions.rs), mapped in one place (error.rs).
use pyo3::prelude::*;

mod aps;
mod arrays;
mod control;
mod diff;
mod dynamics;
mod error;
mod exceptions;
mod exposure;
mod mesh;
mod raycast;
mod registration;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    exceptions::register(m)?;
    mesh::register(m)?;
    dynamics::register(m)?;
    raycast::register(m)?;
    exposure::register(m)?;
    aps::register(m)?;
    registration::register(m)?;
    control::register(m)?;
    diff::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("DEBUG_ASSERTIONS", medic_core::DEBUG_ASSERTIONS)?;
    m.add_function(wrap_pyfunction!(thread_count, m)?)?;
    Ok(())
}

/// The number of threads medic's parallel loops run on: all cores, or `RAYON_NUM_THREADS` when
/// it is set before medic first runs in parallel.
#[pyfunction]
fn thread_count() -> usize {
    medic_core::thread_count()
}
