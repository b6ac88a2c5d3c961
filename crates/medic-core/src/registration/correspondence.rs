//! Chamfer correspondences at a state: each fixed sample on a visible face to its nearest cloud
//! point (KD-tree), and each cloud point to its closest point on the visible surface (BVH),
//! turned into soft attachments.
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;
use parry3d_f64::math::Vector;
use parry3d_f64::query::PointQueryWithLocation;
use parry3d_f64::shape::TriMesh;
use rayon::prelude::*;

use super::{PointCloudObservation, RegistrationError};
use crate::dynamics::constraints::{Attachment, Attachments};
use crate::mesh::TetMesh;

/// Barycentric coordinates of the model samples on each visible face: the centroid and the
/// centroids of the three corner sub-triangles.
pub const FACE_SAMPLES: [[f64; 3]; 4] = [
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
    [2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0],
    [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0],
    [1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0],
];

/// The fewest nearest-point queries per rayon task (each takes about a microsecond).
const QUERIES_PER_TASK: usize = 256;

/// A KD-tree over the cloud, built once per observation.
pub struct CloudIndex {
    tree: ImmutableKdTree<f64, 3>,
    points: Vec<Vector3<f64>>,
}

impl CloudIndex {
    /// Indexes `points` (m); `None` when there are none.
    pub fn new(points: &[Vector3<f64>]) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let coordinates: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        Some(Self {
            tree: ImmutableKdTree::new_from_slice(&coordinates),
            points: points.to_vec(),
        })
    }

    /// The cloud point nearest `query`.
    pub fn nearest(&self, query: &Vector3<f64>) -> Vector3<f64> {
        let hit = self
            .tree
            .nearest_one::<SquaredEuclidean>(&[query.x, query.y, query.z]);
        self.points[hit.item as usize]
    }
}

/// How many pairs each direction produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ChamferCounts {
    /// Model sample → nearest cloud point.
    pub model_to_cloud: usize,
    /// Cloud point → closest visible-surface point.
    pub cloud_to_model: usize,
}

/// The Chamfer terms at state `x` as attachments. `sample_stiffness` (N/m) is the stiffness per
/// model sample; each direction's terms share `samples × sample_stiffness` equally.
///
/// # Errors
/// [`RegistrationError::InvalidMask`] when the visibility mask does not have one entry per
/// surface face.
pub fn chamfer_attachments(
    mesh: &TetMesh,
    x: &[Vector3<f64>],
    observation: &PointCloudObservation,
    index: &CloudIndex,
    sample_stiffness: f64,
) -> Result<(Attachments, ChamferCounts), RegistrationError> {
    let faces = mesh.surface_faces();
    if observation.visible.len() != faces.len() {
        return Err(RegistrationError::InvalidMask(format!(
            "visible has {} entries, the surface has {} faces",
            observation.visible.len(),
            faces.len()
        )));
    }
    let visible: Vec<[usize; 3]> = faces
        .iter()
        .zip(&observation.visible)
        .filter(|(_, &v)| v)
        .map(|(f, _)| *f)
        .collect();
    if visible.is_empty() {
        return Ok((Attachments::default(), ChamferCounts::default()));
    }
    let close = |a: &Vector3<f64>, b: &Vector3<f64>| {
        observation.max_distance.is_none_or(|d| (a - b).norm() <= d)
    };
    // Queries in parallel, collected in input order (the same terms for any thread count);
    // the visible surface's BVH (one thread) is built meanwhile.
    // Each pair: (index into `visible`, barycentric coordinates, target).
    let (model_to_cloud, surface) = rayon::join(
        || -> Vec<(usize, [f64; 3], Vector3<f64>)> {
            visible
                .par_iter()
                .enumerate()
                .with_min_len(QUERIES_PER_TASK / FACE_SAMPLES.len())
                .flat_map_iter(|(f, face)| {
                    FACE_SAMPLES.into_iter().filter_map(move |barycentric| {
                        let sample: Vector3<f64> =
                            (0..3).map(|i| x[face[i]] * barycentric[i]).sum();
                        let target = index.nearest(&sample);
                        close(&sample, &target).then_some((f, barycentric, target))
                    })
                })
                .collect()
        },
        || visible_surface(x, &visible),
    );
    let cloud_to_model: Vec<(usize, [f64; 3], Vector3<f64>)> = index
        .points
        .par_iter()
        .with_min_len(QUERIES_PER_TASK)
        .filter_map(|q| {
            let (projection, (triangle, location)) =
                surface.project_local_point_and_get_location(Vector::new(q.x, q.y, q.z), false);
            let point = Vector3::new(projection.point.x, projection.point.y, projection.point.z);
            let barycentric = location.barycentric_coordinates()?;
            close(&point, q).then_some((triangle as usize, barycentric, *q))
        })
        .collect();
    let samples = (visible.len() * FACE_SAMPLES.len()) as f64;
    let counts = ChamferCounts {
        model_to_cloud: model_to_cloud.len(),
        cloud_to_model: cloud_to_model.len(),
    };
    let n_terms = counts.model_to_cloud + counts.cloud_to_model;
    let (mut terms, mut face_of) = (Vec::with_capacity(n_terms), Vec::with_capacity(n_terms));
    for pairs in [model_to_cloud, cloud_to_model] {
        let stiffness = sample_stiffness * samples / pairs.len().max(1) as f64;
        for (f, barycentric, target) in pairs {
            terms.push(Attachment {
                vertices: visible[f],
                barycentric,
                target,
                stiffness,
            });
            face_of.push(f);
        }
    }
    Ok((
        Attachments::with_faces(terms, &face_of, visible.len()),
        counts,
    ))
}

/// The visible faces at state `x` as a parry triangle mesh (its triangle i is `visible[i]`).
fn visible_surface(x: &[Vector3<f64>], visible: &[[usize; 3]]) -> TriMesh {
    let vertices: Vec<Vector> = visible
        .iter()
        .flat_map(|f| f.iter().map(|&v| Vector::new(x[v].x, x[v].y, x[v].z)))
        .collect();
    let indices: Vec<[u32; 3]> = (0..visible.len() as u32)
        .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
        .collect();
    TriMesh::new(vertices, indices).expect("a non-empty triangle list")
}
