//! Structured tet meshes: boxes, heightfields over the table (z = 0) and the V-groove phantom
//! of DESIGN.md §7.
//!
//! Each grid cell (a hexahedron between two vertical layers) is cut into the six Kuhn tets
//! around one of its diagonals; the cell's subdivision is mirrored along every axis on which its
//! index is odd. Neighbouring cells then share face diagonals (the mesh is conforming), and a grid
//! with an even number of cells along an axis is mirror-symmetric across that axis's mid-plane.
use nalgebra::Vector3;

use super::{tet_signed_volume, MeshError, TetMesh};

/// A rectilinear heightfield: the tissue occupies `0 ≤ z ≤ z[iy][ix]` above the table.
#[derive(Debug, Clone, Copy)]
pub struct Heightfield<'a> {
    /// Column x coordinates (m), strictly increasing, at least two.
    pub xs: &'a [f64],
    /// Row y coordinates (m), strictly increasing, at least two.
    pub ys: &'a [f64],
    /// Top heights (m), row-major `(ys.len(), xs.len())`, all > 0.
    pub z: &'a [f64],
    /// Number of vertical cell layers between the table and the top (≥ 1).
    pub layers: usize,
}

/// The V-groove phantom: mesh, bottom (fixed) vertices and the crease line.
#[derive(Debug, Clone)]
pub struct GroovePhantom {
    /// The tet mesh.
    pub mesh: TetMesh,
    /// Indices of the vertices on the table (z = 0), the attachment.
    pub fixed: Vec<usize>,
    /// End points of the crease on the surface (m), at y = 0 and y = size.y.
    pub crease: [Vector3<f64>; 2],
}

/// Tet mesh of a heightfield; its bottom vertices are exactly at z = 0 and come first
/// (`0..xs.len() * ys.len()`).
///
/// # Errors
/// [`MeshError::InvalidArgument`] for too few or non-increasing coordinates, a height array of
/// the wrong length, non-positive or non-finite heights, or zero layers.
pub fn heightfield(field: &Heightfield) -> Result<TetMesh, MeshError> {
    let Heightfield { xs, ys, z, layers } = *field;
    check_axis("xs", xs)?;
    check_axis("ys", ys)?;
    let (nx, ny) = (xs.len(), ys.len());
    if z.len() != nx * ny {
        return Err(invalid(format!(
            "heights have {} values, expected (len(ys), len(xs)) = ({ny}, {nx})",
            z.len()
        )));
    }
    if let Some(i) = z.iter().position(|h| !(h.is_finite() && *h > 0.0)) {
        return Err(invalid(format!(
            "height at row {}, column {} is {} (must be finite and > 0)",
            i / nx,
            i % nx,
            z[i]
        )));
    }
    if layers == 0 {
        return Err(invalid("layers must be at least 1".into()));
    }
    let id = |ix: usize, iy: usize, k: usize| ((k * ny + iy) * nx + ix) as i64;
    let mut vertices = Vec::with_capacity(nx * ny * (layers + 1));
    for k in 0..=layers {
        for iy in 0..ny {
            for (ix, &x) in xs.iter().enumerate() {
                let height = z[iy * nx + ix] * k as f64 / layers as f64;
                vertices.push(Vector3::new(x, ys[iy], height));
            }
        }
    }
    let mut tets = Vec::with_capacity(6 * (nx - 1) * (ny - 1) * layers);
    for k in 0..layers {
        for iy in 0..ny - 1 {
            for ix in 0..nx - 1 {
                let flip = [ix & 1, iy & 1, k & 1];
                let corner = |bits: [usize; 3]| {
                    id(
                        ix + (bits[0] ^ flip[0]),
                        iy + (bits[1] ^ flip[1]),
                        k + (bits[2] ^ flip[2]),
                    )
                };
                for order in [
                    [0, 1, 2],
                    [0, 2, 1],
                    [1, 0, 2],
                    [1, 2, 0],
                    [2, 0, 1],
                    [2, 1, 0],
                ] {
                    let mut bits = [0usize; 3];
                    let mut tet = [corner(bits); 4];
                    for (step, axis) in order.into_iter().enumerate() {
                        bits[axis] = 1;
                        tet[step + 1] = corner(bits);
                    }
                    let p = tet.map(|v| vertices[v as usize]);
                    if tet_signed_volume(&p[0], &p[1], &p[2], &p[3]) < 0.0 {
                        tet.swap(2, 3);
                    }
                    tets.push(tet);
                }
            }
        }
    }
    TetMesh::new(vertices, &tets)
}

/// A box `[0, sx] × [0, sy] × [0, sz]` (m) with cells of about `cell` metres.
///
/// # Errors
/// [`MeshError::InvalidArgument`] for non-positive or non-finite sizes.
pub fn box_mesh(size: [f64; 3], cell: f64) -> Result<TetMesh, MeshError> {
    check_positive("cell", cell)?;
    for (name, s) in ["size.x", "size.y", "size.z"].into_iter().zip(size) {
        check_positive(name, s)?;
    }
    let xs = subdivide(&[0.0, size[0]], cell);
    let ys = subdivide(&[0.0, size[1]], cell);
    let z = vec![size[2]; xs.len() * ys.len()];
    heightfield(&Heightfield {
        xs: &xs,
        ys: &ys,
        z: &z,
        layers: cells_along(size[2], cell),
    })
}

/// The V-groove phantom of DESIGN.md §7: a block `size` (m) with a groove along y, centred at
/// x = size.x / 2, `depth` deep with opening angle `angle_deg`, meshed with cells of about
/// `cell`. Vertex columns lie on the crease and on both groove edges, so the walls are planar.
///
/// # Errors
/// [`MeshError::InvalidArgument`] when the angle is outside (0°, 180°), the groove is deeper
/// than the block or wider than it, or a size is not positive.
pub fn groove_phantom(
    angle_deg: f64,
    size: [f64; 3],
    depth: f64,
    cell: f64,
) -> Result<GroovePhantom, MeshError> {
    check_positive("cell", cell)?;
    check_positive("depth", depth)?;
    for (name, s) in ["size.x", "size.y", "size.z"].into_iter().zip(size) {
        check_positive(name, s)?;
    }
    if !(angle_deg > 0.0 && angle_deg < 180.0) {
        return Err(invalid(format!(
            "groove angle {angle_deg}° must be in (0, 180)"
        )));
    }
    if depth >= size[2] {
        return Err(invalid(format!(
            "groove depth {depth} m must be less than the block height {} m",
            size[2]
        )));
    }
    let centre = size[0] / 2.0;
    let half_width = depth * (angle_deg.to_radians() / 2.0).tan();
    if half_width >= centre {
        return Err(invalid(format!(
            "groove half-width {half_width:.4} m (depth·tan(angle/2)) must be less than half \
             the block width {centre} m"
        )));
    }
    let xs = subdivide(
        &[
            0.0,
            centre - half_width,
            centre,
            centre + half_width,
            size[0],
        ],
        cell,
    );
    let ys = subdivide(&[0.0, size[1]], cell);
    let top = |x: f64| size[2] - depth * (1.0 - (x - centre).abs() / half_width).max(0.0);
    let z: Vec<f64> = ys.iter().flat_map(|_| xs.iter().map(|&x| top(x))).collect();
    let mesh = heightfield(&Heightfield {
        xs: &xs,
        ys: &ys,
        z: &z,
        layers: cells_along(size[2], cell),
    })?;
    let bottom = size[2] - depth;
    Ok(GroovePhantom {
        mesh,
        fixed: (0..xs.len() * ys.len()).collect(),
        crease: [
            Vector3::new(centre, 0.0, bottom),
            Vector3::new(centre, size[1], bottom),
        ],
    })
}

/// Number of cells of about `cell` along `length` (at least one).
fn cells_along(length: f64, cell: f64) -> usize {
    ((length / cell).round() as usize).max(1)
}

/// Splits each interval between consecutive `breaks` into equal cells of about `cell`.
fn subdivide(breaks: &[f64], cell: f64) -> Vec<f64> {
    let mut out = vec![breaks[0]];
    for pair in breaks.windows(2) {
        let n = cells_along(pair[1] - pair[0], cell);
        out.extend((1..=n).map(|i| pair[0] + (pair[1] - pair[0]) * i as f64 / n as f64));
    }
    out
}

fn check_axis(name: &str, values: &[f64]) -> Result<(), MeshError> {
    if values.len() < 2 {
        return Err(invalid(format!("{name} needs at least 2 values")));
    }
    if !values.iter().all(|v| v.is_finite()) || values.windows(2).any(|w| w[1] <= w[0]) {
        return Err(invalid(format!(
            "{name} must be finite and strictly increasing"
        )));
    }
    Ok(())
}

fn check_positive(name: &str, value: f64) -> Result<(), MeshError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(format!(
            "{name} must be finite and > 0, got {value}"
        )))
    }
}

fn invalid(message: String) -> MeshError {
    MeshError::InvalidArgument(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn box_volume_and_surface_area() {
        let mesh = box_mesh([0.04, 0.03, 0.02], 0.01).unwrap();
        assert_eq!(mesh.n_vertices(), 5 * 4 * 3);
        assert_eq!(mesh.tets().len(), 6 * 4 * 3 * 2);
        assert_relative_eq!(mesh.volume(), 0.04 * 0.03 * 0.02, max_relative = 1e-12);
        let x = mesh.vertices();
        let area: f64 = mesh
            .surface_faces()
            .iter()
            .map(|f| (x[f[1]] - x[f[0]]).cross(&(x[f[2]] - x[f[0]])).norm() / 2.0)
            .sum();
        let expected = 2.0 * (0.04 * 0.03 + 0.04 * 0.02 + 0.03 * 0.02);
        assert_relative_eq!(area, expected, max_relative = 1e-12);
        assert!(mesh.reoriented_tets().is_empty());
    }

    #[test]
    fn groove_volume_matches_analytic_and_has_crease_column() {
        let (angle, depth) = (45.0f64, 0.015);
        let g = groove_phantom(angle, [0.08, 0.05, 0.03], depth, 0.005).unwrap();
        let half_width = depth * (angle.to_radians() / 2.0).tan();
        let expected = 0.08 * 0.05 * 0.03 - half_width * depth * 0.05;
        assert_relative_eq!(g.mesh.volume(), expected, max_relative = 1e-12);
        assert_eq!(g.mesh.n_vertices(), 17 * 11 * 7);
        let on_crease = g
            .mesh
            .vertices()
            .iter()
            .filter(|v| (v.x - 0.04).abs() < 1e-12 && (v.z - 0.015).abs() < 1e-12)
            .count();
        assert_eq!(on_crease, 11);
        assert!(g.fixed.iter().all(|&v| g.mesh.vertices()[v].z == 0.0));
    }

    #[test]
    fn rejects_bad_arguments() {
        assert!(groove_phantom(190.0, [0.08, 0.05, 0.03], 0.015, 0.005).is_err());
        assert!(groove_phantom(45.0, [0.08, 0.05, 0.03], 0.03, 0.005).is_err());
        assert!(box_mesh([0.01, 0.0, 0.01], 0.005).is_err());
        let err = heightfield(&Heightfield {
            xs: &[0.0, 1.0],
            ys: &[0.0, 1.0],
            z: &[1.0, 1.0, 0.0, 1.0],
            layers: 1,
        })
        .unwrap_err();
        assert!(err.to_string().contains("row 1, column 0"));
    }
}
