//! The servoing law on arbitrary parameters and inputs: a step or a `ControlError`, never a
//! panic; an accepted step is finite and within max_step.
#![no_main]
use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use medic_core::control::{stable_norm, ControlParams, Controller};

#[derive(Debug, Arbitrary)]
struct Input {
    kp: f64,
    kd: f64,
    weights: [f64; 3],
    damping: f64,
    max_step: f64,
    steps: Vec<(Vec<f64>, Vec<f64>, Vec<bool>)>,
}

fuzz_target!(|input: Input| {
    let params = ControlParams {
        kp: input.kp,
        kd: input.kd,
        weights: input.weights,
        damping: input.damping,
        max_step: input.max_step,
        ..ControlParams::default()
    };
    let Ok(mut controller) = Controller::new(params) else {
        return;
    };
    for (error, jacobian, valid) in &input.steps {
        if let Ok(step) = controller.step(error, jacobian, valid) {
            assert!(
                step.dp.iter().all(|v| v.is_finite()),
                "non-finite step {:?}",
                step.dp
            );
            let norm = stable_norm(&step.dp);
            assert!(
                norm <= params.max_step * (1.0 + 1e-9),
                "step {norm:e} beyond max_step"
            );
        }
    }
});
