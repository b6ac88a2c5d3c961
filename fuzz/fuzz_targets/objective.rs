//! The exposure objective's builders on a small groove phantom: an arbitrary target (q1, q2),
//! ring radii, segment fractions, targets and a perturbed state give an objective or an
//! `ExposureError`, and an objective's observation is finite where valid, with J_O rows only
//! for valid values, never a panic.
#![no_main]
use std::sync::Arc;

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use medic_core::exposure::{Dissection, ExposureObjective, ExposureParams};
use medic_core::mesh::groove_phantom;
use nalgebra::Vector3;

#[derive(Debug, Arbitrary)]
struct Input {
    q1: [f64; 3],
    q2: [f64; 3],
    radii: Vec<f64>,
    ks: Vec<f64>,
    wedge_increase: f64,
    wedge_max: f64,
    gamma: f64,
    /// Displacements (m) added to the first vertices.
    push: Vec<[f64; 3]>,
}

fuzz_target!(|input: Input| {
    let phantom = groove_phantom(45.0, [0.02, 0.015, 0.01], 0.005, 0.005).expect("phantom");
    let mesh = Arc::new(phantom.mesh);
    let mut x = mesh.vertices().to_vec();
    for (xi, d) in x.iter_mut().zip(&input.push) {
        *xi += Vector3::from(*d);
    }
    let Ok(dissection) = Dissection::new(
        mesh.clone(),
        &x,
        Vector3::from(input.q1),
        Vector3::from(input.q2),
    ) else {
        return;
    };
    let params = ExposureParams {
        radii: input.radii,
        ks: input.ks,
        wedge_increase: input.wedge_increase,
        wedge_max: input.wedge_max,
        stretch_gamma: input.gamma,
    };
    let Ok(objective) = ExposureObjective::new(dissection, &x, params) else {
        return;
    };
    if let Ok(observation) = objective.observe(&x) {
        for (value, valid) in observation.values.iter().zip(&observation.valid) {
            assert!(value.is_finite(), "a value is not finite (valid: {valid})");
        }
        // J_O agrees with the mask: no row for an invalid value, finite entries.
        let jacobian = objective.jacobian(&x).expect("the state observe() took");
        for (i, valid) in observation.valid.iter().enumerate() {
            let (columns, values) = jacobian.row(i);
            assert!(*valid || columns.is_empty(), "row {i} of J_O for an invalid value");
            assert!(values.iter().all(|v| v.is_finite()), "row {i} of J_O is not finite");
        }
    }
});
