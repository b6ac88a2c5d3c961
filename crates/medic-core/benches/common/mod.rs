//! The benchmarks' shared scenario: the default model phantom (DESIGN.md §7: the 45° groove
//! phantom, 80 × 50 × 30 mm, 5 mm cells, bottom fixed) with a face on the flat top beside the
//! groove coupled and pushed 3 mm, the §7 endoscope, and the dissection target on the crease.
#![allow(dead_code)] // each bench uses part of the scenario
use std::sync::Arc;

use medic_core::dynamics::{Material, Method, Simulator, SolverParams};
use medic_core::exposure::{Dissection, ExposureObjective, ExposureParams};
use medic_core::mesh::{groove_phantom, TetMesh};
use medic_core::raycast::{Camera, RaycastScene, MISS};
use nalgebra::{Matrix3, Vector3};

const SIZE: [f64; 3] = [0.08, 0.05, 0.03];
const DEPTH: f64 = 0.015;
/// The default model's cell (m).
pub const CELL: f64 = 0.005;
/// The push from the coupling point to the benchmarked state (m).
pub const PUSH: [f64; 3] = [0.002, 0.0, -0.002];
/// One control step (m), along x.
pub const STEP: f64 = 0.8e-3;

/// The default model phantom pushed to a deformed equilibrium.
pub struct Scenario {
    pub mesh: Arc<TetMesh>,
    pub fixed: Vec<usize>,
    /// Coupled at the contact face, Newton, converged at `x` for `p`.
    pub simulator: Simulator,
    pub face: usize,
    /// The pushed equilibrium (m).
    pub x: Vec<Vector3<f64>>,
    /// The end-effector position of `x` (m).
    pub p: Vector3<f64>,
}

impl Scenario {
    /// The scenario on the groove phantom with `cell`-sized cells (m).
    pub fn new(cell: f64) -> Self {
        let phantom = groove_phantom(45.0, SIZE, DEPTH, cell).unwrap();
        let mesh = Arc::new(phantom.mesh);
        let mut simulator = simulator(&mesh, &phantom.fixed, Method::Newton);
        let half_width = DEPTH * 22.5f64.to_radians().tan();
        let face = nearest_face(
            &mesh,
            Vector3::new(0.04 - half_width - 0.003, 0.025, SIZE[2]),
        );
        let rest = mesh.vertices().to_vec();
        simulator.couple(&rest, face, None).unwrap();
        let p = simulator.boundary().contact_origin().unwrap() + Vector3::from(PUSH);
        let x = simulator.solve(&rest, &p).unwrap();
        assert!(simulator.last_report().unwrap().converged);
        Self {
            mesh,
            fixed: phantom.fixed,
            simulator,
            face,
            x,
            p,
        }
    }

    /// A fresh simulator for `method`, coupled at the scenario's face at rest.
    pub fn coupled(&self, method: Method) -> Simulator {
        let mut simulator = simulator(&self.mesh, &self.fixed, method);
        simulator
            .couple(self.mesh.vertices(), self.face, None)
            .unwrap();
        simulator
    }

    /// The next control step's end-effector position (m).
    pub fn next_p(&self) -> Vector3<f64> {
        self.p + Vector3::new(STEP, 0.0, 0.0)
    }

    /// The exposure objective of the target on the crease (y = 10 to 40 mm) at rest.
    pub fn objective(&self) -> ExposureObjective {
        let rest = self.mesh.vertices();
        let bottom = SIZE[2] - DEPTH;
        let dissection = Dissection::new(
            self.mesh.clone(),
            rest,
            Vector3::new(0.04, 0.01, bottom),
            Vector3::new(0.04, 0.04, bottom),
        )
        .unwrap();
        ExposureObjective::new(dissection, rest, ExposureParams::default()).unwrap()
    }

    /// The surface points seen through every `stride`-th pixel of the endoscope at `x` (m).
    pub fn cloud(&self, x: &[Vector3<f64>], stride: usize) -> Vec<Vector3<f64>> {
        let scene = RaycastScene::with_state(&self.mesh, x).unwrap();
        let render = scene.render(&endoscope(), stride).unwrap();
        let faces = self.mesh.surface_faces();
        render
            .face
            .iter()
            .zip(&render.barycentric)
            .filter(|(&face, _)| face != MISS)
            .map(|(&face, b)| {
                let f = faces[face as usize];
                x[f[0]] * b[0] + x[f[1]] * b[1] + x[f[2]] * b[2]
            })
            .collect()
    }
}

/// The simulator the benches time: default material, `method`'s default parameters.
pub fn simulator(mesh: &Arc<TetMesh>, fixed: &[usize], method: Method) -> Simulator {
    Simulator::new(
        mesh.clone(),
        fixed,
        Material::default(),
        SolverParams::for_method(method),
    )
    .unwrap()
}

/// The surface face whose centroid is nearest `point`.
pub fn nearest_face(mesh: &TetMesh, point: Vector3<f64>) -> usize {
    let x = mesh.vertices();
    let distance = |f: &[usize; 3]| ((x[f[0]] + x[f[1]] + x[f[2]]) / 3.0 - point).norm();
    (0..mesh.surface_faces().len())
        .min_by(|&a, &b| {
            let faces = mesh.surface_faces();
            distance(&faces[a]).total_cmp(&distance(&faces[b]))
        })
        .unwrap()
}

/// The endoscope of DESIGN.md §7: 640 × 480, f = 560 px, 10 cm from the groove, tilted 10°
/// across it.
pub fn endoscope() -> Camera {
    let k = Matrix3::new(560.0, 0.0, 319.5, 0.0, 560.0, 239.5, 0.0, 0.0, 1.0);
    let tilt = 10f64.to_radians();
    let look = Vector3::new(0.04, 0.025, 0.015);
    let eye = look + Vector3::new(0.1 * tilt.sin(), 0.0, 0.1 * tilt.cos());
    Camera::look_at(eye, look, Vector3::new(0.0, 1.0, 0.0), k, 640, 480).unwrap()
}
