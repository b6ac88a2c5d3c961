//! J_O = ∂O/∂x of the control law (DESIGN.md §4; paper Eq. 4), analytic and sparse: each value
//! depends on the feature points v, w and the target ends q₁, q₂ — at most four surface
//! triangles, 36 entries — through c = D(k) = (1 − k) q₁ + k q₂ and d = (q₂ − q₁)/|q₂ − q₁|.
//! Also the gradients of the group averages avg(Θᵉ), avg(Θˢ) that APS projects with J_d
//! (paper Eq. 11).
use nalgebra::{Matrix3, RowVector3, Vector3};

use super::observation::{PairGeometry, PairState};
use super::target::check_state;
use super::{ExposureError, ExposureObjective, MaterialPoint};

/// A sparse matrix in compressed sparse row form (columns sorted and unique within a row).
/// Columns of J_O are 3·vertex + axis; units 1/m.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseJacobian {
    n_rows: usize,
    n_cols: usize,
    indptr: Vec<usize>,
    indices: Vec<usize>,
    data: Vec<f64>,
}

impl SparseJacobian {
    fn from_rows(rows: Vec<Vec<(usize, f64)>>, n_cols: usize) -> Self {
        let mut indptr = Vec::with_capacity(rows.len() + 1);
        let mut indices = Vec::new();
        let mut data = Vec::new();
        indptr.push(0);
        for row in &rows {
            for &(col, value) in row {
                indices.push(col);
                data.push(value);
            }
            indptr.push(indices.len());
        }
        Self {
            n_rows: rows.len(),
            n_cols,
            indptr,
            indices,
            data,
        }
    }

    /// Number of rows (values of O).
    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// Number of columns (3 N).
    pub fn n_cols(&self) -> usize {
        self.n_cols
    }

    /// Row pointers (n_rows + 1).
    pub fn indptr(&self) -> &[usize] {
        &self.indptr
    }

    /// Column indices of the stored entries.
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }

    /// Values of the stored entries (1/m).
    pub fn data(&self) -> &[f64] {
        &self.data
    }

    /// Columns and values of row `i`.
    pub fn row(&self, i: usize) -> (&[usize], &[f64]) {
        let range = self.indptr[i]..self.indptr[i + 1];
        (&self.indices[range.clone()], &self.data[range])
    }

    /// The dense matrix, row-major (n_rows × n_cols).
    pub fn to_dense(&self) -> Vec<f64> {
        let mut dense = vec![0.0; self.n_rows * self.n_cols];
        for i in 0..self.n_rows {
            let (cols, values) = self.row(i);
            for (&c, &v) in cols.iter().zip(values) {
                dense[i * self.n_cols + c] = v;
            }
        }
        dense
    }

    /// J_O J_d: the rows ∂O_i/∂p (dimensionless per metre of end-effector motion) from J_d as
    /// one 3×3 block dx_v/dp per vertex.
    ///
    /// # Errors
    /// [`ExposureError::InvalidState`] when there is not one block per vertex.
    pub fn mul_vertex_blocks(
        &self,
        blocks: &[Matrix3<f64>],
    ) -> Result<Vec<RowVector3<f64>>, ExposureError> {
        if 3 * blocks.len() != self.n_cols {
            return Err(ExposureError::InvalidState(format!(
                "J_d has {} vertex blocks, J_O has {} columns (3 per vertex)",
                blocks.len(),
                self.n_cols
            )));
        }
        Ok((0..self.n_rows)
            .map(|i| {
                let (cols, values) = self.row(i);
                cols.iter()
                    .zip(values)
                    .map(|(&c, &v)| blocks[c / 3].row(c % 3) * v)
                    .sum()
            })
            .collect())
    }
}

/// A sparse row vector: sorted unique column indices (3·vertex + axis) and values (1/m).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SparseRow {
    /// Column indices, sorted.
    pub indices: Vec<usize>,
    /// Values.
    pub values: Vec<f64>,
}

/// ∂avg(Θᵉ)/∂x and ∂avg(Θˢ)/∂x over the valid wedge and shear rows (paper Eq. 11, before the
/// product with J_d).
#[derive(Debug, Clone, PartialEq)]
pub struct AverageJacobian {
    /// ∂avg(Θᵉ)/∂x (1/m); empty when no wedge row is valid.
    pub wedge: SparseRow,
    /// ∂avg(Θˢ)/∂x (1/m); empty when no shear row is valid.
    pub shear: SparseRow,
    /// Number of valid wedge rows averaged.
    pub wedge_rows: usize,
    /// Number of valid shear rows averaged.
    pub shear_rows: usize,
}

/// ∂(value)/∂(v, w, q₁, q₂) of one row.
struct HandleGradients {
    v: Vector3<f64>,
    w: Vector3<f64>,
    q1: Vector3<f64>,
    q2: Vector3<f64>,
}

impl HandleGradients {
    /// Gradients for ∂/∂v⃗ = `ga`, ∂/∂w⃗ = `gb` (through c = D(k)) and ∂/∂e = `ge`.
    fn new(ga: Vector3<f64>, gb: Vector3<f64>, ge: Vector3<f64>, k: f64) -> Self {
        let gc = -(ga + gb);
        Self {
            v: ga,
            w: gb,
            q1: gc * (1.0 - k) - ge,
            q2: gc * k + ge,
        }
    }
}

/// The four rows of a valid pair: wedge, shear (None when masked), stretch v, stretch w.
fn pair_gradients(
    g: &PairGeometry,
    k: f64,
    initial_lengths: [f64; 2],
    shear: bool,
) -> [Option<HandleGradients>; 4] {
    let zero = Vector3::zeros();
    let (la, lb) = (g.a.norm(), g.b.norm());
    let (ah, bh) = (g.a / la, g.b / lb);
    let cosine = ah.dot(&bh);
    let wedge = HandleGradients::new((bh - ah * cosine) / la, (ah - bh * cosine) / lb, zero, k);
    let shear = shear.then(|| {
        let u = g.a.cross(&g.b);
        let lu = u.norm();
        let uh = u / lu;
        let le = g.e.norm();
        let d = g.e / le;
        let s = uh.dot(&d);
        let gu = (d - uh * s) / lu;
        HandleGradients::new(g.b.cross(&gu), gu.cross(&g.a), (uh - d * s) / le, k)
    });
    let stretch_v = HandleGradients::new(ah / initial_lengths[0], zero, zero, k);
    let stretch_w = HandleGradients::new(zero, bh / initial_lengths[1], zero, k);
    [Some(wedge), shear, Some(stretch_v), Some(stretch_w)]
}

/// Adds ∂/∂x of a handle at material point `point` with gradient `g`.
fn scatter(row: &mut Vec<(usize, f64)>, point: &MaterialPoint, g: &Vector3<f64>) {
    for (&v, &b) in point.vertices.iter().zip(&point.barycentric) {
        if b != 0.0 {
            row.extend((0..3).map(|axis| (3 * v + axis, b * g[axis])));
        }
    }
}

/// Sorts by column and sums duplicates.
fn compress(mut row: Vec<(usize, f64)>) -> Vec<(usize, f64)> {
    row.sort_unstable_by_key(|&(c, _)| c);
    let mut out: Vec<(usize, f64)> = Vec::with_capacity(row.len());
    for (c, v) in row {
        match out.last_mut() {
            Some(last) if last.0 == c => last.1 += v,
            _ => out.push((c, v)),
        }
    }
    out
}

impl ExposureObjective {
    /// J_O = ∂O/∂x at state `x` (m): 4P × 3N, column 3·vertex + axis, units 1/m. Rows of values
    /// that are not valid at `x` are empty (zero), matching the zero error there.
    ///
    /// # Errors
    /// [`ExposureError::InvalidState`] when `x` does not fit the mesh.
    pub fn jacobian(&self, x: &[Vector3<f64>]) -> Result<SparseJacobian, ExposureError> {
        let (rows, _) = self.jacobian_rows(x)?;
        Ok(SparseJacobian::from_rows(rows, 3 * x.len()))
    }

    /// ∂avg(Θᵉ)/∂x and ∂avg(Θˢ)/∂x at state `x`, each averaged over the rows valid at `x`
    /// (the quantities APS multiplies by a candidate's J_d, paper Eq. 11).
    ///
    /// # Errors
    /// [`ExposureError::InvalidState`] when `x` does not fit the mesh.
    pub fn average_jacobian(&self, x: &[Vector3<f64>]) -> Result<AverageJacobian, ExposureError> {
        let (rows, valid) = self.jacobian_rows(x)?;
        let n = self.n_pairs();
        let average = |group: usize| {
            let members: Vec<usize> = (group * n..(group + 1) * n).filter(|&i| valid[i]).collect();
            let scale = 1.0 / members.len().max(1) as f64;
            let merged = compress(
                members
                    .iter()
                    .flat_map(|&i| rows[i].iter().map(|&(c, v)| (c, v * scale)))
                    .collect(),
            );
            let (indices, values) = merged.into_iter().unzip();
            (SparseRow { indices, values }, members.len())
        };
        let ((wedge, wedge_rows), (shear, shear_rows)) = (average(0), average(1));
        Ok(AverageJacobian {
            wedge,
            shear,
            wedge_rows,
            shear_rows,
        })
    }

    /// The compressed rows of J_O and the validity of each value at `x`.
    #[allow(clippy::type_complexity)]
    fn jacobian_rows(
        &self,
        x: &[Vector3<f64>],
    ) -> Result<(Vec<Vec<(usize, f64)>>, Vec<bool>), ExposureError> {
        check_state(self.dissection.mesh(), x)?;
        let n = self.n_pairs();
        let mut rows = vec![Vec::new(); 4 * n];
        let mut valid = vec![false; 4 * n];
        let [q1, q2] = self.dissection.ends();
        for i in 0..n {
            let PairState::Valid {
                features,
                geometry,
                shear_masked,
                ..
            } = self.pair_state(i, x)
            else {
                continue;
            };
            let k = self.pairs[i].k;
            let grads = pair_gradients(
                &geometry,
                k,
                features.initial_lengths,
                shear_masked.is_none(),
            );
            for (group, g) in grads.into_iter().enumerate() {
                let Some(g) = g else { continue };
                let mut row = Vec::with_capacity(36);
                scatter(&mut row, &features.v, &g.v);
                scatter(&mut row, &features.w, &g.w);
                scatter(&mut row, q1, &g.q1);
                scatter(&mut row, q2, &g.q2);
                rows[group * n + i] = compress(row);
                valid[group * n + i] = true;
            }
        }
        Ok((rows, valid))
    }
}
