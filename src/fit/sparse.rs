//! The Gauss–Newton matrix `JᵀJ` of a problem with many control points, formed sparsely.
//!
//! With the weights truncated to the K nearest control points, a residual sees the
//! parameters of at most K points, so `JᵀJ` is block-sparse: one `size × size` block per
//! pair of control points that some residual sees together (`size` parameters per point).
//! [`BlockSparse`] stores those blocks row by row (both triangles, block columns sorted) and
//! solves the damped normal equations by a sparse Cholesky factorisation: forming it costs
//! one pass over the Jacobian, and the factor's fill stays small, since control points
//! only meet their neighbours. What depends on the residuals' columns alone (which blocks
//! exist, how the row groups fall into runs of equal columns, the block of each pair of a
//! run's points, the lower triangle's column structure and its symbolic factorisation)
//! is made once per stage ([`NormalPlan`], the pattern's `Factorisation`) and kept while
//! the columns stay.

use std::collections::HashSet;
use std::sync::{Arc, Mutex, OnceLock};

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{MatMut, Side};
use rayon::prelude::*;

/// A group of residual rows that see the same parameters: its columns (parameter
/// `point·size + k` is parameter k of a control point; any order, each at most once) and
/// its Jacobian, row-major with one row per residual over those columns.
pub type RowGroup<'a> = (&'a [usize], &'a [f64]);

/// Parts the groups are split into for a sum: a fixed number, not one per thread, so that
/// every sum adds the same numbers in the same order whatever the number of threads.
const SUM_PARTS: usize = 4;

/// A symmetric matrix of `points × points` blocks of `size × size`, only the blocks that
/// can be nonzero stored.
#[derive(Debug, Clone)]
pub struct BlockSparse {
    size: usize,
    /// Block row `i`'s blocks are `starts[i]..starts[i + 1]`.
    starts: Vec<usize>,
    /// Each stored block's column (a control point), sorted within its row.
    neighbours: Vec<u32>,
    /// The blocks, `size × size` row-major each, in the order of `neighbours`.
    values: Vec<f64>,
    /// The pattern's lower triangle, column by column, and its symbolic Cholesky
    /// factorisation, shared by the matrices of one pattern (made at the first
    /// factorisation; the factorisation `None` where faer could not make it).
    factorisation: Arc<OnceLock<Factorisation>>,
}

/// The control points of a group's columns (distinct, in order of first appearance) and
/// per column the index of its point among them.
fn group_points(columns: &[usize], size: usize) -> (Vec<u32>, Vec<usize>) {
    let mut points: Vec<u32> = Vec::new();
    let local = columns
        .iter()
        .map(|&c| {
            let point = (c / size) as u32;
            // Columns come in runs per point: the last one found is the likely match.
            match points.iter().rposition(|&p| p == point) {
                Some(k) => k,
                None => {
                    points.push(point);
                    points.len() - 1
                }
            }
        })
        .collect();
    (points, local)
}

/// The points of `columns` if they are every parameter of each of their points in turn
/// (`p·size + 0 … p·size + size − 1` for each point p), as a sample's rows have them.
fn whole_points(columns: &[usize], size: usize) -> Option<Vec<u32>> {
    if columns.is_empty() || !columns.len().is_multiple_of(size) {
        return None;
    }
    let points: Vec<u32> = columns
        .chunks_exact(size)
        .map(|c| (c[0] / size) as u32)
        .collect();
    let whole = columns
        .chunks_exact(size)
        .all(|c| c[0].is_multiple_of(size) && c.iter().enumerate().all(|(k, &v)| v == c[0] + k));
    whole.then_some(points)
}

/// The pairs `(a, b)`, `a ≤ b`, of a run's `g` points, row by row: the order of a plan's
/// block slots for the run.
fn point_pairs(g: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..g).flat_map(move |a| (a..g).map(move |b| (a, b)))
}

/// Adds `value(ka, kb)`, entry (ka, kb) of a pair of points' share of a run's `JᵀJ`, into
/// the pair's `size × size` block: transposed where the run holds the higher point first
/// (`flipped`).
fn add_to_block(
    block: &mut [f64],
    size: usize,
    flipped: bool,
    value: impl Fn(usize, usize) -> f64,
) {
    for ka in 0..size {
        for kb in 0..size {
            let place = if flipped {
                kb * size + ka
            } else {
                ka * size + kb
            };
            block[place] += value(ka, kb);
        }
    }
}

/// Runs of at most this many rows are summed pair of points by pair
/// ([`BlockSparse::add_pairs`]): each pair's sums stay in registers, where a local `JᵀJ`
/// would be written once per row and scattered.
const PAIRWISE_ROWS: usize = 16;

/// Working space of [`BlockSparse::add_run`], kept from run to run.
#[derive(Default)]
struct RunScratch {
    /// The block slot of each pair of a group's points.
    slots: Vec<usize>,
    /// Each column's place within its point's block.
    within: Vec<usize>,
    /// Per point of the group (`target_starts[p]..target_starts[p + 1]`), the columns
    /// `b` whose entries in that point's rows are summed into the blocks (those of points
    /// not before it: the upper blocks and the diagonal ones), each with its place in the
    /// values less the row within the block.
    targets: Vec<(usize, usize)>,
    /// Where each point's share of `targets` starts.
    target_starts: Vec<usize>,
    /// The group's local `JᵀJ`.
    local_h: Vec<f64>,
    /// A run's rows for [`BlockSparse::add_pairs`], each point's parameters padded to a
    /// whole vector.
    padded: Vec<f64>,
    /// The sums of each pair of a run's points, as [`crate::tcf::simd::point_pair_sums`]
    /// leaves them.
    pair_sums: Vec<f64>,
}

/// What the factorisations of one pattern share: its lower triangle as a compressed
/// sparse column structure (the diagonal first in every column, rows sorted; every entry
/// of every stored block, and the diagonal of points no group sees) with the place of each
/// entry in the blocks' values, and the symbolic Cholesky factorisation of that structure.
#[derive(Debug)]
struct Factorisation {
    structure: SymbolicSparseColMat<usize>,
    /// Each entry's index in `values` (`None` for the diagonal of a point no group sees).
    sources: Vec<Option<usize>>,
    symbolic: Option<SymbolicLlt<usize>>,
}

/// Matrices are equal when their blocks are, whatever either has factorised.
impl PartialEq for BlockSparse {
    fn eq(&self, other: &Self) -> bool {
        (self.size, &self.starts, &self.neighbours, &self.values)
            == (other.size, &other.starts, &other.neighbours, &other.values)
    }
}

/// How the row groups' `JᵀJ` is summed into blocks, which depends on their columns alone:
/// the groups sorted by their columns (stably, so the order depends on the groups alone),
/// the runs of one set of columns (neighbouring samples see the same points; each run is
/// summed on its own and added into the blocks once, [`BlockSparse::add_run`]) and the
/// blocks they see. A problem whose groups keep their columns from one linearisation to
/// the next plans once.
#[derive(Debug)]
pub struct NormalPlan {
    /// The groups with columns, in order of their columns.
    order: Vec<usize>,
    /// Runs of `order` over the same columns.
    runs: Vec<std::ops::Range<usize>>,
    /// Of a run whose columns are every parameter of each of its points in turn (as a
    /// sample's rows are), the block slot of each pair of its points `a ≤ b` (in the
    /// run's order, row by row: the block of the two points' lower and higher index),
    /// `block_starts[r]..block_starts[r + 1]`; an empty range for other runs.
    block_slots: Vec<u32>,
    /// Where each run's share of `block_slots` starts.
    block_starts: Vec<usize>,
    /// The blocks, their values left empty.
    pattern: BlockSparse,
    /// What the plan was made for: the groups, their columns in all, and a hash of them.
    signature: (usize, usize, u64),
    /// The sums of the parts but the first, kept from one matrix to the next: fresh pages
    /// cost a fault and a clearing each, 7.4 MB a part at a thousand points.
    parts: Mutex<Vec<Vec<f64>>>,
}

/// The groups' count, their columns in all, and a hash of every group's columns: FNV-1a
/// over the column indices of each of [`SIGNATURE_PARTS`] runs of groups (in parallel),
/// then over those hashes. Equal for groups over the same columns in the same order.
fn signature(groups: &[RowGroup]) -> (usize, usize, u64) {
    const BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    let fnv = |hash: u64, value: u64| (hash ^ value).wrapping_mul(0x0100_0000_01b3);
    let per_part = groups.len().div_ceil(SIGNATURE_PARTS).max(1);
    let parts: Vec<(usize, u64)> = groups
        .par_chunks(per_part)
        .map(|chunk| {
            let mut hash = BASIS;
            let mut columns = 0;
            for (c, _) in chunk {
                columns += c.len();
                for &column in c.iter().chain(std::iter::once(&usize::MAX)) {
                    hash = fnv(hash, column as u64);
                }
            }
            (columns, hash)
        })
        .collect();
    let columns = parts.iter().map(|p| p.0).sum();
    let hash = parts.iter().fold(BASIS, |hash, p| fnv(hash, p.1));
    (groups.len(), columns, hash)
}

/// Runs of groups hashed apart for a [`signature`]: a fixed number, so that the hash does
/// not depend on the threads.
const SIGNATURE_PARTS: usize = 16;

impl NormalPlan {
    /// The plan of `groups`, for `points` control points of `size` parameters each.
    ///
    /// # Panics
    /// If a group's columns name a point past `points`.
    pub fn new(groups: &[RowGroup], points: usize, size: usize) -> Self {
        let mut order: Vec<usize> = (0..groups.len())
            .filter(|&i| !groups[i].0.is_empty())
            .collect();
        order.par_sort_by(|&a, &b| groups[a].0.cmp(groups[b].0));
        let mut runs: Vec<std::ops::Range<usize>> = Vec::new();
        for (k, &i) in order.iter().enumerate() {
            match runs.last_mut() {
                Some(run) if groups[order[run.start]].0 == groups[i].0 => run.end = k + 1,
                _ => runs.push(k..k + 1),
            }
        }
        let sets = runs.iter().map(|run| groups[order[run.start]].0);
        let pattern = BlockSparse::pattern(sets, points, size);
        let slots: Vec<Vec<u32>> = runs
            .par_iter()
            .map(|run| {
                let Some(points) = whole_points(groups[order[run.start]].0, size) else {
                    return Vec::new();
                };
                let mut slots = Vec::with_capacity(points.len() * (points.len() + 1) / 2);
                for (a, b) in point_pairs(points.len()) {
                    let (pa, pb) = (points[a], points[b]);
                    let slot = pattern.slot(pa.min(pb), pa.max(pb));
                    let slot = slot.expect("the pattern holds every pair of a group");
                    slots.push(u32::try_from(slot).expect("fewer than 2³² blocks"));
                }
                slots
            })
            .collect();
        let mut block_starts = Vec::with_capacity(runs.len() + 1);
        block_starts.push(0);
        for run in &slots {
            block_starts.push(block_starts.last().unwrap() + run.len());
        }
        Self {
            order,
            runs,
            block_slots: slots.concat(),
            block_starts,
            pattern,
            signature: signature(groups),
            parts: Mutex::default(),
        }
    }

    /// Whether the plan serves `groups`: the same columns in the same order as the groups
    /// it was made for (by count and hash).
    pub fn serves(&self, groups: &[RowGroup]) -> bool {
        signature(groups) == self.signature
    }

    /// `JᵀJ` of `groups`, which the plan must serve ([`Self::serves`]).
    pub fn normal_matrix(&self, groups: &[RowGroup]) -> BlockSparse {
        let pattern = &self.pattern;
        let len = pattern.stored_blocks() * pattern.size * pattern.size;
        let per_part = self.runs.len().div_ceil(SUM_PARTS).max(1);
        let runs: Vec<(usize, &std::ops::Range<usize>)> = self.runs.iter().enumerate().collect();
        let chunks: Vec<_> = runs.chunks(per_part).collect();
        let mut parts = std::mem::take(&mut *self.parts.lock().unwrap_or_else(|e| e.into_inner()));
        parts.resize_with(chunks.len(), Vec::new);
        parts.par_iter_mut().zip(chunks).for_each(|(sum, chunk)| {
            sum.clear();
            sum.resize(len, 0.0);
            let mut scratch = RunScratch::default();
            for &(r, run) in chunk {
                let columns = groups[self.order[run.start]].0;
                let jacobians = self.order[run.clone()].iter().map(|&i| groups[i].1);
                let slots = &self.block_slots[self.block_starts[r]..self.block_starts[r + 1]];
                self.pattern
                    .add_run(sum, &mut scratch, columns, jacobians, slots);
            }
        });
        // The parts added in order. The first is the matrix's own: no sum is −0 (each
        // starts at +0), so 0 + it is it, bit for bit.
        let mut rest = parts.into_iter();
        let mut values = rest.next().unwrap_or_else(|| vec![0.0; len]);
        let rest: Vec<Vec<f64>> = rest.collect();
        for part in &rest {
            values.iter_mut().zip(part).for_each(|(t, v)| *t += v);
        }
        *self.parts.lock().unwrap_or_else(|e| e.into_inner()) = rest;
        let mut matrix = self.pattern.with_values(values);
        matrix.mirror_lower_blocks();
        matrix
    }
}

impl BlockSparse {
    /// `JᵀJ` of the row groups, for `points` control points of `size` parameters each.
    ///
    /// # Panics
    /// If a group's columns name a point past `points`.
    pub fn normal_matrix(groups: &[RowGroup], points: usize, size: usize) -> Self {
        NormalPlan::new(groups, points, size).normal_matrix(groups)
    }

    /// The blocks the groups of columns `sets` see, their values left empty.
    fn pattern<'c>(sets: impl Iterator<Item = &'c [usize]>, points: usize, size: usize) -> Self {
        assert!(size > 0, "blocks of no parameters");
        let sets: HashSet<Vec<u32>> = sets
            .map(|columns| {
                let mut set = group_points(columns, size).0;
                set.sort_unstable();
                set
            })
            .collect();
        let mut rows: Vec<Vec<u32>> = vec![Vec::new(); points];
        for set in &sets {
            for &a in set {
                rows[a as usize].extend_from_slice(set);
            }
        }
        rows.par_iter_mut().for_each(|row| {
            row.sort_unstable();
            row.dedup();
        });
        let mut starts = Vec::with_capacity(points + 1);
        starts.push(0);
        for row in &rows {
            starts.push(starts.last().unwrap() + row.len());
        }
        let neighbours: Vec<u32> = rows.concat();
        Self {
            size,
            starts,
            neighbours,
            values: Vec::new(),
            factorisation: Arc::default(),
        }
    }

    /// This matrix's pattern (and its factorisation's, shared) with the blocks `values`.
    fn with_values(&self, values: Vec<f64>) -> Self {
        assert_eq!(values.len(), self.stored_blocks() * self.size * self.size);
        Self {
            size: self.size,
            starts: self.starts.clone(),
            neighbours: self.neighbours.clone(),
            values,
            factorisation: Arc::clone(&self.factorisation),
        }
    }

    /// The index of block `(i, j)` among the stored ones.
    fn slot(&self, i: u32, j: u32) -> Option<usize> {
        let range = self.starts[i as usize]..self.starts[i as usize + 1];
        self.neighbours[range.clone()]
            .binary_search(&j)
            .ok()
            .map(|k| range.start + k)
    }

    /// Adds `Σ J_Gᵀ J_G` over groups of the same `columns` (their Jacobians `jacobians`)
    /// into the blocks on and above the diagonal of `values` (laid out as `self.values`);
    /// `block_slots` are the plan's for the run (empty where its columns are not whole
    /// points), `scratch` is working space.
    ///
    /// A run of few rows over whole points of a few parameters each is summed pair of
    /// points by pair straight into its blocks; any other into a local `JᵀJ` first, its
    /// upper triangle in contiguous rows (vectorised), then added into the blocks once,
    /// however many rows it has. Either way every entry is the same sum of the same
    /// products in the same order, then added into its block.
    fn add_run<'g>(
        &self,
        values: &mut [f64],
        scratch: &mut RunScratch,
        columns: &[usize],
        jacobians: impl Iterator<Item = &'g [f64]> + Clone,
        block_slots: &[u32],
    ) {
        let width = columns.len();
        let entries: usize = jacobians.clone().map(|j| j.len()).sum();
        if !block_slots.is_empty() && entries <= PAIRWISE_ROWS * width {
            let (v, s, c, b) = (&mut *values, &mut *scratch, columns, block_slots);
            match self.size {
                1 => return self.add_pairs::<1, 2>(v, s, jacobians, c, b),
                2 => return self.add_pairs::<2, 2>(v, s, jacobians, c, b),
                3 => return self.add_pairs::<3, 4>(v, s, jacobians, c, b),
                4 => return self.add_pairs::<4, 4>(v, s, jacobians, c, b),
                5 => return self.add_pairs::<5, 8>(v, s, jacobians, c, b),
                6 => return self.add_pairs::<6, 8>(v, s, jacobians, c, b),
                _ => {}
            }
        }
        let local_h = &mut scratch.local_h;
        local_h.clear();
        local_h.resize(width * width, 0.0);
        for row in jacobians.flat_map(|j| j.chunks_exact(width)) {
            crate::tcf::simd::add_upper_outer_product(local_h, row);
        }
        if block_slots.is_empty() {
            self.scatter(values, scratch, columns);
        } else {
            self.scatter_blocks(values, &scratch.local_h, columns, block_slots);
        }
    }

    /// Adds `Σ rowᵀ row` over the rows of the run's Jacobians `jacobians` (row-major over
    /// `columns`, whole points of `S` parameters each, [`whole_points`]) into the blocks
    /// `block_slots` of each pair of its points: the rows copied with each point's
    /// parameters in a vector of `W ≥ S` lanes (zero past `S`), per pair its `S × S` sums
    /// of products over the rows ([`crate::tcf::simd::point_pair_sums`]), then into the
    /// block. As in [`crate::tcf::simd::add_upper_outer_product`], the products of an
    /// entry that is zero with the entries after it are skipped.
    fn add_pairs<'g, const S: usize, const W: usize>(
        &self,
        values: &mut [f64],
        scratch: &mut RunScratch,
        jacobians: impl Iterator<Item = &'g [f64]>,
        columns: &[usize],
        block_slots: &[u32],
    ) {
        let width = columns.len();
        let points = width / S;
        let point = |e: usize| columns[e * S] / S;
        let padded = &mut scratch.padded;
        padded.clear();
        for row in jacobians.flat_map(|j| j.chunks_exact(width)) {
            for x in row.chunks_exact(S) {
                padded.extend_from_slice(x);
                padded.extend_from_slice(&[0.0; W][S..]);
            }
        }
        let sums = &mut scratch.pair_sums;
        sums.clear();
        sums.resize(block_slots.len() * S * W, 0.0);
        let sums = sums.as_chunks_mut::<W>().0;
        crate::tcf::simd::point_pair_sums::<S, W>(padded.as_chunks::<W>().0, points, sums);
        for (((pa, pb), &slot), sums) in point_pairs(points)
            .zip(block_slots)
            .zip(sums.chunks_exact(S))
        {
            let slot = slot as usize;
            let block = &mut values[slot * S * S..(slot + 1) * S * S];
            // Entry (ka, kb) sums row[a] row[b] for the lower local index a; on the
            // diagonal block that is (min, max).
            add_to_block(block, S, point(pa) > point(pb), |ka, kb| {
                if pa == pb {
                    sums[ka.min(kb)][ka.max(kb)]
                } else {
                    sums[ka][kb]
                }
            });
        }
    }

    /// Adds the local upper triangle `local_h` of a run over whole points (`columns`,
    /// [`whole_points`]) into the blocks `block_slots` of each pair of its points, block
    /// by block.
    fn scatter_blocks(
        &self,
        values: &mut [f64],
        local_h: &[f64],
        columns: &[usize],
        block_slots: &[u32],
    ) {
        let (size, s2, width) = (self.size, self.size * self.size, columns.len());
        let point = |e: usize| columns[e * size] / size;
        for ((pa, pb), &slot) in point_pairs(width / size).zip(block_slots) {
            let slot = slot as usize;
            let block = &mut values[slot * s2..(slot + 1) * s2];
            add_to_block(block, size, point(pa) > point(pb), |ka, kb| {
                let (a, b) = (pa * size + ka, pb * size + kb);
                local_h[a.min(b) * width + a.max(b)]
            });
        }
    }

    /// Adds the local upper triangle of a run over any `columns` (scratch.local_h) into
    /// the blocks on and above the diagonal, entry by entry.
    fn scatter(&self, values: &mut [f64], scratch: &mut RunScratch, columns: &[usize]) {
        let width = columns.len();
        let (points, local) = group_points(columns, self.size);
        let (g, s2) = (points.len(), self.size * self.size);
        let RunScratch {
            slots,
            within,
            targets,
            target_starts,
            local_h,
            ..
        } = scratch;
        slots.clear();
        for &a in &points {
            for &b in &points {
                slots.push(
                    self.slot(a, b)
                        .expect("the pattern holds every pair of a group"),
                );
            }
        }
        // Where entry (a, b) goes, less a's row within its block: for each of the
        // group's points as a's, b's block and b's column within it, for the b of points
        // not before a's. The lower blocks are the upper ones' mirror, made once for the
        // whole sum ([`Self::mirror_lower_blocks`]).
        within.clear();
        within.extend(columns.iter().map(|c| c % self.size));
        targets.clear();
        target_starts.clear();
        for pa in 0..g {
            target_starts.push(targets.len());
            let row = &slots[pa * g..(pa + 1) * g];
            targets.extend(
                local
                    .iter()
                    .zip(within.iter())
                    .enumerate()
                    .filter(|&(_, (&pb, _))| points[pb] >= points[pa])
                    .map(|(b, (&pb, &k))| (b, row[pb] * s2 + k)),
            );
        }
        target_starts.push(targets.len());
        for (a, (&pa, &k)) in local.iter().zip(within.iter()).enumerate() {
            let base = k * self.size;
            for &(b, t) in &targets[target_starts[pa]..target_starts[pa + 1]] {
                let (low, high) = (a.min(b), a.max(b));
                values[t + base] += local_h[low * width + high];
            }
        }
    }

    /// Every block below the diagonal set to its mirror's transpose, once the blocks on
    /// and above it are summed.
    fn mirror_lower_blocks(&mut self) {
        let (size, s2) = (self.size, self.size * self.size);
        for i in 0..self.starts.len() - 1 {
            for k in self.starts[i]..self.starts[i + 1] {
                let j = self.neighbours[k];
                if j as usize >= i {
                    break;
                }
                let upper = self.slot(j, i as u32).expect("the pattern is symmetric");
                for r in 0..size {
                    for c in 0..size {
                        self.values[k * s2 + r * size + c] = self.values[upper * s2 + c * size + r];
                    }
                }
            }
        }
    }

    /// Parameters in all: points × size.
    pub fn len(&self) -> usize {
        (self.starts.len() - 1) * self.size
    }

    /// The whole matrix, dense (zero outside the stored blocks).
    pub fn to_dense(&self) -> nalgebra::DMatrix<f64> {
        let (size, s2) = (self.size, self.size * self.size);
        let mut dense = nalgebra::DMatrix::zeros(self.len(), self.len());
        for i in 0..self.starts.len() - 1 {
            for k in self.starts[i]..self.starts[i + 1] {
                let j = self.neighbours[k] as usize;
                let block = &self.values[k * s2..(k + 1) * s2];
                for (a, row) in block.chunks_exact(size).enumerate() {
                    for (b, &v) in row.iter().enumerate() {
                        dense[(i * size + a, j * size + b)] = v;
                    }
                }
            }
        }
        dense
    }

    /// Whether the matrix has no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Blocks stored (of points² possible).
    fn stored_blocks(&self) -> usize {
        self.neighbours.len()
    }

    /// Diagonal entry `i` (0 for a point no group sees).
    pub fn diagonal_entry(&self, i: usize) -> f64 {
        let (point, k) = (i / self.size, i % self.size);
        self.slot(point as u32, point as u32).map_or(0.0, |slot| {
            self.values[slot * self.size * self.size + k * self.size + k]
        })
    }

    /// The diagonal.
    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.len()).map(|i| self.diagonal_entry(i)).collect()
    }

    /// Solves `(self + diag(shift)) x = b` by a sparse Cholesky factorisation (faer's, with
    /// a fill-reducing ordering), the rows and columns of `held` parameters replaced by the
    /// identity's and their right-hand side by 0, so their step is 0. `None` when the
    /// shifted matrix is not positive definite.
    ///
    /// # Panics
    /// If `shift`, `held` or `b` is not `self.len()` long.
    pub fn solve_shifted(&self, shift: &[f64], held: &[bool], b: &[f64]) -> Option<Vec<f64>> {
        let n = self.len();
        assert_eq!(b.len(), n, "right-hand side length");
        let llt = self.factor(shift, held)?;
        let mut x: Vec<f64> = b
            .iter()
            .zip(held)
            .map(|(&v, &h)| if h { 0.0 } else { v })
            .collect();
        llt.solve_in_place(MatMut::from_column_major_slice_mut(&mut x, n, 1));
        x.iter().all(|v| v.is_finite()).then_some(x)
    }

    /// The diagonal of the inverse of `self + diag(shift)` with the `held` parameters left
    /// out (0 for them): the variances of a covariance `self⁻¹`, correlations included.
    /// `None` when the rest is not positive definite.
    ///
    /// # Panics
    /// If `shift` or `held` is not `self.len()` long.
    pub fn inverse_diagonal(&self, shift: &[f64], held: &[bool]) -> Option<Vec<f64>> {
        /// Unit vectors solved for at once.
        const BATCH: usize = 64;
        let n = self.len();
        let llt = self.factor(shift, held)?;
        let free: Vec<usize> = (0..n).filter(|&i| !held[i]).collect();
        let mut diagonal = vec![0.0; n];
        let mut columns = vec![0.0; n * BATCH];
        for batch in free.chunks(BATCH) {
            columns.fill(0.0);
            for (k, &i) in batch.iter().enumerate() {
                columns[k * n + i] = 1.0;
            }
            let rhs = &mut columns[..n * batch.len()];
            llt.solve_in_place(MatMut::from_column_major_slice_mut(rhs, n, batch.len()));
            for (k, &i) in batch.iter().enumerate() {
                diagonal[i] = rhs[k * n + i];
            }
        }
        diagonal
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            .then_some(diagonal)
    }

    /// The sparse Cholesky factor of `self + diag(shift)`, `held` rows and columns replaced
    /// by the identity's. The pattern is every stored block's whatever is held (held
    /// entries are zeros), so its column structure and symbolic factorisation (the
    /// fill-reducing ordering and the factor's structure) are made once per pattern and
    /// shared by every matrix of it.
    fn factor(&self, shift: &[f64], held: &[bool]) -> Option<Llt<usize, f64>> {
        let n = self.len();
        assert!(shift.len() == n && held.len() == n, "lengths");
        let shared = self.factorisation.get_or_init(|| self.factorisation());
        let structure = shared.structure.as_ref();
        let (starts, rows) = (structure.col_ptr(), structure.row_idx());
        let mut values: Vec<f64> = shared
            .sources
            .iter()
            .map(|s| s.map_or(0.0, |s| self.values[s]))
            .collect();
        for c in 0..n {
            let column = starts[c]..starts[c + 1];
            // The diagonal first.
            values[column.start] = if held[c] {
                1.0
            } else {
                values[column.start] + shift[c]
            };
            for e in column.start + 1..column.end {
                if held[c] || held[rows[e]] {
                    values[e] = 0.0;
                }
            }
        }
        let symbolic = shared.symbolic.clone()?;
        let matrix = SparseColMatRef::new(structure, &values);
        Llt::try_new_with_symbolic(symbolic, matrix, Side::Lower).ok()
    }

    /// The pattern's lower triangle by columns, where each entry comes from, and its
    /// symbolic factorisation: entry `(r, c)`, `r ≥ c`, is entry `(r, c)` of the block of
    /// r's point and c's.
    fn factorisation(&self) -> Factorisation {
        let (n, size, s2) = (self.len(), self.size, self.size * self.size);
        let mut starts = Vec::with_capacity(n + 1);
        let mut rows = Vec::new();
        let mut sources = Vec::new();
        for i in 0..self.starts.len() - 1 {
            let neighbours = &self.neighbours[self.starts[i]..self.starts[i + 1]];
            let below: Vec<u32> = neighbours
                .iter()
                .copied()
                .filter(|&j| j as usize >= i)
                .collect();
            for k in 0..size {
                let c = i * size + k;
                starts.push(rows.len());
                // A point no group sees has no diagonal block: its diagonal is the shift's.
                if below.first() != Some(&(i as u32)) {
                    rows.push(c);
                    sources.push(None);
                }
                for &j in &below {
                    let slot = self.slot(j, i as u32).expect("the pattern is symmetric");
                    for a in 0..size {
                        let r = j as usize * size + a;
                        if r >= c {
                            rows.push(r);
                            sources.push(Some(slot * s2 + a * size + k));
                        }
                    }
                }
            }
        }
        starts.push(rows.len());
        let structure = SymbolicSparseColMat::new_checked(n, n, starts, None, rows);
        let symbolic = SymbolicLlt::try_new(structure.as_ref(), Side::Lower).ok();
        Factorisation {
            structure,
            sources,
            symbolic,
        }
    }

    /// `self · v`, block row by block row (in parallel; each row summed in a fixed order).
    ///
    /// # Panics
    /// If `v.len() != self.len()`.
    pub fn apply(&self, v: &[f64]) -> Vec<f64> {
        assert_eq!(v.len(), self.len(), "vector length");
        let (size, s2) = (self.size, self.size * self.size);
        let mut out = vec![0.0; v.len()];
        out.par_chunks_mut(size).enumerate().for_each(|(i, out)| {
            for k in self.starts[i]..self.starts[i + 1] {
                let j = self.neighbours[k] as usize;
                let block = &self.values[k * s2..(k + 1) * s2];
                let x = &v[j * size..(j + 1) * size];
                for (o, block_row) in out.iter_mut().zip(block.chunks_exact(size)) {
                    *o += block_row.iter().zip(x).map(|(b, x)| b * x).sum::<f64>();
                }
            }
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A group's columns and Jacobian, owned.
    type OwnedGroup = (Vec<usize>, Vec<f64>);

    /// Borrowed views of owned groups.
    fn views(groups: &[OwnedGroup]) -> Vec<RowGroup<'_>> {
        groups
            .iter()
            .map(|(c, v)| (c.as_slice(), v.as_slice()))
            .collect()
    }

    /// Numbers in [−½, ½) from a linear congruential generator seeded with `seed`: the same
    /// on every machine, so a failure can be replayed.
    fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    /// Groups of rows over overlapping points, some sharing their point sets, with the dense
    /// Jacobian they make together.
    fn groups() -> (Vec<OwnedGroup>, DMatrix<f64>) {
        let (points, size) = (7, 3);
        let sets: [&[usize]; 5] = [&[0, 2, 5], &[5, 2, 0], &[1], &[3, 4, 5, 6], &[6, 0]];
        let mut groups = Vec::new();
        let mut dense_rows: Vec<Vec<f64>> = Vec::new();
        let mut next = uniform(1);
        for (n, set) in sets.iter().enumerate() {
            let columns: Vec<usize> = set
                .iter()
                .flat_map(|&p| (0..size).map(move |k| p * size + k))
                .collect();
            let rows = 3 * (n + 1);
            let mut jacobian = Vec::new();
            for _ in 0..rows {
                let mut dense = vec![0.0; points * size];
                for &c in &columns {
                    // Some exact zeros, which the sum skips.
                    let value = if (c + dense_rows.len()) % 5 == 1 {
                        0.0
                    } else {
                        next()
                    };
                    jacobian.push(value);
                    dense[c] = value;
                }
                dense_rows.push(dense);
            }
            groups.push((columns, jacobian));
        }
        // Groups over single parameters, as the priors have: one, and two of two points.
        for columns in [vec![4], vec![5, 18]] {
            let mut dense = vec![0.0; points * size];
            let mut jacobian = Vec::new();
            for &c in &columns {
                let value = next();
                jacobian.push(value);
                dense[c] = value;
            }
            dense_rows.push(dense);
            groups.push((columns, jacobian));
        }
        let j = DMatrix::from_fn(dense_rows.len(), points * size, |r, c| dense_rows[r][c]);
        (groups, j)
    }

    #[test]
    fn the_normal_matrix_and_its_product_match_the_dense_ones() {
        let (groups, j) = groups();
        let views = views(&groups);
        let sparse = BlockSparse::normal_matrix(&views, 7, 3);
        let h = j.transpose() * &j;
        assert_eq!(sparse.len(), 21);
        // Pairs seen together: {0,2,5}² (9), {1}² (1), {3,4,5,6}² (16, one of them (5,5)
        // again), {0,6}² (2 new ones), then {1}² again and {1,6}² (2 new ones).
        assert_eq!(sparse.stored_blocks(), 9 + 1 + 15 + 2 + 2);
        let v: Vec<f64> = (0..21).map(|i| (i as f64 * 0.37).sin()).collect();
        let dense = &h * nalgebra::DVector::from_vec(v.clone());
        for (a, b) in sparse.apply(&v).iter().zip(dense.iter()) {
            assert!((a - b).abs() < 1e-12, "{a} {b}");
        }
        for (i, d) in sparse.diagonal().iter().enumerate() {
            assert!((d - h[(i, i)]).abs() < 1e-12);
        }
        // Every entry, diagonal blocks included: the product with each unit vector is a
        // column of the matrix.
        for c in 0..21 {
            let mut e = vec![0.0; 21];
            e[c] = 1.0;
            for (r, value) in sparse.apply(&e).iter().enumerate() {
                assert!((value - h[(r, c)]).abs() < 1e-12, "({r}, {c})");
            }
        }
        // A plan serves the groups it was made for, with new Jacobians, and no others.
        let plan = NormalPlan::new(&views, 7, 3);
        let doubled: Vec<Vec<f64>> = groups
            .iter()
            .map(|(_, j)| j.iter().map(|v| 2.0 * v).collect())
            .collect();
        let again: Vec<RowGroup> = groups
            .iter()
            .zip(&doubled)
            .map(|((c, _), j)| (c.as_slice(), j.as_slice()))
            .collect();
        assert!(plan.serves(&again));
        assert_eq!(
            plan.normal_matrix(&again),
            BlockSparse::normal_matrix(&again, 7, 3)
        );
        let fewer = &views[..views.len() - 1];
        let mut other = views.clone();
        other.swap(0, 1);
        assert!(!plan.serves(fewer) && !plan.serves(&other));
    }

    #[test]
    fn short_and_long_runs_sum_the_same_products_in_the_same_order() {
        // One run over points 4, 1 and 3 (the higher first, so blocks are flipped), of
        // rows few enough to be summed pair by pair and too many, for sizes the pairs
        // are specialised for and one they are not: every entry must be, bit for bit,
        // the sum over the rows in order of row[a] row[b] (a the lower local index, its
        // zero rows skipped).
        let mut next = uniform(7);
        for size in 1..=7 {
            for rows in [2, PAIRWISE_ROWS, PAIRWISE_ROWS + 1, 40] {
                let points = [4usize, 1, 3];
                let columns: Vec<usize> = points
                    .iter()
                    .flat_map(|&p| (0..size).map(move |k| p * size + k))
                    .collect();
                let width = columns.len();
                let jacobian: Vec<f64> = (0..rows * width)
                    .map(|i| if i % 7 == 3 { 0.0 } else { next() })
                    .collect();
                let n = 5 * size;
                let mut expected = vec![0.0; n * n];
                for a in 0..width {
                    for b in a..width {
                        let mut sum = 0.0;
                        for row in jacobian.chunks_exact(width) {
                            if row[a] != 0.0 {
                                sum += row[a] * row[b];
                            }
                        }
                        expected[columns[a] * n + columns[b]] = sum;
                        expected[columns[b] * n + columns[a]] = sum;
                    }
                }
                let matrix =
                    BlockSparse::normal_matrix(&[(columns.as_slice(), &jacobian)], 5, size);
                for c in 0..n {
                    let mut e = vec![0.0; n];
                    e[c] = 1.0;
                    for (r, value) in matrix.apply(&e).iter().enumerate() {
                        assert_eq!(
                            value.to_bits(),
                            expected[r * n + c].to_bits(),
                            "size {size}, {rows} rows, entry ({r}, {c})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_dense_matrix_is_the_blocks_in_place() {
        // Point 7 is seen by nothing: its rows and columns are zero.
        let (groups, j) = groups();
        let sparse = BlockSparse::normal_matrix(&views(&groups), 8, 3);
        let dense = sparse.to_dense();
        let mut expected = DMatrix::zeros(24, 24);
        expected
            .view_mut((0, 0), (21, 21))
            .copy_from(&(j.transpose() * &j));
        assert_eq!(dense.shape(), (24, 24));
        for (a, b) in dense.iter().zip(expected.iter()) {
            assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} against {b}");
        }
        for c in 0..24 {
            let mut e = vec![0.0; 24];
            e[c] = 1.0;
            let column: Vec<f64> = dense.column(c).iter().copied().collect();
            assert_eq!(sparse.apply(&e), column, "column {c}");
        }
    }

    #[test]
    fn damped_steps_match_the_dense_solve_and_hold_what_they_are_told() {
        let (groups, j) = groups();
        let views = views(&groups);
        // Point 7 (parameters 21..24) is seen by nothing: the shift alone holds it.
        let sparse = BlockSparse::normal_matrix(&views, 8, 3);
        let mut h = DMatrix::zeros(24, 24);
        h.view_mut((0, 0), (21, 21))
            .copy_from(&(j.transpose() * &j));
        let shift: Vec<f64> = (0..24).map(|i| 0.1 + 0.01 * i as f64).collect();
        let mut held = vec![false; 24];
        held[2] = true;
        held[13] = true;
        let b: Vec<f64> = (0..24).map(|i| (i as f64 * 0.7).cos()).collect();
        let x = sparse.solve_shifted(&shift, &held, &b).unwrap();
        // The same system, dense: held rows and columns replaced by the identity's.
        let mut a = h.clone();
        for i in 0..24 {
            a[(i, i)] += shift[i];
        }
        let mut rhs = nalgebra::DVector::from_vec(b.clone());
        for i in (0..24).filter(|&i| held[i]) {
            a.row_mut(i).fill(0.0);
            a.column_mut(i).fill(0.0);
            a[(i, i)] = 1.0;
            rhs[i] = 0.0;
        }
        let dense = a.cholesky().unwrap().solve(&rhs);
        for (i, (s, d)) in x.iter().zip(dense.iter()).enumerate() {
            assert!((s - d).abs() < 1e-10 * d.abs().max(1.0), "{i}: {s} {d}");
        }
        assert_eq!((x[2], x[13]), (0.0, 0.0));
        // Without the shift, the unseen point makes it singular: refused, not NaN.
        assert!(sparse.solve_shifted(&[0.0; 24], &[false; 24], &b).is_none());
        // The inverse's diagonal with the unseen point and two more held, against the
        // dense inverse of the rest.
        let mut held = vec![false; 24];
        for i in [2, 13, 21, 22, 23] {
            held[i] = true;
        }
        let free: Vec<usize> = (0..24).filter(|&i| !held[i]).collect();
        let sub = DMatrix::from_fn(free.len(), free.len(), |a, b| h[(free[a], free[b])]);
        let inverse = sub.cholesky().unwrap().inverse();
        let diagonal = sparse.inverse_diagonal(&[0.0; 24], &held).unwrap();
        for (a, &i) in free.iter().enumerate() {
            let d = inverse[(a, a)];
            assert!(
                (diagonal[i] - d).abs() < 1e-9 * d,
                "{i}: {} {d}",
                diagonal[i]
            );
        }
        assert!(held.iter().zip(&diagonal).all(|(&h, &d)| !h || d == 0.0));
        assert!(sparse.inverse_diagonal(&[0.0; 24], &[false; 24]).is_none());
    }

    #[test]
    fn the_sum_does_not_depend_on_the_threads() {
        let (groups, _) = groups();
        let views = views(&groups);
        let many = BlockSparse::normal_matrix(&views, 7, 3);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| BlockSparse::normal_matrix(&views, 7, 3));
        assert_eq!(many, one);
    }

    #[test]
    fn only_columns_of_whole_points_in_turn_are_summed_block_by_block() {
        assert_eq!(whole_points(&[3, 4, 5, 0, 1, 2], 3), Some(vec![1, 0]));
        // Out of order within a point, a part of a point, a point's columns split.
        assert_eq!(whole_points(&[3, 5, 4], 3), None);
        assert_eq!(whole_points(&[4], 3), None);
        assert_eq!(whole_points(&[4, 5, 6], 3), None);
        assert_eq!(whole_points(&[], 3), None);
    }

    #[test]
    fn points_no_group_sees_have_empty_rows() {
        let sparse = BlockSparse::normal_matrix(&[(&[3, 2], &[2.0, 1.0])], 3, 2);
        assert_eq!(sparse.stored_blocks(), 1);
        assert_eq!(sparse.diagonal(), vec![0.0, 0.0, 1.0, 4.0, 0.0, 0.0]);
        assert_eq!(sparse.apply(&[1.0; 6]), vec![0.0, 0.0, 3.0, 6.0, 0.0, 0.0]);
    }
}
