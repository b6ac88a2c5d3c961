//! The forward model f(x_prev, p) on the default model phantom: one converged 0.8 mm warm
//! control step (Newton, the default, and XPBD, to residual 1e-8), and one XPBD iteration
//! (a fixed 20-iteration solve per sample; the per-iteration time is that / 20).
mod common;

use common::{Scenario, CELL};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use medic_core::dynamics::{Method, SolverParams};

const XPBD_ITERATIONS: usize = 20;

fn forward(c: &mut Criterion) {
    let scenario = Scenario::new(CELL);
    let next = scenario.next_p();
    let mut group = c.benchmark_group("solve");
    for method in [Method::Newton, Method::Xpbd] {
        let mut simulator = scenario.coupled(method);
        simulator
            .set_params(SolverParams {
                tolerance: 1e-8,
                ..SolverParams::for_method(method)
            })
            .unwrap();
        group.bench_function(format!("0.8 mm warm step, {}", method.name()), |b| {
            b.iter(|| simulator.solve(&scenario.x, &next).unwrap())
        });
    }
    let mut simulator = scenario.coupled(Method::Xpbd);
    simulator
        .set_params(SolverParams {
            max_iterations: XPBD_ITERATIONS,
            tolerance: f64::MIN_POSITIVE, // never reached: exactly 20 iterations
            ..SolverParams::for_method(Method::Xpbd)
        })
        .unwrap();
    group.bench_function(format!("xpbd, {XPBD_ITERATIONS} iterations"), |b| {
        b.iter_batched(
            || scenario.x.clone(),
            |x| simulator.solve(&x, &next).unwrap(),
            BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = forward
}
criterion_main!(benches);
