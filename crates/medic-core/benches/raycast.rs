//! Ray casting on the pushed default model phantom through the §7 endoscope (640 × 480): a
//! full-frame render (stride 1), the visible-face set M^vis at stride 4, and the BVH update
//! between two deformed states.
mod common;

use common::{endoscope, Scenario, CELL};
use criterion::{criterion_group, criterion_main, Criterion};
use medic_core::raycast::RaycastScene;

fn raycast(c: &mut Criterion) {
    let scenario = Scenario::new(CELL);
    let camera = endoscope();
    let mut scene = RaycastScene::with_state(&scenario.mesh, &scenario.x).unwrap();
    let mut group = c.benchmark_group("raycast");
    group.bench_function("render 640x480", |b| {
        b.iter(|| scene.render(&camera, 1).unwrap())
    });
    group.bench_function("visible faces, stride 4", |b| {
        b.iter(|| scene.visible_faces(&camera, None, 4).unwrap())
    });
    let rest = scenario.mesh.vertices().to_vec();
    let states = [&rest, &scenario.x];
    let mut k = 0;
    group.bench_function("update (refit)", |b| {
        b.iter(|| {
            k += 1;
            scene.update(states[k % 2]).unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, raycast);
criterion_main!(benches);
