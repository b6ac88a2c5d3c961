//! Newton's local steps (on the few vertices that still hold the residual after a full step):
//! taken where they apply, each one lowering the residual, and the solve still ends at its
//! tolerance next to the fully converged state.
mod common;

use common::coupled_box;
use medic_core::dynamics::SolverParams;
use nalgebra::Vector3;

#[test]
fn local_steps_finish_solves_next_to_the_converged_state() {
    let (mesh, mut sim, rest_p) = coupled_box();
    let tolerance = 1e-4;
    let (mut x, mut p) = (mesh.vertices().to_vec(), rest_p);
    let mut local_steps = 0;
    let mut worst_gap: f64 = 0.0;
    for k in 0..8 {
        let angle = k as f64;
        p += Vector3::new(0.4e-3 * angle.cos(), 0.4e-3 * angle.sin(), -0.5e-3);
        sim.set_params(SolverParams {
            tolerance: 1e-10,
            ..sim.params()
        })
        .unwrap();
        let converged = sim.solve(&x, &p).unwrap();
        sim.set_params(SolverParams {
            tolerance,
            ..sim.params()
        })
        .unwrap();
        x = sim.solve(&x, &p).unwrap();
        let report = sim.last_report().unwrap();
        assert!(report.converged, "step {k}: {report:?}");
        assert!(sim.residual(&x, &p).unwrap() <= tolerance);
        if report.local_steps > 0 {
            let h = &report.residual_history;
            assert!(h[h.len() - 1] < h[h.len() - 2], "step {k}: {h:?}");
        }
        local_steps += report.local_steps;
        let gap = x
            .iter()
            .zip(&converged)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        worst_gap = worst_gap.max(gap);
    }
    println!(
        "{local_steps} local steps; largest vertex gap to the converged state {worst_gap:e} m"
    );
    assert!(local_steps >= 4, "{local_steps} local steps");
    // A residual of 1e-4 is a force of 1e-4 × the characteristic edge force: at the 5 mm
    // cells, displacements of the order of 1e-4 × 5 mm = 0.5 µm per vertex; allow 10×.
    let cell = 0.005;
    assert!(worst_gap <= 10.0 * tolerance * cell, "{worst_gap:e} m");
}
