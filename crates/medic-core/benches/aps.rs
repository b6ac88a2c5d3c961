//! Assistance position selection over every surface face of the default model phantom at rest
//! (paper §IV-B; DESIGN.md §3 "Many candidate faces"), factorization and selected inversion
//! included.
mod common;

use common::{Scenario, CELL};
use criterion::{criterion_group, criterion_main, Criterion};
use medic_core::aps::{select_assistance_position, ApsParams};
use medic_core::dynamics::Method;

fn aps(c: &mut Criterion) {
    let scenario = Scenario::new(CELL);
    let objective = scenario.objective();
    let simulator = common::simulator(&scenario.mesh, &scenario.fixed, Method::Newton);
    let rest = scenario.mesh.vertices().to_vec();
    let visible = vec![true; scenario.mesh.surface_faces().len()];
    let params = ApsParams::default();
    let mut group = c.benchmark_group("aps");
    group.bench_function("all candidates", |b| {
        b.iter(|| {
            select_assistance_position(&simulator, &rest, &objective, &visible, &params).unwrap()
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = aps
}
criterion_main!(benches);
