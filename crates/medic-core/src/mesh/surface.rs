//! Boundary surface of a tet mesh: the triangles used by exactly one tet, oriented outward.
use std::collections::HashMap;

use super::MeshError;

/// The four faces of a positively oriented tet (a, b, c, d), each counter-clockwise seen from
/// outside, listed opposite d, c, b, a.
const OUTWARD_FACES: [[usize; 3]; 4] = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];

/// Outward boundary triangles in a deterministic order (tet order, then face order).
pub(super) fn extract_surface(tets: &[[usize; 4]]) -> Result<Vec<[usize; 3]>, MeshError> {
    let mut uses: HashMap<[usize; 3], u8> = HashMap::with_capacity(tets.len() * 4);
    for (t, tet) in tets.iter().enumerate() {
        for face in OUTWARD_FACES {
            let key = sorted_face(tet, face);
            let count = uses.entry(key).or_insert(0);
            *count += 1;
            if *count > 2 {
                let [a, b, c] = key;
                return Err(MeshError::NonManifoldFace { tet: t, a, b, c });
            }
        }
    }
    Ok(tets
        .iter()
        .flat_map(|tet| OUTWARD_FACES.map(|f| (f, tet)))
        .filter(|(face, tet)| uses[&sorted_face(tet, *face)] == 1)
        .map(|(face, tet)| face.map(|local| tet[local]))
        .collect())
}

fn sorted_face(tet: &[usize; 4], face: [usize; 3]) -> [usize; 3] {
    let mut key = face.map(|local| tet[local]);
    key.sort_unstable();
    key
}
