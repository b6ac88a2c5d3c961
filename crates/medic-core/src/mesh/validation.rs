//! Checks on user-supplied vertices and tets; reorients inverted tets.
use std::collections::HashMap;

use nalgebra::Vector3;

use super::tet_mesh::tet_signed_volume;
use super::MeshError;

/// A tet whose |volume| is below this fraction of a regular tet with its mean edge length is
/// degenerate (a sliver that would make the elastic model singular).
pub const MIN_RELATIVE_VOLUME: f64 = 1e-6;

/// Validates the input and returns positively oriented tets plus the indices that were flipped.
pub(super) fn validate(
    vertices: &[Vector3<f64>],
    tets: &[[i64; 4]],
) -> Result<(Vec<[usize; 4]>, Vec<usize>), MeshError> {
    if vertices.is_empty() {
        return Err(MeshError::Empty { what: "vertices" });
    }
    if tets.is_empty() {
        return Err(MeshError::Empty { what: "tets" });
    }
    if let Some(vertex) = vertices
        .iter()
        .position(|v| !v.iter().all(|c| c.is_finite()))
    {
        return Err(MeshError::NonFinite { vertex });
    }
    let n = vertices.len();
    let mut oriented = Vec::with_capacity(tets.len());
    let mut reoriented = Vec::new();
    let mut seen: HashMap<[usize; 4], usize> = HashMap::with_capacity(tets.len());
    for (t, tet) in tets.iter().enumerate() {
        let mut ids = [0usize; 4];
        for (slot, &index) in ids.iter_mut().zip(tet) {
            if index < 0 || index as u64 >= n as u64 {
                return Err(MeshError::IndexOutOfRange {
                    tet: t,
                    index,
                    n_vertices: n,
                });
            }
            *slot = index as usize;
        }
        let [a, b, c, d] = ids;
        let volume = tet_signed_volume(&vertices[a], &vertices[b], &vertices[c], &vertices[d]);
        let relative = volume.abs() / regular_tet_volume(vertices, &ids);
        // A repeated index gives volume exactly 0, so it is caught here too (NaN cannot occur:
        // coordinates are finite and a repeated vertex still has a positive mean edge).
        if relative.is_nan() || relative < MIN_RELATIVE_VOLUME {
            return Err(MeshError::DegenerateTet {
                tet: t,
                volume,
                relative,
                min_relative: MIN_RELATIVE_VOLUME,
            });
        }
        let mut key = ids;
        key.sort_unstable();
        if let Some(&first) = seen.get(&key) {
            return Err(MeshError::DuplicateTet { tet: t, first });
        }
        seen.insert(key, t);
        if volume < 0.0 {
            ids.swap(2, 3);
            reoriented.push(t);
        }
        oriented.push(ids);
    }
    let mut used = vec![false; n];
    for tet in &oriented {
        for &v in tet {
            used[v] = true;
        }
    }
    if let Some(vertex) = used.iter().position(|&u| !u) {
        return Err(MeshError::UnreferencedVertex { vertex });
    }
    Ok((oriented, reoriented))
}

/// Volume of a regular tet whose edge is the mean edge length of `ids` (0 if all coincide).
fn regular_tet_volume(vertices: &[Vector3<f64>], ids: &[usize; 4]) -> f64 {
    let pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let mean: f64 = pairs
        .iter()
        .map(|&(i, j)| (vertices[ids[i]] - vertices[ids[j]]).norm())
        .sum::<f64>()
        / 6.0;
    mean.powi(3) / (6.0 * std::f64::consts::SQRT_2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 1.0, 1.0),
        ]
    }

    #[test]
    fn reports_first_bad_index() {
        let err = validate(&points(), &[[0, 1, 2, 3], [1, 2, 3, 7]]).unwrap_err();
        assert_eq!(
            err,
            MeshError::IndexOutOfRange {
                tet: 1,
                index: 7,
                n_vertices: 5
            }
        );
        let err = validate(&points(), &[[0, 1, -1, 3]]).unwrap_err();
        assert!(matches!(err, MeshError::IndexOutOfRange { index: -1, .. }));
    }

    #[test]
    fn flat_and_repeated_tets_are_degenerate() {
        let mut x = points();
        x[3] = Vector3::new(0.5, 0.5, 1e-9);
        let err = validate(&x, &[[0, 1, 2, 3], [1, 2, 3, 4]]).unwrap_err();
        assert!(matches!(err, MeshError::DegenerateTet { tet: 0, .. }));
        let err = validate(&points(), &[[0, 1, 1, 3]]).unwrap_err();
        assert!(matches!(err, MeshError::DegenerateTet { tet: 0, .. }));
    }

    #[test]
    fn duplicates_unreferenced_and_nan() {
        let err = validate(&points(), &[[0, 1, 2, 3], [3, 2, 1, 0]]).unwrap_err();
        assert_eq!(err, MeshError::DuplicateTet { tet: 1, first: 0 });
        let err = validate(&points(), &[[0, 1, 2, 3]]).unwrap_err();
        assert_eq!(err, MeshError::UnreferencedVertex { vertex: 4 });
        let mut x = points();
        x[2].y = f64::NAN;
        let err = validate(&x, &[[0, 1, 2, 3], [1, 2, 3, 4]]).unwrap_err();
        assert_eq!(err, MeshError::NonFinite { vertex: 2 });
    }
}
