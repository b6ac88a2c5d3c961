//! APS on the groove phantom (paper §IV-B, Fig. 4): the chosen point lies on one side of the
//! groove, beyond l_min and within 3 cm of the target; a mirror-symmetric mesh and target give
//! mirror-symmetric scores; the result is the same for any thread count; exclusions and errors.
use std::sync::Arc;

use medic_core::aps::{
    segment_distance, select_assistance_position, ApsError, ApsParams, Exclusion, Selection,
};
use medic_core::dynamics::{Material, Simulator, SolverParams};
use medic_core::exposure::{Dissection, ExposureObjective, ExposureParams};
use medic_core::mesh::{groove_phantom, TetMesh};
use medic_core::raycast::{Camera, RaycastScene};
use nalgebra::{Matrix3, Vector3};

const SIZE: [f64; 3] = [0.08, 0.05, 0.03];
const DEPTH: f64 = 0.015;

struct Scene {
    mesh: Arc<TetMesh>,
    simulator: Simulator,
    objective: ExposureObjective,
    x: Vec<Vector3<f64>>,
    target: [Vector3<f64>; 2],
}

/// P1 (45°) with the default model's 5 mm cells, target on the crease from y = 10 to 40 mm.
fn scene(angle_deg: f64) -> Scene {
    let g = groove_phantom(angle_deg, SIZE, DEPTH, 0.005).unwrap();
    let mesh = Arc::new(g.mesh);
    let simulator = Simulator::new(
        mesh.clone(),
        &g.fixed,
        Material::default(),
        SolverParams::default(),
    )
    .unwrap();
    let x = mesh.vertices().to_vec();
    let bottom = SIZE[2] - DEPTH;
    let dissection = Dissection::new(
        mesh.clone(),
        &x,
        Vector3::new(0.04, 0.01, bottom),
        Vector3::new(0.04, 0.04, bottom),
    )
    .unwrap();
    let objective = ExposureObjective::new(dissection, &x, ExposureParams::default()).unwrap();
    let target = objective.dissection().points(&x).unwrap();
    Scene {
        mesh,
        simulator,
        objective,
        x,
        target,
    }
}

/// The endoscope of DESIGN.md §7: 640 × 480, f = 560 px, 10 cm above the groove, tilted 10°
/// across it.
fn endoscope() -> Camera {
    let k = Matrix3::new(560.0, 0.0, 319.5, 0.0, 560.0, 239.5, 0.0, 0.0, 1.0);
    let tilt = 10f64.to_radians();
    let look = Vector3::new(0.04, 0.025, 0.015);
    let eye = look + Vector3::new(0.1 * tilt.sin(), 0.0, 0.1 * tilt.cos());
    Camera::look_at(eye, look, Vector3::new(0.0, 1.0, 0.0), k, 640, 480).unwrap()
}

fn centroid(mesh: &TetMesh, x: &[Vector3<f64>], face: usize) -> Vector3<f64> {
    let f = mesh.surface_faces()[face];
    (x[f[0]] + x[f[1]] + x[f[2]]) / 3.0
}

fn select(s: &Scene, visible: &[bool]) -> Selection {
    select_assistance_position(
        &s.simulator,
        &s.x,
        &s.objective,
        visible,
        &ApsParams::default(),
    )
    .unwrap()
}

#[test]
fn chosen_point_is_beside_the_groove_near_the_target() {
    let s = scene(45.0);
    let scene = RaycastScene::with_state(&s.mesh, &s.x).unwrap();
    let visible = scene.visible_faces(&endoscope(), None, 4).unwrap();
    let n_faces = s.mesh.surface_faces().len();
    let selection = select(&s, &visible);
    let t = selection.timings;
    println!(
        "faces {n_faces}, visible {}, candidates {}; chosen face {} at {:?} mm, M = {:.4} 1/m",
        visible.iter().filter(|&&v| v).count(),
        selection.n_candidates,
        selection.face,
        (selection.point * 1e3).as_slice(),
        selection.score
    );
    println!(
        "timings (ms): assembly {:.1}, symbolic {:.1}, factorization {:.1}, inversion {:.1}, \
         solves {:.1}, candidates {:.1}, total {:.1}",
        t.assembly_seconds * 1e3,
        t.symbolic_seconds * 1e3,
        t.factorization_seconds * 1e3,
        t.inversion_seconds * 1e3,
        t.solve_seconds * 1e3,
        t.candidates_seconds * 1e3,
        t.total_seconds * 1e3
    );
    assert!(n_faces >= 1000);
    let p = selection.point;
    let distance = segment_distance(&p, &s.target[0], &s.target[1]);
    let side = p.x - 0.04;
    println!(
        "distance to the target {:.2} mm, offset from the crease plane {:.2} mm",
        distance * 1e3,
        side * 1e3
    );
    assert!((5e-3..=0.03).contains(&distance));
    // On one side: the whole face lies on one wall or top (every vertex on the same side of
    // the crease plane x = 40 mm), and its centroid is off the crease.
    let face = s.mesh.surface_faces()[selection.face];
    let sign = side.signum();
    assert!(face.iter().all(|&v| (s.x[v].x - 0.04) * sign >= -1e-12));
    assert!(side.abs() >= 1e-3);
    assert!(visible[selection.face]);
    // It is the argmax of the finite scores, and every excluded face has a reason.
    let best = selection
        .scores
        .iter()
        .filter(|v| !v.is_nan())
        .fold(f64::NEG_INFINITY, |m, &v| m.max(v));
    assert_eq!(best, selection.score);
    for (f, score) in selection.scores.iter().enumerate() {
        assert_eq!(
            score.is_nan(),
            selection.exclusions[f].is_some(),
            "face {f}"
        );
        if !visible[f] && selection.exclusions[f] != Some(Exclusion::TouchesFixed) {
            assert_eq!(selection.exclusions[f], Some(Exclusion::NotVisible));
        }
    }
    // Candidates respect l_min (on this mesh no top face is within 5 mm of the crease line:
    // the nearest wall centroids are 5.4 mm from it).
    for f in (0..n_faces).filter(|&f| selection.exclusions[f].is_none()) {
        let c = centroid(&s.mesh, &s.x, f);
        assert!(segment_distance(&c, &s.target[0], &s.target[1]) >= 5e-3);
    }
}

/// The mirror image of every surface face across x = size.x / 2, by centroid.
fn mirror_faces(mesh: &TetMesh, x: &[Vector3<f64>]) -> Vec<usize> {
    let n = mesh.surface_faces().len();
    let centroids: Vec<Vector3<f64>> = (0..n).map(|f| centroid(mesh, x, f)).collect();
    centroids
        .iter()
        .map(|c| {
            let image = Vector3::new(SIZE[0] - c.x, c.y, c.z);
            let (best, distance) = centroids
                .iter()
                .enumerate()
                .map(|(g, d)| (g, (d - image).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(distance < 1e-12, "the mesh is not mirror-symmetric");
            best
        })
        .collect()
}

#[test]
fn mirror_symmetric_scene_gives_mirror_symmetric_scores() {
    let s = scene(45.0);
    let visible = vec![true; s.mesh.surface_faces().len()];
    let selection = select(&s, &visible);
    let mirror = mirror_faces(&s.mesh, &s.x);
    let scale = selection.score.abs();
    let mut worst = 0.0f64;
    let mut pairs = 0;
    for (f, &g) in mirror.iter().enumerate() {
        let (a, b) = (selection.scores[f], selection.scores[g]);
        assert_eq!(a.is_nan(), b.is_nan(), "faces {f} and {g}");
        assert_eq!(
            selection.exclusions[f].as_ref().map(Exclusion::label),
            selection.exclusions[g].as_ref().map(Exclusion::label)
        );
        if !a.is_nan() {
            worst = worst.max((a - b).abs());
            pairs += 1;
        }
    }
    println!(
        "{pairs} scored faces, max |M(f) - M(mirror f)| / max M = {:.2e}",
        worst / scale
    );
    assert!(pairs > 500);
    assert!(worst <= 1e-9 * scale);
    // The chosen face's mirror image scores the same, so the choice is one of a mirror pair.
    let image = mirror[selection.face];
    assert_ne!(image, selection.face);
    assert!((selection.scores[image] - selection.score).abs() <= 1e-9 * scale);
}

#[test]
fn same_result_for_one_and_two_threads() {
    let s = scene(45.0);
    let visible = vec![true; s.mesh.surface_faces().len()];
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| select(&s, &visible))
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one.face, two.face);
    assert_eq!(one.score.to_bits(), two.score.to_bits());
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&one.scores), bits(&two.scores));
    for (a, b) in one.jacobians.iter().zip(&two.jacobians) {
        match (a, b) {
            (Some(a), Some(b)) => assert_eq!(bits(a.as_slice()), bits(b.as_slice())),
            (None, None) => {}
            _ => panic!("candidate sets differ"),
        }
    }
    assert_eq!(one.exclusions, two.exclusions);
}

#[test]
fn larger_l_min_excludes_more_and_bad_inputs_are_rejected() {
    let s = scene(45.0);
    let n = s.mesh.surface_faces().len();
    let visible = vec![true; n];
    let near = |sel: &Selection| {
        sel.exclusions
            .iter()
            .filter(|e| matches!(e, Some(Exclusion::NearTarget { .. })))
            .count()
    };
    let default = select(&s, &visible);
    let params = ApsParams {
        l_min: 0.012,
        ..ApsParams::default()
    };
    let wide =
        select_assistance_position(&s.simulator, &s.x, &s.objective, &visible, &params).unwrap();
    assert_eq!(near(&default), 0);
    assert!(near(&wide) > 50);
    println!(
        "l_min 12 mm excludes {} faces as near the target",
        near(&wide)
    );
    let distance = segment_distance(&wide.point, &s.target[0], &s.target[1]);
    assert!(distance >= 0.012);
    // A 10 mm clearance excludes the walls deep in the groove, never the choice it makes.
    let clear = ApsParams {
        clearance: 0.01,
        ..ApsParams::default()
    };
    let open =
        select_assistance_position(&s.simulator, &s.x, &s.objective, &visible, &clear).unwrap();
    let blocked = open
        .exclusions
        .iter()
        .filter(|e| matches!(e, Some(Exclusion::Blocked { .. })))
        .count();
    assert!(blocked > 0);
    assert!(open.exclusions[open.face].is_none());
    println!("a 10 mm clearance excludes {blocked} faces as blocked");
    // Faces touching the attachment are never candidates.
    for (f, face) in s.mesh.surface_faces().iter().enumerate() {
        let touches = face.iter().any(|&v| s.simulator.boundary().is_fixed(v));
        assert_eq!(
            touches,
            default.exclusions[f] == Some(Exclusion::TouchesFixed),
            "face {f}"
        );
    }
    let bad = |params: ApsParams, visible: &[bool]| match select_assistance_position(
        &s.simulator,
        &s.x,
        &s.objective,
        visible,
        &params,
    ) {
        Ok(_) => panic!("accepted"),
        Err(e) => e,
    };
    assert!(matches!(
        bad(
            ApsParams {
                l_min: -1.0,
                ..ApsParams::default()
            },
            &visible
        ),
        ApsError::InvalidParameter(_)
    ));
    assert!(matches!(
        bad(
            ApsParams {
                alpha: f64::NAN,
                ..ApsParams::default()
            },
            &visible
        ),
        ApsError::InvalidParameter(_)
    ));
    assert!(matches!(
        bad(ApsParams::default(), &visible[1..]),
        ApsError::InvalidInput(_)
    ));
    let err = bad(ApsParams::default(), &vec![false; n]);
    assert!(matches!(err, ApsError::NoCandidate(_)));
    assert!(err.to_string().contains("not visible"), "{err}");
    // An objective on another mesh (same topology, other positions).
    let other = scene(65.0);
    let result = select_assistance_position(
        &s.simulator,
        &s.x,
        &other.objective,
        &visible,
        &ApsParams::default(),
    );
    assert!(matches!(result, Err(ApsError::InvalidInput(_))));
}
