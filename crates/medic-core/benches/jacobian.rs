//! J_d = dx/dp at the pushed equilibrium of the default model phantom: with a fresh numeric
//! factorization of the exact Hessian (the symbolic analysis reused), and reusing the last
//! factorization as the CG preconditioner one 0.8 mm step later (the control loop's case); and
//! the numeric factorization of that Hessian alone, in double precision (direct solves, APS)
//! and in single precision (the preconditioner Newton and J_d make); a solve with that
//! single-precision factor (one CG preconditioner apply); and the assembly of that
//! Hessian, exact and PSD-projected (J_d's matrix at a registered state).
mod common;

use common::{Scenario, CELL};
use criterion::{criterion_group, criterion_main, Criterion};
use medic_core::diff::{Curvature, Factorization};
use medic_core::dynamics::Method;

fn jacobian(c: &mut Criterion) {
    let scenario = Scenario::new(CELL);
    let mut group = c.benchmark_group("jacobian");
    let mut simulator = scenario.coupled(Method::Newton);
    group.bench_function("fresh factorization", |b| {
        b.iter(|| {
            // Re-coupling the same face drops the stored factorization.
            simulator
                .couple(scenario.mesh.vertices(), scenario.face, None)
                .unwrap();
            simulator.jacobian(&scenario.x, &scenario.p).unwrap()
        })
    });
    let next = scenario.next_p();
    let mut simulator = scenario.coupled(Method::Newton);
    simulator.jacobian(&scenario.x, &scenario.p).unwrap();
    let x_next = simulator.solve(&scenario.x, &next).unwrap();
    group.bench_function("reused factorization (CG)", |b| {
        b.iter(|| simulator.jacobian(&x_next, &next).unwrap())
    });
    group.finish();
    let mut group = c.benchmark_group("numeric factorization");
    let (pattern, matrix) = scenario
        .simulator
        .hessian(&scenario.x, &scenario.p, Curvature::Exact)
        .unwrap();
    group.bench_function("f64", |b| {
        b.iter(|| Factorization::new(pattern, &matrix).unwrap())
    });
    group.bench_function("f32", |b| {
        b.iter(|| Factorization::preconditioner(pattern, &matrix).unwrap())
    });
    group.finish();
    let mut group = c.benchmark_group("preconditioner solve");
    let factor = Factorization::preconditioner(pattern, &matrix).unwrap();
    for columns in [1, 3] {
        let rhs: Vec<f64> = (0..columns * pattern.n_dofs())
            .map(|i| (i as f64 * 0.618).sin())
            .collect();
        group.bench_function(format!("f32, {columns} right-hand side(s)"), |b| {
            b.iter(|| {
                let mut solution = rhs.clone();
                factor.solve_in_place(&mut solution);
                solution
            })
        });
    }
    group.finish();
    let mut group = c.benchmark_group("hessian assembly");
    for curvature in [Curvature::Exact, Curvature::Projected] {
        group.bench_function(format!("{curvature:?}").to_lowercase(), |b| {
            b.iter(|| {
                scenario
                    .simulator
                    .hessian(&scenario.x, &scenario.p, curvature)
                    .unwrap()
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = jacobian
}
criterion_main!(benches);
