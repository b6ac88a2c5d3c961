//! One registered solve (Algorithm 1 line 11, paper Eq. 17) on the default model phantom: the
//! model at the pushed equilibrium takes a 0.8 mm step while registering to the cloud the
//! endoscope sees (every 4th pixel, exact surface points) of a truth that took the same step,
//! one correspondence round as in the loop: to the cloud's points (the loop's setting) and to its
//! surfels.
mod common;

use common::{endoscope, Scenario, CELL};
use criterion::{criterion_group, criterion_main, Criterion};
use medic_core::dynamics::Method;
use medic_core::raycast::RaycastScene;
use medic_core::registration::PointCloudObservation;

fn registration(c: &mut Criterion) {
    let scenario = Scenario::new(CELL);
    let next = scenario.next_p();
    let mut truth = scenario.coupled(Method::Newton);
    let x_truth = truth.solve(&scenario.x, &next).unwrap();
    let cloud = scenario.cloud(&x_truth, 4);
    let scene = RaycastScene::with_state(&scenario.mesh, &scenario.x).unwrap();
    let visible = scene.visible_faces(&endoscope(), None, 4).unwrap();
    let mut model = scenario.coupled(Method::Newton);
    let mut group = c.benchmark_group("registration");
    for (name, surfels) in [("registered 0.8 mm step", false), ("… to surfels", true)] {
        let observation =
            PointCloudObservation::new(cloud.clone(), visible.clone(), 1.0, None, 1, surfels)
                .unwrap();
        group.bench_function(name, |b| {
            b.iter(|| {
                model
                    .solve_observed(&scenario.x, &next, &observation)
                    .unwrap()
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = registration
}
criterion_main!(benches);
