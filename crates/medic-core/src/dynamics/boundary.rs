//! Boundary conditions (DESIGN.md §3): fixed vertices stay at rest (the attachment); the coupled
//! set moves rigidly with the end effector, x_i = x_i⁰ + (p − p₀).
use nalgebra::Vector3;

use super::SolverError;
use crate::mesh::TetMesh;

/// Which vertices are prescribed, and where.
#[derive(Debug, Clone)]
pub struct Boundary {
    is_fixed: Vec<bool>,
    coupled: Vec<usize>,
    coupled_origin: Vec<Vector3<f64>>,
    contact_origin: Vector3<f64>,
    free: Vec<usize>,
}

impl Boundary {
    /// Fixes the vertices `fixed` of a mesh with `n_vertices` vertices; nothing coupled.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for an index out of range.
    pub fn new(n_vertices: usize, fixed: &[usize]) -> Result<Self, SolverError> {
        let mut is_fixed = vec![false; n_vertices];
        for &v in fixed {
            *is_fixed.get_mut(v).ok_or_else(|| {
                SolverError::InvalidInput(format!(
                    "fixed vertex {v} out of range (mesh has {n_vertices} vertices)"
                ))
            })? = true;
        }
        let mut boundary = Self {
            is_fixed,
            coupled: Vec::new(),
            coupled_origin: Vec::new(),
            contact_origin: Vector3::zeros(),
            free: Vec::new(),
        };
        boundary.update_free();
        Ok(boundary)
    }

    /// Couples surface face `face` of `mesh` at state `x`: its three vertices, or with `radius`
    /// (m) every surface vertex within that distance of the face's centroid. Fixed vertices stay
    /// fixed. p₀ becomes the centroid. Replaces any previous coupling.
    ///
    /// # Errors
    /// [`SolverError::InvalidInput`] for a face out of range or a non-positive radius.
    pub fn couple(
        &mut self,
        mesh: &TetMesh,
        x: &[Vector3<f64>],
        face: usize,
        radius: Option<f64>,
    ) -> Result<(), SolverError> {
        let (mut members, centroid) = contact_patch(mesh, x, face, radius)?;
        members.retain(|&v| !self.is_fixed[v]);
        self.coupled_origin = members.iter().map(|&v| x[v]).collect();
        self.coupled = members;
        self.contact_origin = centroid;
        self.update_free();
        Ok(())
    }

    /// Removes the coupling.
    pub fn uncouple(&mut self) {
        self.coupled.clear();
        self.coupled_origin.clear();
        self.update_free();
    }

    /// Coupled vertex indices, sorted.
    pub fn coupled(&self) -> &[usize] {
        &self.coupled
    }

    /// p₀ (m): the contact point when the coupling was made, or `None` when nothing is coupled.
    pub fn contact_origin(&self) -> Option<Vector3<f64>> {
        (!self.coupled.is_empty()).then_some(self.contact_origin)
    }

    /// Whether vertex v is fixed.
    pub fn is_fixed(&self, v: usize) -> bool {
        self.is_fixed[v]
    }

    /// Vertices that are neither fixed nor coupled, sorted.
    pub fn free(&self) -> &[usize] {
        &self.free
    }

    /// Puts the fixed vertices of `x` at rest.
    pub fn apply_fixed(&self, x: &mut [Vector3<f64>], rest: &[Vector3<f64>]) {
        for (v, xv) in x.iter_mut().enumerate() {
            if self.is_fixed[v] {
                *xv = rest[v];
            }
        }
    }

    /// Imposes the conditions on `x` for end-effector position `p` (m).
    pub fn apply(&self, x: &mut [Vector3<f64>], rest: &[Vector3<f64>], p: &Vector3<f64>) {
        self.apply_fixed(x, rest);
        let shift = p - self.contact_origin;
        for (&v, origin) in self.coupled.iter().zip(&self.coupled_origin) {
            x[v] = origin + shift;
        }
    }

    /// A mask of the coupled vertices.
    pub fn coupled_mask(&self) -> Vec<bool> {
        let mut mask = vec![false; self.is_fixed.len()];
        for &v in &self.coupled {
            mask[v] = true;
        }
        mask
    }

    /// Whether each vertex is fixed.
    pub fn fixed_mask(&self) -> &[bool] {
        &self.is_fixed
    }

    fn update_free(&mut self) {
        let mut prescribed = self.is_fixed.clone();
        for &v in &self.coupled {
            prescribed[v] = true;
        }
        self.free = (0..prescribed.len()).filter(|&v| !prescribed[v]).collect();
    }
}

/// The vertices a contact at surface face `face` couples at state `x`: the face's three, or with
/// `radius` (m) every surface vertex within that distance of its centroid (sorted), and the
/// centroid p₀.
///
/// # Errors
/// [`SolverError::InvalidInput`] for a face out of range or a non-positive radius.
pub fn contact_patch(
    mesh: &TetMesh,
    x: &[Vector3<f64>],
    face: usize,
    radius: Option<f64>,
) -> Result<(Vec<usize>, Vector3<f64>), SolverError> {
    let faces = mesh.surface_faces();
    let tri = faces.get(face).ok_or_else(|| {
        SolverError::InvalidInput(format!(
            "face {face} out of range (surface has {} faces)",
            faces.len()
        ))
    })?;
    let centroid = (x[tri[0]] + x[tri[1]] + x[tri[2]]) / 3.0;
    let mut members: Vec<usize> = match radius {
        None => tri.to_vec(),
        Some(r) if r.is_finite() && r > 0.0 => mesh
            .surface_vertices()
            .iter()
            .copied()
            .filter(|&v| (x[v] - centroid).norm() <= r)
            .chain(tri.iter().copied())
            .collect(),
        Some(r) => {
            return Err(SolverError::InvalidInput(format!(
                "contact radius must be finite and > 0 m, got {r}"
            )))
        }
    };
    members.sort_unstable();
    members.dedup();
    Ok((members, centroid))
}
