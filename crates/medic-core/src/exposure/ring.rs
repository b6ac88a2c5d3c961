//! Plane cross-sections of the boundary surface and the ring walk of DESIGN.md §4 "Feature
//! points" (paper §IV-A, Eq. 5): the surface is cut with the plane through c = D(k) normal to d;
//! on that contour the walk goes from the point nearest c both ways to the first point at
//! distance r from c.
//!
//! Degenerate planes (through vertices, along edges, containing faces) are handled by
//! simulation of simplicity: a vertex with signed distance s ≥ 0 counts as being on the positive
//! side. Every triangle then has zero or two crossing edges, each crossing edge is shared by
//! exactly two faces of a closed manifold surface, and the contour is a set of closed loops. A
//! vertex lying on the plane shows up as crossings at parameter t = 0 of its edges to negative
//! neighbours (zero-length segments), an edge lying on the plane as the segment of the face on
//! its negative side: the geometry is the exact cross-section.
use std::collections::HashMap;
use std::fmt;

use nalgebra::Vector3;

use super::material_point::face_normal;
use super::MaterialPoint;
use crate::mesh::TetMesh;

/// Why a ring found no pair of feature points (the pair is masked with this reason).
#[derive(Debug, Clone, PartialEq)]
pub enum RingMiss {
    /// The plane does not cut the surface.
    NoCrossSection,
    /// The contour point nearest the centre is farther than the ring radius.
    CentreOffContour {
        /// Distance (m) from c to the nearest contour point.
        distance: f64,
        /// Ring radius (m).
        radius: f64,
    },
    /// The contour loop through the point nearest c never leaves the ring.
    LoopWithinRing {
        /// Ring radius (m).
        radius: f64,
    },
    /// The contour branches (a non-manifold surface edge) before it leaves the ring.
    NonManifold,
}

impl fmt::Display for RingMiss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RingMiss::NoCrossSection => {
                write!(
                    f,
                    "the plane through D(k) normal to d does not cut the surface"
                )
            }
            RingMiss::CentreOffContour { distance, radius } => write!(
                f,
                "the ring misses the surface: the nearest surface point in its plane is \
                 {:.3} mm from D(k), beyond the radius {:.3} mm",
                distance * 1e3,
                radius * 1e3
            ),
            RingMiss::LoopWithinRing { radius } => write!(
                f,
                "the surface cross-section through D(k) lies within the ring radius {:.3} mm \
                 (the ring leaves the surface)",
                radius * 1e3
            ),
            RingMiss::NonManifold => write!(
                f,
                "the surface cross-section branches at a non-manifold edge inside the ring"
            ),
        }
    }
}

/// The two points where a ring leaves the contour, walking from the contour point nearest its
/// centre (unordered: `forward` and `backward` along the loop), and the unit surface normal
/// at that nearest point.
#[derive(Debug, Clone, Copy)]
pub struct RingCrossing {
    /// First point at distance r walking one way.
    pub forward: MaterialPoint,
    /// First point at distance r walking the other way.
    pub backward: MaterialPoint,
    /// Unit outward surface normal at the contour point nearest c (mean of the adjacent
    /// faces' normals when that point is a segment end).
    pub normal: Vector3<f64>,
}

/// A crossing of the plane with surface edge `edge` = (i, j), s_i ≥ 0 > s_j, at
/// p = x_i + t (x_j − x_i).
#[derive(Debug, Clone, Copy)]
struct Node {
    edge: [usize; 2],
    t: f64,
    point: Vector3<f64>,
}

/// The piece of the contour inside one surface face, between two nodes.
#[derive(Debug, Clone, Copy)]
struct Segment {
    face: usize,
    nodes: [usize; 2],
}

/// The cross-section of the surface of a mesh at state x with the plane through `origin`
/// with unit normal `normal`.
#[derive(Debug, Clone)]
pub struct CrossSection {
    nodes: Vec<Node>,
    segments: Vec<Segment>,
    node_segments: Vec<Vec<usize>>,
    vertices: Vec<[usize; 3]>,
}

impl CrossSection {
    /// Cuts the surface of `mesh` at state `x` (m) with the plane through `origin` (m) with
    /// normal `normal` (any length > 0).
    pub fn new(
        mesh: &TetMesh,
        x: &[Vector3<f64>],
        origin: &Vector3<f64>,
        normal: &Vector3<f64>,
    ) -> Self {
        let n = normal.normalize();
        let mut side = vec![0.0; x.len()];
        for &v in mesh.surface_vertices() {
            side[v] = (x[v] - origin).dot(&n);
        }
        let positive = |v: usize| side[v] >= 0.0;
        let mut ids: HashMap<[usize; 2], usize> = HashMap::new();
        let mut nodes: Vec<Node> = Vec::new();
        let mut segments = Vec::new();
        let mut node_segments: Vec<Vec<usize>> = Vec::new();
        for (face, &tri) in mesh.surface_faces().iter().enumerate() {
            let mut ends = [0usize; 2];
            let mut count = 0;
            for e in 0..3 {
                let (a, b) = (tri[e], tri[(e + 1) % 3]);
                if positive(a) == positive(b) {
                    continue;
                }
                let (i, j) = if positive(a) { (a, b) } else { (b, a) };
                let id = *ids.entry([i, j]).or_insert_with(|| {
                    let t = side[i] / (side[i] - side[j]);
                    nodes.push(Node {
                        edge: [i, j],
                        t,
                        point: x[i] + (x[j] - x[i]) * t,
                    });
                    node_segments.push(Vec::new());
                    nodes.len() - 1
                });
                ends[count] = id;
                count += 1;
            }
            if count == 2 {
                for &id in &ends {
                    node_segments[id].push(segments.len());
                }
                segments.push(Segment { face, nodes: ends });
            }
        }
        Self {
            nodes,
            segments,
            node_segments,
            vertices: mesh.surface_faces().to_vec(),
        }
    }

    /// Number of contour segments (one per surface face the plane cuts).
    pub fn len(&self) -> usize {
        self.segments.len()
    }

    /// Whether the plane misses the surface.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }

    /// The segments as (surface face, end points in m).
    pub fn segments(&self) -> impl Iterator<Item = (usize, [Vector3<f64>; 2])> + '_ {
        self.segments
            .iter()
            .map(|s| (s.face, s.nodes.map(|n| self.nodes[n].point)))
    }

    /// Barycentric weights of node `node` in the face of segment `segment`.
    fn node_weights(&self, segment: usize, node: usize) -> [f64; 3] {
        let face = self.vertices[self.segments[segment].face];
        let Node {
            edge: [i, j], t, ..
        } = self.nodes[node];
        face.map(|v| {
            if v == i {
                1.0 - t
            } else if v == j {
                t
            } else {
                0.0
            }
        })
    }

    fn material_point(&self, segment: usize, barycentric: [f64; 3]) -> MaterialPoint {
        let face = self.segments[segment].face;
        MaterialPoint {
            face,
            vertices: self.vertices[face],
            barycentric,
        }
    }

    /// The ring of radius `radius` (m) around `centre` (m, in the plane) on this contour: from
    /// the contour point nearest `centre`, the first point at distance `radius` each way.
    /// `mesh` and `x` must be those the cross-section was made with (for the normal).
    ///
    /// # Errors
    /// A [`RingMiss`] when the plane misses the surface, the ring misses the contour, the
    /// loop stays inside the ring, or the contour branches.
    pub fn ring(
        &self,
        mesh: &TetMesh,
        x: &[Vector3<f64>],
        centre: &Vector3<f64>,
        radius: f64,
    ) -> Result<RingCrossing, RingMiss> {
        let (segment, u, distance) = self.nearest(centre).ok_or(RingMiss::NoCrossSection)?;
        if distance >= radius {
            return Err(RingMiss::CentreOffContour { distance, radius });
        }
        let [n0, n1] = self.segments[segment].nodes;
        let (w0, w1) = (
            self.node_weights(segment, n0),
            self.node_weights(segment, n1),
        );
        let start_weights = lerp(w0, w1, u);
        let start = self.nodes[n0].point + (self.nodes[n1].point - self.nodes[n0].point) * u;
        let forward = self.walk(segment, 1, start, start_weights, centre, radius)?;
        let backward = self.walk(segment, 0, start, start_weights, centre, radius)?;
        let mut normal = face_normal(mesh, x, self.segments[segment].face);
        for (end, at_end) in [(n0, u == 0.0), (n1, u == 1.0)] {
            if at_end {
                for &other in &self.node_segments[end] {
                    if other != segment {
                        normal += face_normal(mesh, x, self.segments[other].face);
                    }
                }
            }
        }
        Ok(RingCrossing {
            forward,
            backward,
            normal: normal.try_normalize(0.0).unwrap_or(normal),
        })
    }

    /// The segment, parameter u ∈ [0, 1] and distance (m) of the contour point nearest `p`.
    fn nearest(&self, p: &Vector3<f64>) -> Option<(usize, f64, f64)> {
        let mut best: Option<(usize, f64, f64)> = None;
        for (s, segment) in self.segments.iter().enumerate() {
            let a = self.nodes[segment.nodes[0]].point;
            let b = self.nodes[segment.nodes[1]].point;
            let e = b - a;
            let length2 = e.norm_squared();
            let u = if length2 > 0.0 {
                ((p - a).dot(&e) / length2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let distance = (a + e * u - p).norm();
            if best.is_none_or(|(_, _, d)| distance < d) {
                best = Some((s, u, distance));
            }
        }
        best
    }

    /// Walks from `start` (inside the ring, on segment `segment`) towards the segment's node
    /// `towards` (0 or 1) until the contour leaves the ring.
    fn walk(
        &self,
        start_segment: usize,
        towards: usize,
        start: Vector3<f64>,
        start_weights: [f64; 3],
        centre: &Vector3<f64>,
        radius: f64,
    ) -> Result<MaterialPoint, RingMiss> {
        let mut segment = start_segment;
        let mut from = start;
        let mut from_weights = start_weights;
        let mut node = self.segments[segment].nodes[towards];
        for _ in 0..=self.segments.len() {
            let to = self.nodes[node].point;
            let to_weights = self.node_weights(segment, node);
            if (to - centre).norm() >= radius {
                let t = exit_parameter(&(from - centre), &(to - from), radius);
                return Ok(self.material_point(segment, lerp(from_weights, to_weights, t)));
            }
            let next = match self.node_segments[node].as_slice() {
                [a, b] => {
                    if *a == segment {
                        *b
                    } else {
                        *a
                    }
                }
                _ => return Err(RingMiss::NonManifold),
            };
            if next == start_segment {
                break;
            }
            segment = next;
            from = to;
            from_weights = self.node_weights(segment, node);
            let [a, b] = self.segments[segment].nodes;
            node = if a == node { b } else { a };
        }
        Err(RingMiss::LoopWithinRing { radius })
    }
}

/// The t ∈ [0, 1] where p(t) = c + g + t e reaches |p − c| = r, for g strictly inside the ring
/// and g + e on or outside it (the positive root of |g + t e|² = r², in the cancellation-free
/// form).
fn exit_parameter(g: &Vector3<f64>, e: &Vector3<f64>, radius: f64) -> f64 {
    let ee = e.norm_squared();
    if ee == 0.0 {
        return 1.0;
    }
    let b = g.dot(e);
    let c = g.norm_squared() - radius * radius;
    let root = (b * b - ee * c).max(0.0).sqrt();
    let t = if b >= 0.0 {
        -c / (b + root)
    } else {
        (root - b) / ee
    };
    t.clamp(0.0, 1.0)
}

fn lerp(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::box_mesh;
    use approx::assert_relative_eq;

    fn cube() -> TetMesh {
        box_mesh([0.02, 0.02, 0.02], 0.005).unwrap()
    }

    #[test]
    fn generic_plane_gives_one_closed_loop_of_the_right_length() {
        let mesh = cube();
        let x = mesh.vertices();
        let section = CrossSection::new(
            &mesh,
            x,
            &Vector3::new(0.0, 0.0123, 0.0),
            &Vector3::new(0.0, 1.0, 0.0),
        );
        let perimeter: f64 = section.segments().map(|(_, [a, b])| (b - a).norm()).sum();
        assert_relative_eq!(perimeter, 0.08, max_relative = 1e-12);
        assert!(section.node_segments.iter().all(|s| s.len() == 2));
        for (_, [a, b]) in section.segments() {
            assert_relative_eq!(a.y, 0.0123, epsilon = 1e-15);
            assert_relative_eq!(b.y, 0.0123, epsilon = 1e-15);
        }
    }

    #[test]
    fn plane_through_a_vertex_row_counts_each_edge_once() {
        let mesh = cube();
        let x = mesh.vertices();
        assert_eq!(x.iter().filter(|p| p.y == 0.01).count(), 25);
        let section = CrossSection::new(
            &mesh,
            x,
            &Vector3::new(0.0, 0.01, 0.0),
            &Vector3::new(0.0, 1.0, 0.0),
        );
        let perimeter: f64 = section.segments().map(|(_, [a, b])| (b - a).norm()).sum();
        assert_relative_eq!(perimeter, 0.08, max_relative = 1e-12);
        assert!(section.node_segments.iter().all(|s| s.len() == 2));
    }

    #[test]
    fn plane_containing_a_face_of_the_box_misses() {
        let mesh = cube();
        let x = mesh.vertices();
        let section = CrossSection::new(&mesh, x, &Vector3::zeros(), &Vector3::new(0.0, 1.0, 0.0));
        assert!(section.is_empty());
        let err = section
            .ring(&mesh, x, &Vector3::new(0.01, 0.0, 0.02), 0.003)
            .unwrap_err();
        assert_eq!(err, RingMiss::NoCrossSection);
    }

    #[test]
    fn ring_on_the_top_of_a_box_finds_the_two_points_at_distance_r() {
        let mesh = cube();
        let x = mesh.vertices();
        let centre = Vector3::new(0.0087, 0.0123, 0.02);
        let section = CrossSection::new(&mesh, x, &centre, &Vector3::new(0.0, 1.0, 0.0));
        let ring = section.ring(&mesh, x, &centre, 0.003).unwrap();
        let mut found = [ring.forward.position(x), ring.backward.position(x)];
        found.sort_by(|a, b| a.x.total_cmp(&b.x));
        assert_relative_eq!(
            found[0],
            Vector3::new(0.0057, 0.0123, 0.02),
            epsilon = 1e-15
        );
        assert_relative_eq!(
            found[1],
            Vector3::new(0.0117, 0.0123, 0.02),
            epsilon = 1e-15
        );
        assert_relative_eq!(ring.normal, Vector3::new(0.0, 0.0, 1.0), epsilon = 1e-15);
        // Around the corner: the ring of 5 mm at 2 mm from the edge wraps onto the side.
        let near_edge = Vector3::new(0.018, 0.0123, 0.02);
        let ring = section.ring(&mesh, x, &near_edge, 0.005).unwrap();
        let mut found = [ring.forward.position(x), ring.backward.position(x)];
        found.sort_by(|a, b| a.x.total_cmp(&b.x));
        assert_relative_eq!(found[0], Vector3::new(0.013, 0.0123, 0.02), epsilon = 1e-15);
        let drop = (0.005f64.powi(2) - 0.002f64.powi(2)).sqrt();
        assert_relative_eq!(
            found[1],
            Vector3::new(0.02, 0.0123, 0.02 - drop),
            epsilon = 1e-15
        );
    }

    #[test]
    fn misses_are_reported() {
        let mesh = cube();
        let x = mesh.vertices();
        let normal = Vector3::new(0.0, 1.0, 0.0);
        let above = Vector3::new(0.01, 0.0123, 0.03);
        let section = CrossSection::new(&mesh, x, &above, &normal);
        let err = section.ring(&mesh, x, &above, 0.003).unwrap_err();
        let RingMiss::CentreOffContour { distance, radius } = err else {
            panic!("{err:?}")
        };
        assert_relative_eq!(distance, 0.01, epsilon = 1e-15);
        assert_eq!(radius, 0.003);
        let err = section.ring(&mesh, x, &above, 0.05).unwrap_err();
        assert_eq!(err, RingMiss::LoopWithinRing { radius: 0.05 });
        assert!(err.to_string().contains("leaves the surface"));
    }
}
