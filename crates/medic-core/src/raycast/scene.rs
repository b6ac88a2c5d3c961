//! `RaycastScene`: a parry3d BVH over the deformed surface triangles of a tet mesh, kept up to
//! date as the tissue moves (refit, or a rebuild when the refitted tree has degraded), and the
//! first-hit ray query everything else is built on.
//!
//! The triangle test is the watertight one of Woop, Benthin and Wald (JCGT 2013) in f64: a ray
//! through a shared edge or vertex hits at least one of the faces that share it, never none.
//! Hits are ordered by (t, face id), and BVH leaves are inflated by a tiny margin so that the
//! best-first traversal never prunes a tie; the answer therefore does not depend on the tree's
//! shape, so a refitted scene and a fresh one give identical hits.
use std::cell::Cell;

use nalgebra::Vector3;
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::Vector as V3;
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy, BvhNode, BvhWorkspace, TraversalAction};

use super::RaycastError;
use crate::mesh::TetMesh;

/// Default `rebuild_ratio`: rebuild when the refitted tree's cost (summed node surface area
/// relative to the root's) exceeds this multiple of its cost when it was built.
pub const DEFAULT_REBUILD_RATIO: f64 = 1.5;

/// Leaf inflation relative to the scene's bounding-box diagonal: far above the rounding of the
/// triangle test (≈1e-16 relative), far below any geometric scale.
const LEAF_MARGIN: f64 = 1e-9;

/// What [`RaycastScene::update`] did to the BVH.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdateKind {
    /// The tree was built from scratch (construction, or a refit that degraded the tree).
    Rebuild,
    /// The tree kept its topology; node boxes were refitted to the new triangles.
    Refit,
}

impl UpdateKind {
    /// "rebuild" or "refit".
    pub fn name(self) -> &'static str {
        match self {
            UpdateKind::Rebuild => "rebuild",
            UpdateKind::Refit => "refit",
        }
    }
}

/// The first surface hit along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Index into the mesh's `surface_faces`.
    pub face: usize,
    /// Ray parameter of the hit: distance / |direction| (for a [`super::CameraRay`], the depth
    /// in metres).
    pub t: f64,
    /// Barycentric weights of the face's three vertices (in `surface_faces` order), ≥ 0, sum 1.
    pub barycentric: [f64; 3],
}

/// A ray with its watertight-test set-up precomputed (permuted axes and shear).
#[derive(Clone, Copy)]
pub(super) struct PreparedRay {
    origin: V3,
    inv_direction: V3,
    axes: [usize; 3],
    shear: [f64; 3],
}

impl PreparedRay {
    pub(super) fn new(origin: V3, direction: V3) -> Self {
        let a = direction.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        if direction[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let dz = direction[kz];
        Self {
            origin,
            inv_direction: V3::ONE / direction,
            axes: [kx, ky, kz],
            shear: [direction[kx] / dz, direction[ky] / dz, 1.0 / dz],
        }
    }

    /// Entry parameter of the ray into `node`'s box, or `f64::MAX` when it misses the box or
    /// enters it beyond `max_t`.
    #[inline]
    fn enter(&self, node: &BvhNode, max_t: f64) -> f64 {
        let t1 = (node.mins() - self.origin) * self.inv_direction;
        let t2 = (node.maxs() - self.origin) * self.inv_direction;
        // NaN (0 · ∞ for an axis-parallel ray on a slab plane) is discarded by min/max, which
        // keeps such rays inside the slab: conservative, never a missed leaf.
        let near = t1.min(t2).max_element().max(0.0);
        let far = t1.max(t2).min_element().min(max_t);
        if near <= far {
            near
        } else {
            f64::MAX
        }
    }

    /// Watertight ray/triangle test: `(t, barycentric)` for a hit with t > 0, either side.
    #[inline]
    fn triangle(&self, tri: &[V3; 3]) -> Option<(f64, [f64; 3])> {
        let [kx, ky, kz] = self.axes;
        let [sx, sy, sz] = self.shear;
        let a = tri[0] - self.origin;
        let b = tri[1] - self.origin;
        let c = tri[2] - self.origin;
        let (ax, ay) = (a[kx] - sx * a[kz], a[ky] - sy * a[kz]);
        let (bx, by) = (b[kx] - sx * b[kz], b[ky] - sy * b[kz]);
        let (cx, cy) = (c[kx] - sx * c[kz], c[ky] - sy * c[kz]);
        let u = cx * by - cy * bx;
        let v = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let t = (u * sz * a[kz] + v * sz * b[kz] + w * sz * c[kz]) / det;
        (t > 0.0 && t.is_finite()).then(|| (t, [u / det, v / det, w / det]))
    }
}

/// The deformed surface of a tet mesh under a BVH, for first-hit ray queries.
#[derive(Clone)]
pub struct RaycastScene {
    faces: Vec<[usize; 3]>,
    rest: Vec<Vector3<f64>>,
    positions: Vec<Vector3<f64>>,
    triangles: Vec<[V3; 3]>,
    normals: Vec<Vector3<f64>>,
    bvh: Bvh,
    workspace: BvhWorkspace,
    build_cost: f64,
    rebuild_ratio: f64,
    last_update: UpdateKind,
    rebuilds: usize,
    refits: usize,
}

impl std::fmt::Debug for RaycastScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RaycastScene")
            .field("n_faces", &self.faces.len())
            .field("n_vertices", &self.positions.len())
            .field("last_update", &self.last_update)
            .field("rebuilds", &self.rebuilds)
            .field("refits", &self.refits)
            .finish()
    }
}

impl RaycastScene {
    /// A scene over `mesh`'s surface at its rest positions.
    pub fn new(mesh: &TetMesh) -> Self {
        Self::at(mesh, mesh.vertices().to_vec())
    }

    /// A scene over `mesh`'s surface at state `x` (N×3, m).
    ///
    /// # Errors
    /// [`RaycastError::InvalidState`] when `x` has the wrong length or a non-finite coordinate.
    pub fn with_state(mesh: &TetMesh, x: &[Vector3<f64>]) -> Result<Self, RaycastError> {
        check_state(x, mesh.n_vertices())?;
        Ok(Self::at(mesh, x.to_vec()))
    }

    fn at(mesh: &TetMesh, positions: Vec<Vector3<f64>>) -> Self {
        let faces = mesh.surface_faces().to_vec();
        let mut scene = Self {
            triangles: Vec::with_capacity(faces.len()),
            normals: Vec::with_capacity(faces.len()),
            faces,
            rest: mesh.vertices().to_vec(),
            positions,
            bvh: Bvh::new(),
            workspace: BvhWorkspace::default(),
            build_cost: 0.0,
            rebuild_ratio: DEFAULT_REBUILD_RATIO,
            last_update: UpdateKind::Rebuild,
            rebuilds: 0,
            refits: 0,
        };
        scene.load_triangles();
        scene.rebuild();
        scene
    }

    /// Sets the threshold of [`RaycastScene::update`]'s rebuild decision (> 1; `f64::INFINITY`
    /// never rebuilds).
    ///
    /// # Errors
    /// [`RaycastError::InvalidArgument`] unless `ratio > 1` (NaN rejected).
    pub fn set_rebuild_ratio(&mut self, ratio: f64) -> Result<(), RaycastError> {
        if ratio.is_nan() || ratio <= 1.0 {
            return Err(RaycastError::InvalidArgument(format!(
                "rebuild_ratio must be > 1, got {ratio}"
            )));
        }
        self.rebuild_ratio = ratio;
        Ok(())
    }

    /// The rebuild threshold (see [`DEFAULT_REBUILD_RATIO`]).
    pub fn rebuild_ratio(&self) -> f64 {
        self.rebuild_ratio
    }

    /// Moves the surface to state `x` (N×3, m): refits the BVH, or rebuilds it when the refitted
    /// tree's cost exceeds `rebuild_ratio` × its cost at the last build. Hits afterwards are
    /// identical to those of a fresh scene at `x` either way.
    ///
    /// # Errors
    /// [`RaycastError::InvalidState`] when `x` has the wrong length or a non-finite coordinate;
    /// the scene is then unchanged.
    pub fn update(&mut self, x: &[Vector3<f64>]) -> Result<UpdateKind, RaycastError> {
        check_state(x, self.positions.len())?;
        self.positions.copy_from_slice(x);
        self.load_triangles();
        let margin = self.margin();
        for (i, tri) in self.triangles.iter().enumerate() {
            let _ = self
                .bvh
                .update_partially_if_present(leaf_box(tri, margin), i as u32, 0.0);
        }
        self.bvh.refit(&mut self.workspace);
        if tree_cost(&self.bvh) > self.rebuild_ratio * self.build_cost {
            self.rebuild();
        } else {
            self.last_update = UpdateKind::Refit;
            self.refits += 1;
        }
        Ok(self.last_update)
    }

    /// Rebuilds the BVH from scratch at the current state.
    pub fn rebuild(&mut self) {
        let margin = self.margin();
        let leaves: Vec<Aabb> = self
            .triangles
            .iter()
            .map(|tri| leaf_box(tri, margin))
            .collect();
        // Binned SAH: on the phantoms its trees cast faster than PLOC's (≈25 vs ≈32 ms per
        // serial 640×480 frame of the 5 mm groove phantom) and build in well under a millisecond.
        self.bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &leaves);
        self.build_cost = tree_cost(&self.bvh);
        self.last_update = UpdateKind::Rebuild;
        self.rebuilds += 1;
    }

    /// What the last update (or construction) did.
    pub fn last_update(&self) -> UpdateKind {
        self.last_update
    }

    /// Number of full builds so far (construction included).
    pub fn rebuild_count(&self) -> usize {
        self.rebuilds
    }

    /// Number of refits so far.
    pub fn refit_count(&self) -> usize {
        self.refits
    }

    /// The surface triangles (indices into the vertices), outward (counter-clockwise from
    /// outside): the mesh's `surface_faces`, whose order face ids refer to.
    pub fn faces(&self) -> &[[usize; 3]] {
        &self.faces
    }

    /// Number of surface faces.
    pub fn n_faces(&self) -> usize {
        self.faces.len()
    }

    /// Number of mesh vertices (the length a state `x` must have).
    pub fn n_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Current positions (m, world frame).
    pub fn positions(&self) -> &[Vector3<f64>] {
        &self.positions
    }

    /// Rest positions (m): the material coordinates the texture is painted in.
    pub fn rest_positions(&self) -> &[Vector3<f64>] {
        &self.rest
    }

    /// Outward unit normal of face `face` at the current state (world frame).
    pub fn normal(&self, face: usize) -> Vector3<f64> {
        self.normals[face]
    }

    /// World point (m) at barycentric weights `b` on face `face` at the current state.
    pub fn point(&self, face: usize, b: &[f64; 3]) -> Vector3<f64> {
        let f = self.faces[face];
        self.positions[f[0]] * b[0] + self.positions[f[1]] * b[1] + self.positions[f[2]] * b[2]
    }

    /// Material (rest) point (m) at barycentric weights `b` on face `face`.
    pub fn material_point(&self, face: usize, b: &[f64; 3]) -> Vector3<f64> {
        let f = self.faces[face];
        self.rest[f[0]] * b[0] + self.rest[f[1]] * b[1] + self.rest[f[2]] * b[2]
    }

    /// The first surface hit of the ray `origin + t·direction`, t > 0 (world frame, m), front or
    /// back face; ties in t go to the lower face id.
    pub fn cast(&self, origin: &Vector3<f64>, direction: &Vector3<f64>) -> Option<Hit> {
        let ray = PreparedRay::new(to_v3(origin), to_v3(direction));
        self.cast_prepared(&ray, f64::MAX)
    }

    /// [`RaycastScene::cast`] for a prepared ray, hits with t < `max_t` only.
    pub(super) fn cast_prepared(&self, ray: &PreparedRay, max_t: f64) -> Option<Hit> {
        // (t, face, barycentric) of the best hit so far, ordered by (t, face).
        let best: Cell<Option<(f64, u32, [f64; 3])>> = Cell::new(None);
        let _ = self.bvh.find_best(
            max_t,
            |node: &BvhNode, best_t| ray.enter(node, best_t),
            |leaf, _| {
                let (t, b) = ray.triangle(&self.triangles[leaf as usize])?;
                if t >= max_t {
                    return None;
                }
                let better = match best.get() {
                    None => true,
                    Some((bt, bf, _)) => t < bt || (t == bt && leaf < bf),
                };
                if better {
                    best.set(Some((t, leaf, b)));
                }
                Some(t)
            },
        );
        best.get().map(|(t, face, barycentric)| Hit {
            face: face as usize,
            t,
            barycentric,
        })
    }

    fn load_triangles(&mut self) {
        self.triangles.clear();
        self.normals.clear();
        for f in &self.faces {
            let [a, b, c] = f.map(|v| self.positions[v]);
            self.triangles.push([to_v3(&a), to_v3(&b), to_v3(&c)]);
            let n = (b - a).cross(&(c - a));
            let norm = n.norm();
            self.normals.push(if norm > 0.0 {
                n / norm
            } else {
                Vector3::zeros()
            });
        }
    }

    fn margin(&self) -> f64 {
        let mut lo = V3::splat(f64::MAX);
        let mut hi = V3::splat(f64::MIN);
        for tri in &self.triangles {
            for p in tri {
                lo = lo.min(*p);
                hi = hi.max(*p);
            }
        }
        LEAF_MARGIN * (hi - lo).length().max(f64::MIN_POSITIVE)
    }
}

fn check_state(x: &[Vector3<f64>], n_vertices: usize) -> Result<(), RaycastError> {
    if x.len() != n_vertices {
        return Err(RaycastError::InvalidState(format!(
            "x has {} vertices, the mesh has {n_vertices}",
            x.len()
        )));
    }
    if let Some(v) = x.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(RaycastError::InvalidState(format!(
            "x row {v} has a non-finite coordinate"
        )));
    }
    Ok(())
}

fn to_v3(v: &Vector3<f64>) -> V3 {
    V3::new(v.x, v.y, v.z)
}

fn leaf_box(tri: &[V3; 3], margin: f64) -> Aabb {
    let lo = tri[0].min(tri[1]).min(tri[2]);
    let hi = tri[0].max(tri[1]).max(tri[2]);
    Aabb::new(lo - V3::splat(margin), hi + V3::splat(margin))
}

/// Summed surface area of the internal nodes relative to the root's: the ray-cast cost of the
/// tree under the surface-area heuristic, up to constants.
fn tree_cost(bvh: &Bvh) -> f64 {
    let area = |mins: V3, maxs: V3| {
        let e = maxs - mins;
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    };
    let root = bvh.root_aabb();
    let root_area = area(root.mins, root.maxs);
    let mut total = 0.0;
    bvh.traverse(|node: &BvhNode| {
        if !node.is_leaf() {
            total += area(node.mins(), node.maxs());
        }
        TraversalAction::Continue
    });
    if root_area > 0.0 {
        total / root_area
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn triangle_test_reports_barycentric_and_t() {
        let tri = [
            V3::new(0.0, 0.0, 0.0),
            V3::new(1.0, 0.0, 0.0),
            V3::new(0.0, 1.0, 0.0),
        ];
        let ray = PreparedRay::new(V3::new(0.2, 0.3, 2.0), V3::new(0.0, 0.0, -0.5));
        let (t, b) = ray.triangle(&tri).unwrap();
        assert_relative_eq!(t, 4.0, epsilon = 1e-15);
        assert_relative_eq!(b[0], 0.5, epsilon = 1e-15);
        assert_relative_eq!(b[1], 0.2, epsilon = 1e-15);
        assert_relative_eq!(b[2], 0.3, epsilon = 1e-15);
        // From below (back face) it hits too; behind the origin it does not.
        let below = PreparedRay::new(V3::new(0.2, 0.3, -1.0), V3::new(0.0, 0.0, 1.0));
        assert!(below.triangle(&tri).is_some());
        let away = PreparedRay::new(V3::new(0.2, 0.3, 2.0), V3::new(0.0, 0.0, 1.0));
        assert!(away.triangle(&tri).is_none());
    }

    #[test]
    fn shared_edge_is_watertight() {
        // Two triangles sharing the diagonal x = y; rays exactly on it hit one of them.
        let lower = [
            V3::new(0.0, 0.0, 0.0),
            V3::new(1.0, 0.0, 0.0),
            V3::new(1.0, 1.0, 0.0),
        ];
        let upper = [
            V3::new(0.0, 0.0, 0.0),
            V3::new(1.0, 1.0, 0.0),
            V3::new(0.0, 1.0, 0.0),
        ];
        for k in 1..100 {
            let s = k as f64 / 100.0;
            let ray = PreparedRay::new(V3::new(s, s, 1.0), V3::new(0.0, 0.0, -1.0));
            assert!(ray.triangle(&lower).is_some() || ray.triangle(&upper).is_some());
        }
    }
}
