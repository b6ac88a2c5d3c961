//! Pushing a top face of the box: convergence, minimality, path independence, mirror symmetry
//! and thread-count independence of the quasi-static solve.
mod common;

use common::{box_scene, centroid, simulator, top_face_near, METHODS, SIZE};
use medic_core::dynamics::Method;
use nalgebra::Vector3;

#[test]
fn rest_state_is_in_equilibrium_to_round_off() {
    let (mesh, fixed) = box_scene();
    let sim = simulator(&mesh, &fixed, Method::Xpbd);
    let residual = sim.residual(mesh.vertices(), &Vector3::zeros()).unwrap();
    println!("rest residual {residual:e}");
    assert!(residual <= 1e-13, "rest residual {residual:e}");
}

#[test]
fn two_millimetre_push_converges_and_is_a_minimum() {
    for method in METHODS {
        push_converges_to_a_minimum(method);
    }
}

fn push_converges_to_a_minimum(method: Method) {
    let (mesh, fixed) = box_scene();
    let mut sim = simulator(&mesh, &fixed, method);
    let face = top_face_near(&mesh, 0.012, 0.014);
    sim.couple(mesh.vertices(), face, None).unwrap();
    let p = centroid(&mesh, face) + Vector3::new(0.0, 0.0, -0.002);
    let x = sim.solve(mesh.vertices(), &p).unwrap();
    let report = sim.last_report().unwrap();
    println!(
        "iterations {} residual {:e}",
        report.iterations, report.residual
    );
    assert!(report.converged && report.residual <= 1e-8, "{report:?}");

    // Random perturbations of the free vertices never lower the energy. ε = 1e-6 m: the
    // quadratic change (~k ε²) dominates the linear one (residual·F·ε) by orders of magnitude.
    let e0 = sim.energy(&x, &p).unwrap();
    let mut seed = 0x2545_f491_4f6c_dd1d_u64;
    let mut uniform = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for _ in 0..50 {
        let mut y = x.clone();
        for &v in sim.boundary().free() {
            y[v] += Vector3::new(uniform(), uniform(), uniform()) * 1e-6;
        }
        let e = sim.energy(&y, &p).unwrap();
        assert!(e >= e0, "perturbation lowered the energy: {e0:e} -> {e:e}");
    }
}

#[test]
fn one_step_and_ten_steps_agree() {
    for method in METHODS {
        path_independent(method);
    }
}

fn path_independent(method: Method) {
    let (mesh, fixed) = box_scene();
    let mut sim = simulator(&mesh, &fixed, method);
    let face = top_face_near(&mesh, 0.012, 0.014);
    sim.couple(mesh.vertices(), face, None).unwrap();
    let p0 = centroid(&mesh, face);
    let push = Vector3::new(0.0, 0.0, -0.002);
    let direct = sim.solve(mesh.vertices(), &(p0 + push)).unwrap();
    let mut x = mesh.vertices().to_vec();
    for step in 1..=10 {
        x = sim.solve(&x, &(p0 + push * (step as f64 / 10.0))).unwrap();
        assert!(sim.last_report().unwrap().converged);
    }
    let gap = x
        .iter()
        .zip(&direct)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    println!("{method:?}: 1 step vs 10 steps differ by {gap:e} m");
    assert!(
        gap <= 1e-7,
        "{method:?}: 1 step vs 10 steps differ by {gap:e} m"
    );
}

#[test]
fn mirrored_push_gives_mirrored_state() {
    for method in METHODS {
        mirror_symmetric(method);
    }
}

fn mirror_symmetric(method: Method) {
    let (mesh, fixed) = box_scene();
    let mirror = |v: &Vector3<f64>| Vector3::new(SIZE[0] - v.x, v.y, v.z);
    // Vertex map of the mirror x -> SIZE.x - x (the mesh is symmetric: 6 cells across).
    let image: Vec<usize> = mesh
        .vertices()
        .iter()
        .map(|v| {
            let m = mirror(v);
            (0..mesh.n_vertices())
                .find(|&u| (mesh.vertices()[u] - m).norm() < 1e-12)
                .expect("mesh is mirror-symmetric")
        })
        .collect();
    let face = top_face_near(&mesh, 0.012, 0.014);
    let c = centroid(&mesh, face);
    let mirrored_face = top_face_near(&mesh, SIZE[0] - c.x, c.y);
    assert!((centroid(&mesh, mirrored_face) - mirror(&c)).norm() < 1e-12);
    let push = Vector3::new(0.0007, 0.0004, -0.0015);
    let mirrored_push = Vector3::new(-push.x, push.y, push.z);

    let mut sim = simulator(&mesh, &fixed, method);
    sim.couple(mesh.vertices(), face, None).unwrap();
    let x = sim.solve(mesh.vertices(), &(c + push)).unwrap();
    sim.couple(mesh.vertices(), mirrored_face, None).unwrap();
    let y = sim
        .solve(mesh.vertices(), &(mirror(&c) + mirrored_push))
        .unwrap();
    let gap = (0..x.len())
        .map(|v| (mirror(&x[v]) - y[image[v]]).norm())
        .fold(0.0, f64::max);
    println!("{method:?}: mirror asymmetry {gap:e} m");
    assert!(gap <= 1e-8, "{method:?}: mirror asymmetry {gap:e} m");
}

#[test]
fn result_does_not_depend_on_thread_count() {
    for method in METHODS {
        same_result_for_one_and_two_threads(method);
    }
}

fn same_result_for_one_and_two_threads(method: Method) {
    let (mesh, fixed) = box_scene();
    let face = top_face_near(&mesh, 0.012, 0.014);
    let p = centroid(&mesh, face) + Vector3::new(0.0, 0.001, -0.002);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = simulator(&mesh, &fixed, method);
            sim.couple(mesh.vertices(), face, None).unwrap();
            let x = sim.solve(mesh.vertices(), &p).unwrap();
            let jacobian = sim.jacobian(&x, &p).unwrap();
            (
                x,
                sim.last_report().unwrap().residual_history.clone(),
                jacobian,
            )
        })
    };
    let (x1, h1, j1) = run(1);
    let (x2, h2, j2) = run(2);
    assert_eq!(h1, h2, "{method:?}");
    assert_eq!(x1, x2, "{method:?}");
    assert_eq!(j1, j2, "{method:?}");
}
