//! The numeric supernodal Cholesky factorization on faer's symbolic structure, left-looking
//! like faer's own (each supernode gathers the updates of the supernodes below it), with
//! supernodes in different branches of the elimination tree factored in parallel: a supernode
//! starts once its children are done. Each supernode is computed by the same sequence of dense
//! operations whatever the schedule, so the factor is bit-for-bit the same for any rayon pool.
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::SymbolicSparseColMatRef;
use faer::{Accum, MatMut, MatRef, Par};

use super::supernodal::{FactorScalar, SupernodeLayout};
use crate::dynamics::SolverError;

/// A subtree with less work than this (estimated flops) is factored by one task.
const TASK_WORK: f64 = 2.0e6;

/// Supernodes at least this wide (near the root, where the branches have joined) gather their
/// updates in two column halves side by side and run their dense Cholesky and triangular
/// solve on every thread.
pub(super) const DENSE_PARALLEL_COLUMNS: usize = 96;

/// What the numeric factorization needs beyond faer's symbolic structure, built once per
/// pattern: where the entries of A go, which supernodes update which, and the task tree.
#[derive(Debug, Clone)]
pub struct TreeSchedule {
    /// Per supernode, the (index in A's lower-triangle values, index in the supernode's
    /// block) of A's entries that land in it.
    entries: Compressed<(usize, usize)>,
    /// Per supernode s, the supernodes d < s whose off-diagonal rows meet the columns of s.
    updates: Compressed<usize>,
    /// Per task, its supernodes in the order they are factored (a light subtree in
    /// postorder, or one heavy supernode).
    tasks: Compressed<usize>,
    /// The task each task's last supernode's parent belongs to (None at a root).
    parent_task: Vec<Option<usize>>,
    /// Number of tasks each task waits for.
    waits: Vec<usize>,
}

/// Lists of lists in compressed rows.
#[derive(Debug, Clone)]
struct Compressed<T> {
    ptr: Vec<usize>,
    idx: Vec<T>,
}

impl<T: Clone> Compressed<T> {
    fn new(lists: &[Vec<T>]) -> Self {
        let mut ptr = vec![0];
        let mut idx = Vec::new();
        for list in lists {
            idx.extend_from_slice(list);
            ptr.push(idx.len());
        }
        Self { ptr, idx }
    }

    fn get(&self, i: usize) -> &[T] {
        &self.idx[self.ptr[i]..self.ptr[i + 1]]
    }

    fn len(&self) -> usize {
        self.ptr.len() - 1
    }
}

impl TreeSchedule {
    /// The schedule of `layout` for the lower-triangle `pattern` it was analysed from, whose
    /// index i sits at permuted index `inverse[i]`.
    pub fn new(
        layout: SupernodeLayout<'_>,
        pattern: SymbolicSparseColMatRef<'_, usize>,
        inverse: &[usize],
    ) -> Self {
        let count = layout.len();
        let mut entries = vec![Vec::new(); count];
        let mut k = 0;
        for j in 0..pattern.ncols() {
            for i in pattern.row_idx_of_col(j) {
                let (row, col) = (inverse[i].max(inverse[j]), inverse[i].min(inverse[j]));
                let s = layout.supernode_of(col);
                let local = local_row(layout, s, row);
                entries[s].push((k, (col - layout.begin(s)) * rows(layout, s) + local));
                k += 1;
            }
        }
        let mut updates = vec![Vec::new(); count];
        for d in 0..count {
            for &row in layout.pattern(d) {
                let s = layout.supernode_of(row);
                if updates[s].last() != Some(&d) {
                    updates[s].push(d);
                }
            }
        }
        // The parent of a supernode owns its first off-diagonal row.
        let parent: Vec<Option<usize>> = (0..count)
            .map(|s| {
                layout
                    .pattern(s)
                    .first()
                    .map(|&row| layout.supernode_of(row))
            })
            .collect();
        let mut children = vec![Vec::new(); count];
        for (s, p) in parent.iter().enumerate() {
            if let Some(p) = *p {
                children[p].push(s);
            }
        }
        // Subtree work, children before parents (faer numbers a parent after its children).
        let mut work = vec![0.0; count];
        for s in 0..count {
            let columns = (layout.end(s) - layout.begin(s)) as f64;
            work[s] += rows(layout, s) as f64 * columns * columns;
            if let Some(p) = parent[s] {
                work[p] += work[s];
            }
        }
        // A heavy supernode is a task of its own; a light one whose parent is heavy (or that
        // is a root) roots a task of its whole subtree.
        let heavy = |s: usize| work[s] >= TASK_WORK;
        let mut tasks = Vec::new();
        let mut task_of = vec![usize::MAX; count];
        for s in (0..count).rev() {
            let roots_task = heavy(s) || parent[s].is_none_or(heavy);
            if !roots_task {
                continue;
            }
            let members = if heavy(s) {
                vec![s]
            } else {
                postorder(&children, s)
            };
            for &m in &members {
                task_of[m] = tasks.len();
            }
            tasks.push(members);
        }
        let parent_task: Vec<Option<usize>> = tasks
            .iter()
            .map(|members| {
                parent[*members.last().expect("a task has a supernode")].map(|p| task_of[p])
            })
            .collect();
        let mut waits = vec![0; tasks.len()];
        for p in parent_task.iter().flatten() {
            waits[*p] += 1;
        }
        Self {
            entries: Compressed::new(&entries),
            updates: Compressed::new(&updates),
            tasks: Compressed::new(&tasks),
            parent_task,
            waits,
        }
    }

    /// Number of stored entries of the analysed pattern.
    pub fn n_entries(&self) -> usize {
        self.entries.idx.len()
    }
}

/// The supernodes of the subtree of `root`, children before parents.
fn postorder(children: &[Vec<usize>], root: usize) -> Vec<usize> {
    let mut order = Vec::new();
    let mut stack = vec![(root, false)];
    while let Some((s, expanded)) = stack.pop() {
        if expanded {
            order.push(s);
        } else {
            stack.push((s, true));
            stack.extend(children[s].iter().rev().map(|&c| (c, false)));
        }
    }
    order
}

/// Rows of supernode `s`'s block: its columns, then its off-diagonal pattern.
fn rows(layout: SupernodeLayout<'_>, s: usize) -> usize {
    layout.end(s) - layout.begin(s) + layout.pattern(s).len()
}

/// Row of permuted index `row` in supernode `s`'s block.
fn local_row(layout: SupernodeLayout<'_>, s: usize, row: usize) -> usize {
    let (begin, end) = (layout.begin(s), layout.end(s));
    if row < end {
        row - begin
    } else {
        let position = layout.pattern(s).binary_search(&row);
        end - begin + position.expect("row in the supernode's pattern")
    }
}

/// L of the matrix whose lower-triangle values (in the analysed pattern's order) are
/// `entries`, in `layout`'s value array.
///
/// # Errors
/// [`SolverError::NotPositiveDefinite`] when a pivot is not positive.
pub fn factorize<T: FactorScalar>(
    layout: SupernodeLayout<'_>,
    schedule: &TreeSchedule,
    entries: &[T],
) -> Result<Vec<T>, SolverError> {
    let blocks: Vec<OnceLock<Vec<T>>> = (0..layout.len()).map(|_| OnceLock::new()).collect();
    let waiting: Vec<AtomicUsize> = schedule
        .waits
        .iter()
        .map(|&c| AtomicUsize::new(c))
        .collect();
    let failed = AtomicUsize::new(NO_FAILURE);
    let run = Run {
        layout,
        schedule,
        entries,
        blocks: &blocks,
        waiting: &waiting,
        failed: &failed,
    };
    rayon::scope(|scope| {
        for task in (0..schedule.tasks.len()).filter(|&t| schedule.waits[t] == 0) {
            scope.spawn(move |scope| run.task(scope, task));
        }
    });
    let column = failed.into_inner();
    if column != NO_FAILURE {
        return Err(SolverError::NotPositiveDefinite(format!(
            "supernodal Cholesky failed: non-positive pivot at permuted column {column}"
        )));
    }
    let mut values = Vec::with_capacity(layout.n_values());
    for block in blocks {
        values.extend(block.into_inner().expect("every supernode factored"));
    }
    Ok(values)
}

/// One factorization in progress.
#[derive(Clone, Copy)]
struct Run<'a, T> {
    layout: SupernodeLayout<'a>,
    schedule: &'a TreeSchedule,
    entries: &'a [T],
    blocks: &'a [OnceLock<Vec<T>>],
    waiting: &'a [AtomicUsize],
    /// The permuted column of a non-positive pivot, once one is met ([`NO_FAILURE`] before).
    failed: &'a AtomicUsize,
}

/// [`Run::failed`] while every pivot so far was positive.
const NO_FAILURE: usize = usize::MAX;

impl<'a, T: FactorScalar> Run<'a, T> {
    /// Factors the supernodes of `task`, then starts its parent task if it was the last one
    /// that task waited for. Once any task has met a non-positive pivot, every task stops at
    /// its next supernode (the factorization has failed; on an indefinite Hessian, typically
    /// in a small supernode of a nearly inverted tet's vertices, long before the root).
    fn task(self, scope: &rayon::Scope<'a>, task: usize) {
        let mut scratch = Scratch::default();
        for &s in self.schedule.tasks.get(task) {
            if self.failed.load(Ordering::Relaxed) != NO_FAILURE {
                return;
            }
            match self.supernode(s, &mut scratch) {
                Ok(block) => {
                    self.blocks[s]
                        .set(block)
                        .expect("each supernode is factored once");
                }
                Err(column) => {
                    self.failed.store(column, Ordering::Relaxed);
                    return;
                }
            }
        }
        if let Some(parent) = self.schedule.parent_task[task] {
            // AcqRel: the parent sees every block its children wrote.
            if self.waiting[parent].fetch_sub(1, Ordering::AcqRel) == 1 {
                scope.spawn(move |scope| self.task(scope, parent));
            }
        }
    }

    /// Subtracts from `values`, the columns of supernode `s`'s block from `first` on, the
    /// updates of its descendants' finished blocks: L_d(rows ≥ s) L_d(rows in s)ᵀ.
    fn gather(self, s: usize, values: &mut [T], first: usize, scratch: &mut Scratch<T>) {
        let layout = self.layout;
        let (begin, end) = (layout.begin(s), layout.end(s));
        let columns = end - begin;
        let pattern = layout.pattern(s);
        let rows = columns + pattern.len();
        let width = values.len() / rows;
        let mut block = MatMut::from_column_major_slice_mut(values, rows, width);
        let (low, high) = (begin + first, begin + first + width);
        for &d in self.schedule.updates.get(s) {
            let d_columns = layout.end(d) - layout.begin(d);
            let d_pattern = layout.pattern(d);
            let d_block = self.blocks[d]
                .get()
                .expect("descendants are factored first");
            let ld =
                MatRef::from_column_major_slice(d_block, d_columns + d_pattern.len(), d_columns);
            // d's rows within the columns low..high (`middle` of them), and from the first of
            // them down (`below`).
            let start = d_pattern.partition_point(|&r| r < low);
            let middle = d_pattern[start..].partition_point(|&r| r < high);
            if middle == 0 {
                continue;
            }
            let below = d_pattern.len() - start;
            scratch.product.clear();
            scratch.product.resize(below * middle, T::default());
            let mut product =
                MatMut::from_column_major_slice_mut(&mut scratch.product, below, middle);
            let lower = ld.subrows(d_columns + start, below);
            let upper = ld.subrows(d_columns + start, middle);
            matmul(
                product.rb_mut(),
                Accum::Replace,
                lower,
                upper.transpose(),
                T::ONE,
                Par::Seq,
            );
            scratch.local.clear();
            let mut position = 0;
            for &r in &d_pattern[start..] {
                scratch.local.push(if r < end {
                    r - begin
                } else {
                    position += pattern[position..].partition_point(|&p| p < r);
                    columns + position
                });
            }
            // The lower triangle of the diagonal block, and the rows below it.
            for j in 0..middle {
                let column = scratch.local[j] - first;
                for i in j..below {
                    *block.rb_mut().get_mut(scratch.local[i], column) -= *product.rb().get(i, j);
                }
            }
        }
    }

    /// Supernode `s`'s block of L from A and its descendants' finished blocks; the error is
    /// the permuted column of a non-positive pivot.
    fn supernode(self, s: usize, scratch: &mut Scratch<T>) -> Result<Vec<T>, usize> {
        let layout = self.layout;
        let (begin, end) = (layout.begin(s), layout.end(s));
        let columns = end - begin;
        let pattern = layout.pattern(s);
        let rows = columns + pattern.len();
        let mut values = vec![T::default(); rows * columns];
        for &(k, local) in self.schedule.entries.get(s) {
            values[local] += self.entries[k];
        }
        let wide = columns >= DENSE_PARALLEL_COLUMNS;
        let par = if wide {
            Par::rayon(rayon::current_num_threads())
        } else {
            Par::Seq
        };
        if wide {
            // Two column ranges of about equal lower-trapezoid area, updated side by side.
            let area = |c: usize| c * rows - c * c.saturating_sub(1) / 2;
            let split = (1..columns)
                .find(|&c| 2 * area(c) >= area(columns))
                .unwrap_or(columns);
            let (left, right) = values.split_at_mut(split * rows);
            rayon::join(
                || self.gather(s, left, 0, scratch),
                || self.gather(s, right, split, &mut Scratch::default()),
            );
        } else {
            self.gather(s, &mut values, 0, scratch);
        }
        let block = MatMut::from_column_major_slice_mut(&mut values, rows, columns);
        let (mut top, mut bottom) = block.split_at_row_mut(columns);
        let mut buffer = MemBuffer::new(cholesky_in_place_scratch::<T>(
            columns,
            par,
            Default::default(),
        ));
        cholesky_in_place(
            top.rb_mut(),
            LltRegularization::default(),
            par,
            MemStack::new(&mut buffer),
            Default::default(),
        )
        .map_err(|error| match error {
            LltError::NonPositivePivot { index } => begin + index,
        })?;
        solve_lower_triangular_in_place(top.rb(), bottom.rb_mut().transpose_mut(), par);
        Ok(values)
    }
}

/// Work space a task reuses between supernodes.
struct Scratch<T> {
    product: Vec<T>,
    local: Vec<usize>,
}

impl<T> Default for Scratch<T> {
    fn default() -> Self {
        Self {
            product: Vec::new(),
            local: Vec::new(),
        }
    }
}
