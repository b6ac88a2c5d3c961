//! Masking instead of failing: rings that miss or leave the surface, a collapsed state, the
//! shear mask on a flat surface; and the errors for bad targets and parameters.
use std::sync::Arc;

use medic_core::exposure::{
    Dissection, ExposureError, ExposureObjective, ExposureParams, RingMiss,
};
use medic_core::mesh::{box_mesh, groove_phantom, TetMesh};
use nalgebra::Vector3;

fn objective(mesh: TetMesh, q1: Vector3<f64>, q2: Vector3<f64>) -> ExposureObjective {
    let mesh = Arc::new(mesh);
    let x0 = mesh.vertices().to_vec();
    let target = Dissection::new(mesh, &x0, q1, q2).unwrap();
    ExposureObjective::new(target, &x0, ExposureParams::default()).unwrap()
}

fn assert_masked_consistently(objective: &ExposureObjective, x: &[Vector3<f64>]) {
    let obs = objective.observe(x).unwrap();
    let n = objective.n_pairs();
    assert!(obs.values.iter().all(|v| v.is_finite()));
    let error = objective.error(x).unwrap();
    let jacobian = objective.jacobian(x).unwrap();
    for (row, (&valid, &err)) in obs.valid.iter().zip(&error).enumerate() {
        if !valid {
            assert_eq!(obs.values[row], 0.0);
            assert_eq!(err, 0.0);
            assert!(jacobian.row(row).0.is_empty());
        } else {
            assert!(!jacobian.row(row).0.is_empty());
        }
    }
    for i in 0..n {
        let pair_valid = obs.valid[i];
        assert_eq!(obs.wedge_angle[i].is_nan(), !pair_valid);
        assert_eq!(obs.reasons[i].is_none(), pair_valid && obs.valid[n + i]);
    }
}

#[test]
fn plane_on_the_end_face_and_rings_wider_than_the_tissue_are_masked() {
    // k = 0 at y = 0: the plane holds the end face, the whole surface lies on one side.
    let g = groove_phantom(45.0, [0.08, 0.05, 0.03], 0.015, 0.005).unwrap();
    let obj = objective(
        g.mesh,
        Vector3::new(0.04, 0.0, 0.015),
        Vector3::new(0.04, 0.03, 0.015),
    );
    for (i, pair) in obj.pairs().iter().enumerate() {
        assert_eq!(pair.features.is_err(), i < 3, "pair {i}");
    }
    assert_eq!(obj.pairs()[0].features, Err(RingMiss::NoCrossSection));
    assert!(obj.target()[0].is_nan() && obj.target()[15] == 1.0);
    let x0 = obj.dissection().mesh().vertices().to_vec();
    let obs = obj.observe(&x0).unwrap();
    assert!(obs.reasons[0]
        .as_ref()
        .unwrap()
        .contains("does not cut the surface"));
    assert!(obs.v[0].iter().all(|c| c.is_nan()));
    assert_masked_consistently(&obj, &x0);

    // A 4 mm thin bar: the 6 and 9 mm rings enclose the whole cross-section.
    let bar = box_mesh([0.004, 0.04, 0.004], 0.002).unwrap();
    let obj = objective(
        bar,
        Vector3::new(0.002, 0.01, 0.004),
        Vector3::new(0.002, 0.03, 0.004),
    );
    let x0 = obj.dissection().mesh().vertices().to_vec();
    for (i, pair) in obj.pairs().iter().enumerate() {
        match i % 3 {
            0 => assert!(pair.features.is_ok()),
            _ => assert_eq!(
                pair.features,
                Err(RingMiss::LoopWithinRing {
                    radius: pair.radius
                })
            ),
        }
    }
    let obs = obj.observe(&x0).unwrap();
    assert!(obs.reasons[1]
        .as_ref()
        .unwrap()
        .contains("leaves the surface"));
    // The 3 mm ring goes over the corner: 2 mm across the top, then down the side.
    let drop = (9e-6f64 - 4e-6).sqrt();
    let expected = [
        Vector3::new(0.0, 0.01, 0.004 - drop),
        Vector3::new(0.004, 0.01, 0.004 - drop),
    ];
    assert!((obs.v[0] - expected[0]).norm() < 1e-15 || (obs.v[0] - expected[1]).norm() < 1e-15);
    assert_masked_consistently(&obj, &x0);
}

#[test]
fn collapsed_states_are_masked_not_failed() {
    let g = groove_phantom(80.0, [0.08, 0.05, 0.03], 0.015, 0.005).unwrap();
    let obj = objective(
        g.mesh,
        Vector3::new(0.04, 0.011, 0.015),
        Vector3::new(0.04, 0.037, 0.015),
    );
    let x0 = obj.dissection().mesh().vertices().to_vec();
    assert!(obj.pairs().iter().all(|p| p.features.is_ok()));
    assert_masked_consistently(&obj, &x0);

    // Every vertex at one point: the target has collapsed; masked, no NaN, no panic.
    let collapsed = vec![Vector3::new(0.01, 0.02, 0.03); x0.len()];
    let obs = obj.observe(&collapsed).unwrap();
    assert!(obs.valid.iter().all(|v| !v));
    assert!(obs.reasons[0]
        .as_ref()
        .unwrap()
        .contains("target collapsed"));
    assert_masked_consistently(&obj, &collapsed);

    // Only the feature point v of pair 8 (k = ½, r = 9 mm) pulled onto its ring centre; its
    // face shares no weighted vertex with the target's ends, so D(k) stays put.
    let mut pinched = x0.clone();
    let features = obj.pairs()[8].features.as_ref().unwrap();
    let [q1, q2] = obj.dissection().points(&x0).unwrap();
    let centre = (q1 + q2) / 2.0;
    for end in obj.dissection().ends() {
        for (v, b) in end.vertices.iter().zip(end.barycentric) {
            assert!(b == 0.0 || !features.v.vertices.contains(v));
        }
    }
    for &v in &features.v.vertices {
        pinched[v] = centre;
    }
    let obs = obj.observe(&pinched).unwrap();
    assert!(!obs.valid[8] && obs.wedge_angle[8].is_nan());
    assert!(obs.reasons[8]
        .as_ref()
        .unwrap()
        .contains("collapsed onto D(k)"));
    assert!(obs.v[8].iter().all(|c| c.is_finite()));
    assert_masked_consistently(&obj, &pinched);
}

#[test]
fn ring_centre_off_the_contour_misses() {
    // A target whose ends are snapped onto two different faces of a box corner: the chord
    // cuts through the tissue, 5.7 mm under the corner edge at k = ½, and the ring plane
    // (normal (−1, 0, 1)/√2) meets the surface nearest c on that edge.
    let mesh = box_mesh([0.02, 0.04, 0.02], 0.005).unwrap();
    let mesh = Arc::new(mesh);
    let x0 = mesh.vertices().to_vec();
    let target = Dissection::new(
        mesh,
        &x0,
        Vector3::new(0.02, 0.02, 0.012),
        Vector3::new(0.012, 0.02, 0.02),
    )
    .unwrap();
    let params = ExposureParams {
        radii: vec![3e-3, 9e-3],
        ks: vec![0.5],
        ..ExposureParams::default()
    };
    let obj = ExposureObjective::new(target, &x0, params).unwrap();
    let miss = obj.pairs()[0].features.clone().unwrap_err();
    let RingMiss::CentreOffContour { distance, radius } = miss else {
        panic!("{miss:?}")
    };
    assert_eq!(radius, 3e-3);
    assert!((distance - 0.004 * 2f64.sqrt()).abs() < 1e-12, "{distance}");
    assert!(miss.to_string().contains("misses the surface"));
    // The 9 mm ring reaches the edge and leaves it 7 mm along it, both ways.
    let obs = obj.observe(&x0).unwrap();
    let mut ys = [obs.v[1], obs.w[1]].map(|p| {
        assert!((p.x - 0.02).abs() < 1e-15 && (p.z - 0.02).abs() < 1e-15);
        p.y
    });
    ys.sort_by(f64::total_cmp);
    assert!(
        (ys[0] - 0.013).abs() < 1e-12 && (ys[1] - 0.027).abs() < 1e-12,
        "{ys:?}"
    );
    assert_masked_consistently(&obj, &x0);
}

#[test]
fn flat_surface_masks_the_shear_rows_only() {
    let mesh = box_mesh([0.03, 0.04, 0.01], 0.005).unwrap();
    let obj = objective(
        mesh,
        Vector3::new(0.0151, 0.011, 0.01),
        Vector3::new(0.0151, 0.037, 0.01),
    );
    let x0 = obj.dissection().mesh().vertices().to_vec();
    let obs = obj.observe(&x0).unwrap();
    let n = obj.n_pairs();
    for i in 0..n {
        assert!(obs.valid[i] && obs.valid[2 * n + i] && obs.valid[3 * n + i]);
        assert!(!obs.valid[n + i]);
        assert!((obs.wedge_angle[i].to_degrees() - 180.0).abs() < 1e-6);
        let reason = obs.reasons[i].as_ref().unwrap();
        assert!(reason.contains("shear masked"), "{reason}");
        assert!(!obj.pairs()[i].features.as_ref().unwrap().reflex);
        // The flat-surface order follows the groove limit: v on the −x side.
        assert!(obs.v[i].x < obs.w[i].x);
    }
    assert_masked_consistently(&obj, &x0);
    let average = obj.average_jacobian(&x0).unwrap();
    assert_eq!((average.wedge_rows, average.shear_rows), (15, 0));
    assert!(average.shear.indices.is_empty());
}

#[test]
fn bad_parameters_and_states_are_errors_with_messages() {
    let mesh = Arc::new(box_mesh([0.02, 0.04, 0.01], 0.005).unwrap());
    let x0 = mesh.vertices().to_vec();
    let target = Dissection::new(
        mesh.clone(),
        &x0,
        Vector3::new(0.01, 0.01, 0.01),
        Vector3::new(0.01, 0.03, 0.01),
    )
    .unwrap();
    let bad = [
        ExposureParams {
            radii: vec![3e-3, -1e-3],
            ..ExposureParams::default()
        },
        ExposureParams {
            radii: vec![0.0],
            ..ExposureParams::default()
        },
        ExposureParams {
            ks: vec![],
            ..ExposureParams::default()
        },
    ];
    for params in bad {
        let err = ExposureObjective::new(target.clone(), &x0, params).unwrap_err();
        assert!(matches!(err, ExposureError::InvalidParameter(_)));
        assert!(err.to_string().starts_with("invalid exposure parameter"));
    }
    let obj = ExposureObjective::new(target, &x0, ExposureParams::default()).unwrap();
    let err = obj.observe(&x0[..10]).unwrap_err();
    assert!(err.to_string().contains("the mesh has"), "{err}");
    let mut nan = x0.clone();
    nan[3].y = f64::NAN;
    assert!(matches!(
        obj.jacobian(&nan).unwrap_err(),
        ExposureError::InvalidState(_)
    ));
    let err = Dissection::new(
        mesh.clone(),
        &x0,
        Vector3::new(0.01, 0.01, 0.01),
        Vector3::new(0.01, 0.01, 0.01),
    )
    .unwrap_err();
    assert!(err.to_string().contains("coincide"));
    let err = Dissection::new(
        mesh,
        &x0,
        Vector3::new(0.01, 0.01, 0.01),
        Vector3::new(0.5, 0.01, 0.01),
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .contains("q2 is 4.800e-1 m from the tissue surface"),
        "{err}"
    );
}
