//! Chamfer correspondences at a state: each fixed sample on a visible face to its nearest cloud
//! point or surfel (KD-tree), and each cloud point to its closest point on the visible surface
//! (BVH), turned into soft attachments.
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;
use parry3d_f64::math::Vector;
use parry3d_f64::query::PointQueryWithLocation;
use parry3d_f64::shape::TriMesh;
use rayon::prelude::*;

use super::surfels::Surfels;
use super::{PointCloudObservation, RegistrationError};
use crate::dynamics::constraints::{Attachment, Attachments, Disc};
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

/// A KD-tree over the cloud, and its surfels if asked for, built once per observation.
pub struct CloudIndex {
    tree: ImmutableKdTree<f64, 3>,
    points: Vec<Vector3<f64>>,
    surfels: Option<Surfels>,
}

impl CloudIndex {
    /// Indexes `points` (m), fitting a surfel to each if `surfels`; `None` when there are
    /// none.
    pub fn new(points: &[Vector3<f64>], surfels: bool) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let coordinates: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::new_from_slice(&coordinates);
        let surfels = surfels.then(|| Surfels::fit(&tree, points));
        Some(Self {
            tree,
            points: points.to_vec(),
            surfels,
        })
    }

    /// The surfel of cloud point `j`, if surfels were fitted and it has one.
    fn surfel(&self, j: usize) -> Option<Disc> {
        self.surfels.as_ref().and_then(|s| s.disc(j))
    }

    /// What `query` is pulled onto: the cloud point nearest it, or with surfels the centre and
    /// disc of the surfel nearest it.
    pub fn nearest(&self, query: &Vector3<f64>) -> (Vector3<f64>, Option<Disc>) {
        let hit = self
            .tree
            .nearest_one::<SquaredEuclidean>(&[query.x, query.y, query.z]);
        let nearest = hit.item as usize;
        match &self.surfels {
            None => (self.points[nearest], None),
            Some(surfels) => {
                let j = surfels.nearest(
                    &self.tree,
                    &self.points,
                    query,
                    (nearest, hit.distance.sqrt()),
                );
                (self.points[j], surfels.disc(j))
            }
        }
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
/// Model samples are pulled onto the nearest cloud point or surfel. Cloud points are paired with
/// material points on the visible surface: with surfels, each point's surfel pulls the material
/// point, and `held[j]` (one per cloud point, `None` at first) keeps cloud point j's material
/// point from the last call where that one lies closer to the surfel than the point's
/// projection does; so every re-pairing lowers the energy, as nearest points do without
/// surfels.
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
    held: &mut [Option<SurfacePoint>],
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
    let close = |gap: f64| observation.max_distance.is_none_or(|d| gap <= d);
    let material_point = |(f, barycentric): SurfacePoint| -> Vector3<f64> {
        (0..3).map(|i| x[visible[f][i]] * barycentric[i]).sum()
    };
    // Queries in parallel, collected in input order (the same terms for any thread count);
    // the visible surface's BVH (one thread) is built meanwhile.
    // Each pair: (index into `visible`, barycentric coordinates, target, its disc if any).
    let (model_to_cloud, surface) = rayon::join(
        || -> Vec<Pair> {
            (0..visible.len())
                .into_par_iter()
                .with_min_len(QUERIES_PER_TASK / FACE_SAMPLES.len())
                .flat_map_iter(|f| {
                    FACE_SAMPLES.into_iter().filter_map(move |barycentric| {
                        let sample = material_point((f, barycentric));
                        let (target, disc) = index.nearest(&sample);
                        let gap = disc.map_or(sample - target, |d| d.offset(&target, &sample));
                        close(gap.norm()).then_some((f, barycentric, target, disc))
                    })
                })
                .collect()
        },
        || visible_surface(x, &visible),
    );
    let cloud_to_model: Vec<Pair> = index
        .points
        .par_iter()
        .zip(held.par_iter_mut())
        .enumerate()
        .with_min_len(QUERIES_PER_TASK)
        .filter_map(|(j, (q, held))| {
            let (_, (triangle, location)) =
                surface.project_local_point_and_get_location(Vector::new(q.x, q.y, q.z), false);
            let mut pair = (triangle as usize, location.barycentric_coordinates()?);
            let disc = index.surfel(j);
            let gap = |pair| {
                let point = material_point(pair);
                disc.map_or(point - q, |d| d.offset(q, &point)).norm()
            };
            if let Some(previous) = *held {
                if disc.is_some() && gap(previous) < gap(pair) {
                    pair = previous;
                }
            }
            *held = Some(pair);
            close(gap(pair)).then_some((pair.0, pair.1, *q, disc))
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
        for (f, barycentric, target, disc) in pairs {
            terms.push(Attachment {
                vertices: visible[f],
                barycentric,
                target,
                disc,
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

/// A material point on the visible surface: index into the visible faces, barycentric
/// coordinates.
pub type SurfacePoint = (usize, [f64; 3]);

/// A Chamfer pair: index into the visible faces, barycentric coordinates of the material point,
/// the target (m), and the disc around it if the target is a surfel.
type Pair = (usize, [f64; 3], Vector3<f64>, Option<Disc>);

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Barycentric coordinates of `p` on `face` at `x` (from the x, y coordinates).
    fn barycentric_of(x: &[Vector3<f64>], face: [usize; 3], p: Vector3<f64>) -> [f64; 3] {
        let [a, b, c] = face.map(|v| x[v]);
        let m = nalgebra::Matrix2::new(a.x - c.x, b.x - c.x, a.y - c.y, b.y - c.y);
        let l = m.try_inverse().unwrap() * nalgebra::Vector2::new(p.x - c.x, p.y - c.y);
        [l.x, l.y, 1.0 - l.x - l.y]
    }

    #[test]
    fn a_cloud_point_keeps_its_material_point_where_that_lies_closer_to_its_surfel() {
        // One tet whose top face (z = 0) is visible; a 5 × 5 cloud of spacing 1.5 mm on the
        // plane through q = (0, 0, 1 mm) with normal (1, 0, 1)/√2. q projects on the face at
        // the origin, 0.71 mm from q's disc; (1 mm, 0, 0) lies on the disc, (−3 mm, 0, 0)
        // 2.8 mm from it.
        let x = vec![
            Vector3::new(-5e-3, -5e-3, 0.0),
            Vector3::new(5e-3, -5e-3, 0.0),
            Vector3::new(0.0, 5e-3, 0.0),
            Vector3::new(0.0, 0.0, -5e-3),
        ];
        let mesh = TetMesh::new(x.clone(), &[[0, 1, 2, 3]]).unwrap();
        let top = mesh
            .surface_faces()
            .iter()
            .position(|f| f.iter().all(|&v| x[v].z == 0.0))
            .unwrap();
        let visible: Vec<bool> = (0..mesh.surface_faces().len()).map(|f| f == top).collect();
        let face = mesh.surface_faces()[top];
        let (along, across) = (Vector3::new(1.0, 0.0, -1.0).normalize(), Vector3::y());
        let q = Vector3::new(0.0, 0.0, 1e-3);
        let cloud: Vec<Vector3<f64>> = (0..25)
            .map(|k| {
                q + (along * (k % 5) as f64 + across * (k / 5) as f64 - (along + across) * 2.0)
                    * 1.5e-3
            })
            .collect();
        let centre = 12;
        assert_eq!(cloud[centre], q);
        let observation =
            PointCloudObservation::new(cloud.clone(), visible, 1.0, None, 10, true).unwrap();
        let index = CloudIndex::new(&cloud, true).unwrap();
        let disc = index.surfel(centre).unwrap();
        let gap = |p: Vector3<f64>| disc.offset(&q, &p).norm();
        let paired = |held: &mut Vec<Option<SurfacePoint>>| {
            let (terms, counts) =
                chamfer_attachments(&mesh, &x, &observation, &index, 1.0, held).unwrap();
            terms.terms()[counts.model_to_cloud + centre].barycentric
        };
        let projection = barycentric_of(&x, face, Vector3::zeros());
        let on_disc = barycentric_of(&x, face, Vector3::new(1e-3, 0.0, 0.0));
        let far = barycentric_of(&x, face, Vector3::new(-3e-3, 0.0, 0.0));
        assert!(gap(Vector3::new(1e-3, 0.0, 0.0)) <= 1e-15 && gap(Vector3::zeros()) > 0.7e-3);
        let close = |a: [f64; 3], b: [f64; 3]| (0..3).all(|i| (a[i] - b[i]).abs() <= 1e-12);
        let mut held = vec![None; cloud.len()];
        assert!(close(paired(&mut held), projection));
        held[centre] = Some((0, on_disc));
        assert!(close(paired(&mut held), on_disc) && held[centre] == Some((0, on_disc)));
        held[centre] = Some((0, far));
        assert!(close(paired(&mut held), projection));
    }
}
