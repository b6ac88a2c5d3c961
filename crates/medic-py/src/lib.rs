//! `medic._core`: thin PyO3 wrappers over medic-core, one file per core module. Every call that
//! takes more than microseconds releases the GIL; every core error becomes an exception of the
//! `medic.MedicError` tree (exceptions.rs), mapped in one place (error.rs).
use pyo3::prelude::*;

mod aps;
mod arrays;
mod control;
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
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
