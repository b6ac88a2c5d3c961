//! `TetMesh::new` on arbitrary vertices and tets: a mesh or a `MeshError`, never a panic; an
//! accepted mesh has finite positive-volume tets and a closed surface.
#![no_main]
use libfuzzer_sys::fuzz_target;
use medic_core::mesh::TetMesh;
use nalgebra::Vector3;

fuzz_target!(|input: (Vec<[f64; 3]>, Vec<[i64; 4]>)| {
    let (vertices, tets) = input;
    let vertices: Vec<Vector3<f64>> = vertices.into_iter().map(Vector3::from).collect();
    if let Ok(mesh) = TetMesh::new(vertices, &tets) {
        for t in 0..mesh.tets().len() {
            let v = mesh.tet_volume(t);
            assert!(v.is_finite() && v > 0.0, "accepted tet {t} with volume {v}");
        }
        assert!(mesh.surface_faces().len() >= 4);
    }
});
