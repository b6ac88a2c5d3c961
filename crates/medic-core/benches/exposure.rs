//! The exposure objective at the pushed state of the default model phantom: the observation
//! O(x) with the error 𝓔 = o* − O (paper Eq. 10–13), and the sparse J_O = ∂O/∂x.
mod common;

use common::{Scenario, CELL};
use criterion::{criterion_group, criterion_main, Criterion};

fn exposure(c: &mut Criterion) {
    let scenario = Scenario::new(CELL);
    let objective = scenario.objective();
    let mut group = c.benchmark_group("exposure");
    group.bench_function("observe + error", |b| {
        b.iter(|| {
            let observation = objective.observe(&scenario.x).unwrap();
            objective.error_of(&observation)
        })
    });
    group.bench_function("J_O", |b| {
        b.iter(|| objective.jacobian(&scenario.x).unwrap())
    });
    group.finish();
}

criterion_group!(benches, exposure);
criterion_main!(benches);
