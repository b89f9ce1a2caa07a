//! The residual blocks of a problem at a parameter vector, and their Jacobian rows: the
//! local attributes interpolated at every sample, the texture's phase, gradient and value
//! there with their derivatives (dual numbers, [`crate::fit::local`]), chained through the
//! weights to every parameter of the control points the sample's weight row holds.

use std::borrow::Cow;
use std::sync::Mutex;

use glam::{DMat3, DVec2, DVec3};
use nalgebra::DVector;
use rayon::prelude::*;

use crate::project::Levels;
use crate::tcf::ControlSet;

use super::far_field::Correction;
use super::layout::point_attributes;
use super::{GeometricProblem, POSITION, Photometric, TIE_WEIGHT, UNDEFINED_RESIDUAL_SCALES};
use crate::fit::colours::ColourSample;
use crate::fit::local::index::ROTATION;
use crate::fit::local::{LOCAL, LocalDerivatives, local_derivatives, local_value};
use crate::fit::observations::{Sample, StrokeSamples};
use crate::fit::weights::{LogRow, Row, WeightTable, Weighting};

/// Samples whose residual blocks one task of the thread pool makes into one [`Blocks`]:
/// large enough that a piece's vectors grow a few times, small enough to spread over the
/// threads.
const PIECE: usize = 512;

/// Strokes whose residual blocks one task makes into one [`Blocks`]: a stroke is tens of
/// level samples, so as many samples as a [`PIECE`] in all.
const STROKE_PIECE: usize = 32;

/// Residual blocks, one after another in shared vectors: every sample, stroke and tie
/// gives one block (empty where it says nothing), and a block is the ranges of these
/// vectors between its ends and the ones before. Hundreds of thousands of pixels are
/// then a few vectors, not four of their own each.
#[derive(Default)]
pub(super) struct Blocks {
    residuals: Vec<f64>,
    /// The parameters each block's Jacobian touches.
    columns: Vec<usize>,
    /// Each block's Jacobian over its columns, row-major, one row per residual; or, where
    /// the block's Jacobian is rank one (it has shares), its one row `g`.
    jacobian: Vec<f64>,
    /// Of a rank-one Jacobian `J = u gᵀ`, the unit vector u, one share per residual: then
    /// `JᵀJ = g gᵀ` and `Jᵀr = (u · r) g`, a third of the work for a pixel's three
    /// colours.
    shares: Vec<f64>,
    /// Per block, where its residuals, columns, Jacobian and shares end.
    ends: Vec<[usize; 4]>,
    /// Per block, its robust cost.
    costs: Vec<f64>,
}

impl Blocks {
    /// Room for `blocks` more blocks of `residuals`, `columns`, `jacobian` and `shares`
    /// more entries in all.
    fn reserve(&mut self, blocks: usize, [residuals, columns, jacobian, shares]: [usize; 4]) {
        self.ends.reserve(blocks);
        self.costs.reserve(blocks);
        self.residuals.reserve(residuals);
        self.columns.reserve(columns);
        self.jacobian.reserve(jacobian);
        self.shares.reserve(shares);
    }

    /// No blocks, the vectors' room kept.
    fn clear(&mut self) {
        self.residuals.clear();
        self.columns.clear();
        self.jacobian.clear();
        self.shares.clear();
        self.ends.clear();
        self.costs.clear();
    }

    /// Ends the block whose entries were pushed since the last one ended, with its robust
    /// cost.
    fn finish(&mut self, cost: f64) {
        let ends = [
            self.residuals.len(),
            self.columns.len(),
            self.jacobian.len(),
            self.shares.len(),
        ];
        self.ends.push(ends);
        self.costs.push(cost);
    }

    /// Blocks in all.
    fn len(&self) -> usize {
        self.costs.len()
    }

    /// Block `b`.
    fn block(&self, b: usize) -> Block<'_> {
        let start = if b == 0 { [0; 4] } else { self.ends[b - 1] };
        let end = self.ends[b];
        Block {
            residuals: &self.residuals[start[0]..end[0]],
            columns: &self.columns[start[1]..end[1]],
            jacobian: &self.jacobian[start[2]..end[2]],
            shares: &self.shares[start[3]..end[3]],
        }
    }
}

/// The vectors of a problem's last residual blocks, kept for its next evaluation: at a
/// thousand points the blocks' columns alone are 42 MB a linearisation, and fresh pages
/// cost a fault and a clearing each (empty to start with: `Default::default()`).
#[derive(Default)]
pub struct BlockPool(Mutex<Vec<Blocks>>);

impl BlockPool {
    /// `count` pieces, emptied, with the vectors of the last ones as far as they go.
    fn take(&self, count: usize) -> Vec<Blocks> {
        let mut pieces = std::mem::take(&mut *self.0.lock().unwrap_or_else(|e| e.into_inner()));
        pieces.truncate(count);
        pieces.iter_mut().for_each(Blocks::clear);
        pieces.resize_with(count, Blocks::default);
        pieces
    }

    /// Keeps `pieces` for the next evaluation.
    fn keep(&self, pieces: Vec<Blocks>) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = pieces;
    }
}

/// One residual block: residuals, the parameter columns their Jacobian touches and its
/// rows over those columns (row-major; or a rank-one block's one row `g`, with `shares`).
#[derive(Clone, Copy)]
pub(super) struct Block<'a> {
    pub(super) residuals: &'a [f64],
    pub(super) columns: &'a [usize],
    jacobian: &'a [f64],
    shares: &'a [f64],
}

impl<'a> Block<'a> {
    /// Rows whose `JᵀJ` is the block's: the Jacobian's own, or a rank-one block's `g`.
    pub(super) fn normal_rows(&self) -> &'a [f64] {
        self.jacobian
    }

    /// Adds the block's `Jᵀr` into `g` (indexed by parameter): row by row, or for a
    /// rank-one block `(u · r) g` at once.
    pub(super) fn add_gradient(&self, g: &mut [f64]) {
        let width = self.columns.len().max(1);
        let mut add = |r: f64, row: &[f64]| {
            for (&c, j) in self.columns.iter().zip(row) {
                g[c] += j * r;
            }
        };
        if self.shares.is_empty() {
            for (&r, row) in self.residuals.iter().zip(self.jacobian.chunks_exact(width)) {
                add(r, row);
            }
        } else {
            let along = self.shares.iter().zip(self.residuals).map(|(u, r)| u * r);
            add(along.sum(), self.jacobian);
        }
    }

    /// Residual k's Jacobian row over the block's columns, into `out`.
    pub(super) fn jacobian_row(&self, k: usize, out: &mut Vec<f64>) {
        let width = self.columns.len();
        out.clear();
        match self.shares.get(k) {
            Some(u) => out.extend(self.jacobian.iter().map(|g| u * g)),
            None => out.extend_from_slice(&self.jacobian[k * width..(k + 1) * width]),
        }
    }
}

/// Every residual block of a problem at a parameter vector, in pieces made in parallel,
/// in the order of the samples, strokes and ties; the pieces go back to their pool when
/// the list is dropped.
pub(super) struct BlockList<'p> {
    pieces: Vec<Blocks>,
    /// The index of each piece's first block, and the blocks in all last.
    starts: Vec<usize>,
    pool: &'p BlockPool,
}

impl Drop for BlockList<'_> {
    fn drop(&mut self) {
        self.pool.keep(std::mem::take(&mut self.pieces));
    }
}

impl<'p> BlockList<'p> {
    fn new(pieces: Vec<Blocks>, pool: &'p BlockPool) -> Self {
        let mut starts = Vec::with_capacity(pieces.len() + 1);
        starts.push(0);
        for piece in &pieces {
            starts.push(starts.last().unwrap() + piece.len());
        }
        Self {
            pieces,
            starts,
            pool,
        }
    }

    /// Blocks in all.
    pub(super) fn len(&self) -> usize {
        *self.starts.last().unwrap()
    }

    /// Every block, in order.
    pub(super) fn iter(&self) -> impl Iterator<Item = Block<'_>> {
        self.range(0..self.len())
    }

    /// The blocks `range`, in order.
    pub(super) fn range(&self, range: std::ops::Range<usize>) -> impl Iterator<Item = Block<'_>> {
        // The piece holding the first block: the last that starts at or before it.
        let first = self.starts.partition_point(|&s| s <= range.start) - 1;
        let skip = range.start - self.starts[first];
        self.pieces[first.min(self.pieces.len())..]
            .iter()
            .flat_map(|piece| (0..piece.len()).map(move |b| piece.block(b)))
            .skip(skip)
            .take(range.len())
    }

    /// The blocks' robust cost, summed in order.
    pub(super) fn cost(&self) -> f64 {
        self.pieces.iter().flat_map(|p| p.costs.iter()).sum()
    }

    /// Residuals in all.
    pub(super) fn residual_count(&self) -> usize {
        self.pieces.iter().map(|p| p.residuals.len()).sum()
    }
}

/// The derivatives of a sample's phase and phase gradient (world frame, per mesh unit)
/// with respect to one parameter.
#[derive(Debug, Clone, Copy, Default)]
struct Column {
    phase: f64,
    gradient: DVec3,
}

/// The weight tables a stage evaluates with: the observations' own, or rebuilt from the
/// set's positions while they are fitted.
pub(super) struct Tables<'t> {
    pub(super) directions: Cow<'t, WeightTable>,
    pub(super) levels: Cow<'t, WeightTable>,
    pub(super) pixels: Option<Cow<'t, WeightTable>>,
}

/// Appends the parameter columns of the control points `points` to `columns`: each
/// point's block in turn.
fn extend_columns(columns: &mut Vec<usize>, points: &[u32], per_point: usize) {
    let start = columns.len();
    columns.resize(start + points.len() * per_point, 0);
    for (block, &j) in columns[start..]
        .chunks_exact_mut(per_point.max(1))
        .zip(points)
    {
        for (k, column) in block.iter_mut().enumerate() {
            *column = j as usize * per_point + k;
        }
    }
}

impl GeometricProblem<'_> {
    /// The weight tables at the set `set` (with `ln f`'s derivatives if `with_jacobian`).
    pub(super) fn tables(&self, set: &ControlSet, with_jacobian: bool) -> Tables<'_> {
        let obs = self.observations;
        if !self.layout.moves_positions() {
            return Tables {
                directions: Cow::Borrowed(&obs.direction_weights),
                levels: Cow::Borrowed(&obs.level_weights),
                pixels: self.photometric.as_ref().map(|p| Cow::Borrowed(p.weights)),
            };
        }
        let weighting = Weighting::of_set(set, self.nearest);
        let table = |samples: Vec<DVec3>| {
            Cow::Owned(if with_jacobian {
                weighting.moving_table(&samples)
            } else {
                weighting.table(&samples)
            })
        };
        Tables {
            directions: table(obs.directions.iter().map(|s| s.position).collect()),
            levels: table(obs.levels.iter().map(|s| s.position).collect()),
            pixels: self
                .photometric
                .as_ref()
                .map(|p| table(p.samples.iter().map(|s| s.position).collect())),
        }
    }

    /// The derivatives of φ and ∇φ at a sample (local derivatives `l`, weight row
    /// `row`, and `log` from a moving table when positions are fitted) with respect to
    /// every parameter of every point of the row, point by point.
    fn columns(
        &self,
        attributes: &[[f64; LOCAL]],
        factors: &[f64],
        row: Row,
        log: Option<LogRow>,
        l: &LocalDerivatives,
    ) -> Vec<Column> {
        let (points, w, gw) = row;
        let per_point = self.layout.per_point();
        let held = !self.settings.exact_phase_gradient;
        // For positions: the interpolated attributes, Σ w ∇ln f and Σ ∂φ/∂A ∇A.
        let moving = log.map(|log| {
            let (a, ga) = self.interpolate(attributes, row, None);
            let mean = log
                .0
                .iter()
                .zip(w)
                .fold(DVec3::ZERO, |s, (g, w)| s + *g * *w);
            let gamma = (0..LOCAL).fold(DVec3::ZERO, |s, m| s + ga[m] * l.dphase[m]);
            (log, a, mean, gamma)
        });
        let mut out = vec![Column::default(); points.len() * per_point];
        for (e, (&j, (&w, &gw))) in points.iter().zip(w.iter().zip(gw)).enumerate() {
            let j = j as usize;
            // ∂φ and ∂∇φ of this point's position: Σ over attributes of their derivatives
            // times b = A_j − A (module docs).
            let position = moving.as_ref().map(|(log, a, mean, gamma)| {
                let (mut phase, mut gradient) = (0.0, DVec3::ZERO);
                for m in 0..LOCAL {
                    let b = attributes[j][m] - a[m];
                    phase += l.dphase[m] * b;
                    gradient += l.dphase_gradient[m] * b;
                }
                let (grad_u, hessian_u) = (log.0[e], log.1[e]);
                if held {
                    // ∇φ moves with the attributes only: −w b·∂∇φ/∂A ∇ln fᵀ.
                    return (phase, grad_u, DMat3::ZERO, gradient);
                }
                let lead = gradient + (grad_u - *mean) * phase - *gamma;
                (phase, grad_u, hessian_u, lead)
            });
            for k in 0..per_point {
                let local = self.layout.local(k);
                out[e * per_point + k] = if local >= POSITION {
                    let c = local - POSITION;
                    position.map_or(Column::default(), |(phase, grad_u, hessian, lead)| Column {
                        phase: -w * phase * grad_u[c],
                        gradient: -(lead * grad_u[c] + hessian.col(c) * phase) * w,
                    })
                } else {
                    let f = factors[j * per_point + k];
                    let a = &attributes[j];
                    let phase = self.layout.chain(k, a, f, &l.dphase);
                    let through_weights = if held { DVec3::ZERO } else { gw * phase };
                    Column {
                        phase: w * phase,
                        gradient: self.layout.chain(k, a, f, &l.dphase_gradient) * w
                            + through_weights,
                    }
                };
            }
        }
        out
    }

    /// The derivatives of the texture value v at a sample (weight row `row`, and `log` from
    /// a moving table when positions are fitted; `dvalue` its derivatives by the local
    /// attributes) by every parameter of every point of the row, point by point, appended
    /// to `values`: `w_j ∂v/∂A` chained to the parameter, and for a position
    /// `−w_j (∂v/∂A · (A_j − A)) ∇ln f_j`.
    fn value_columns(
        &self,
        attributes: &[[f64; LOCAL]],
        factors: &[f64],
        (row, log): (Row, Option<LogRow>),
        dvalue: &[f64; LOCAL],
        values: &mut Vec<f64>,
    ) {
        let (points, w, _) = row;
        let per_point = self.layout.per_point();
        let mean = log.map(|_| self.values_at(attributes, row, None));
        let start = values.len();
        values.resize(start + points.len() * per_point, 0.0);
        let out = &mut values[start..];
        for (e, (&j, &w)) in points.iter().zip(w).enumerate() {
            let point = &attributes[j as usize];
            let along = log.zip(mean.as_ref()).map(|(log, a)| {
                let value = (0..LOCAL).fold(0.0, |v, m| v + dvalue[m] * (point[m] - a[m]));
                (value, log.0[e])
            });
            for (k, out) in out[e * per_point..(e + 1) * per_point]
                .iter_mut()
                .enumerate()
            {
                let local = self.layout.local(k);
                *out = if local >= POSITION {
                    along.map_or(0.0, |(value, grad_u)| -w * value * grad_u[local - POSITION])
                } else {
                    let f = factors[j as usize * per_point + k];
                    w * self.layout.chain(k, point, f, dvalue)
                };
            }
        }
    }

    /// The local attributes at a sample whose weight row is `row`, and their world
    /// gradients (zero when the attributes are held for `∇φ`).
    pub(super) fn interpolate(
        &self,
        attributes: &[[f64; LOCAL]],
        row: Row,
        correction: Correction,
    ) -> ([f64; LOCAL], [DVec3; LOCAL]) {
        self.interpolate_with(
            attributes,
            row,
            correction,
            !self.settings.exact_phase_gradient,
        )
    }

    /// The local attributes at a sample whose weight row is `row`, without their
    /// gradients: all a value needs.
    fn values_at(
        &self,
        attributes: &[[f64; LOCAL]],
        row: Row,
        correction: Correction,
    ) -> [f64; LOCAL] {
        self.interpolate_with(attributes, row, correction, true).0
    }

    /// [`Self::interpolate`], the gradients left at zero (or the correction's) if `held`.
    fn interpolate_with(
        &self,
        attributes: &[[f64; LOCAL]],
        row: Row,
        correction: Correction,
        held: bool,
    ) -> ([f64; LOCAL], [DVec3; LOCAL]) {
        let (points, w, gw) = row;
        let (mut a, mut ga) = match correction {
            None => ([0.0; LOCAL], [DVec3::ZERO; LOCAL]),
            Some((values, gradients)) => (*values, gradients.copied().unwrap_or_default()),
        };
        for ((&j, w), gw) in points.iter().zip(w).zip(gw) {
            let point = &attributes[j as usize];
            for l in 0..LOCAL {
                a[l] += w * point[l];
                if !held {
                    ga[l] += *gw * point[l];
                }
            }
        }
        (a, ga)
    }

    /// Local derivatives at a surface point whose weight row is `row` (only the phase, its
    /// gradient and the value, all derivatives zero, when `with_jacobian` is false: a cost
    /// needs no more).
    pub(super) fn evaluate(
        &self,
        attributes: &[[f64; LOCAL]],
        position: DVec3,
        row: Row,
        correction: Correction,
        with_jacobian: bool,
    ) -> LocalDerivatives {
        if with_jacobian {
            return self.local(attributes, position, row, correction);
        }
        let (a, ga) = self.interpolate(attributes, row, correction);
        let (blend, ids) = self
            .textures
            .blend(row, !self.settings.exact_phase_gradient);
        let (phase, phase_gradient, value) = crate::fit::local::local_values(
            &blend[..ids],
            &self.params,
            position,
            &a,
            &ga,
            self.turbulence_on,
        );
        LocalDerivatives {
            phase,
            phase_gradient,
            dphase: [0.0; LOCAL],
            dphase_gradient: [DVec3::ZERO; LOCAL],
            value,
            dvalue: [0.0; LOCAL],
        }
    }

    /// Local derivatives at a surface point whose weight row is `row`.
    pub(super) fn local(
        &self,
        attributes: &[[f64; LOCAL]],
        position: DVec3,
        row: Row,
        correction: Correction,
    ) -> LocalDerivatives {
        let (a, ga) = self.interpolate(attributes, row, correction);
        let (blend, ids) = self
            .textures
            .blend(row, !self.settings.exact_phase_gradient);
        local_derivatives(
            &blend[..ids],
            &self.params,
            position,
            &a,
            &ga,
            self.turbulence_on,
        )
    }

    /// Every residual block at `x`; Jacobian rows only when asked.
    pub(super) fn rows(&self, x: &DVector<f64>, with_jacobian: bool) -> BlockList<'_> {
        let set = self.set_at(x);
        let (attributes, factors) = point_attributes(&set, &self.layout);
        let tables = self.tables(&set, with_jacobian);
        let obs = self.observations;
        let s = &self.settings;
        let per_point = self.layout.per_point();
        // Room for a piece's blocks: `residuals` and `shares` per block, and per point of
        // each block's weight rows (`points`) its columns and `rows` rows of the Jacobian.
        let room = |blocks: usize, residuals: usize, shares: usize, points: usize, rows: usize| {
            let columns = if with_jacobian { points * per_point } else { 0 };
            let shares = if with_jacobian { blocks * shares } else { 0 };
            [blocks * residuals, columns, columns * rows, shares]
        };
        // Pieces of `n` samples or strokes, `piece` to a piece, where they are residuals.
        let pieces_of = |on: bool, n: usize, piece: usize| if on { n.div_ceil(piece) } else { 0 };
        let pixels = match (&self.photometric, &tables.pixels) {
            (Some(photometric), Some(_)) => photometric.samples.len(),
            _ => 0,
        };
        let counts = [
            pieces_of(s.directions, obs.directions.len(), PIECE),
            pieces_of(s.levels.is_some(), obs.strokes.len(), STROKE_PIECE),
            pieces_of(true, pixels, PIECE),
        ];
        let mut pieces = self.block_pool.take(counts.iter().sum::<usize>() + 1);
        let (direction_pieces, rest) = pieces.split_at_mut(counts[0]);
        let (stroke_pieces, rest) = rest.split_at_mut(counts[1]);
        let (pixel_pieces, rest) = rest.split_at_mut(counts[2]);
        let ties = &mut rest[0];
        let direction = |out: &mut Blocks, i: usize, sample: &Sample| {
            let row = tables.directions.row(i);
            let l = self.evaluate(
                &attributes,
                sample.position,
                row,
                self.direction_correction(i),
                with_jacobian,
            );
            if l.phase.is_none() {
                return out.finish(0.0);
            }
            let points = row.0;
            let width = points.len() * per_point;
            if with_jacobian {
                extend_columns(&mut out.columns, points, per_point);
            }
            let ax = sample.pixel_rows[0].cross(sample.normal);
            let ay = sample.pixel_rows[1].cross(sample.normal);
            let m = DVec2::new(ax.dot(l.phase_gradient), ay.dot(l.phase_gradient));
            let q = m.length_squared();
            let scale2 = s.direction_scale * s.direction_scale;
            if !(q > 1e-300 && q.is_finite()) {
                // No vein direction here (the veins lie in the surface): as wrong as a
                // stroke can be, not free.
                let r = UNDEFINED_RESIDUAL_SCALES * s.direction_scale;
                let (rho, drho) = s.loss.rho(r * r / scale2);
                out.residuals.extend([drho.sqrt() * r, 0.0]);
                if with_jacobian {
                    out.jacobian.extend(std::iter::repeat_n(0.0, 2 * width));
                }
                return out.finish(0.5 * scale2 * rho);
            }
            let u = DVec2::new(m.x * m.x - m.y * m.y, 2.0 * m.x * m.y) / q;
            let t = sample.tangent;
            let target = DVec2::new(t.x * t.x - t.y * t.y, 2.0 * t.x * t.y);
            let r = u - target;
            let (rho, drho) = s.loss.rho(r.length_squared() / scale2);
            let root = drho.sqrt();
            out.residuals.extend([root * r.x, root * r.y]);
            if with_jacobian {
                let q2 = q * q;
                // ∂u/∂m, then ∂u/∂∇φ = ∂u/∂m · [axᵀ; ayᵀ].
                let (u0x, u0y) = (4.0 * m.x * m.y * m.y / q2, -4.0 * m.y * m.x * m.x / q2);
                let (u1x, u1y) = (
                    2.0 * m.y * (m.y * m.y - m.x * m.x) / q2,
                    2.0 * m.x * (m.x * m.x - m.y * m.y) / q2,
                );
                let e0 = (ax * u0x + ay * u0y) * root;
                let e1 = (ax * u1x + ay * u1y) * root;
                let columns =
                    self.columns(&attributes, &factors, row, tables.directions.log_row(i), &l);
                let start = out.jacobian.len();
                out.jacobian.resize(start + 2 * width, 0.0);
                let jac = &mut out.jacobian[start..];
                for (c, column) in columns.iter().enumerate() {
                    jac[c] = e0.dot(column.gradient);
                    jac[width + c] = e1.dot(column.gradient);
                }
            }
            out.finish(0.5 * scale2 * rho)
        };
        direction_pieces
            .par_iter_mut()
            .zip(obs.directions.par_chunks(PIECE))
            .enumerate()
            .for_each(|(c, (out, chunk))| {
                let first = c * PIECE;
                let points = (first..first + chunk.len())
                    .map(|i| tables.directions.row(i).0.len())
                    .sum();
                out.reserve(chunk.len(), room(chunk.len(), 2, 0, points, 2));
                for (k, sample) in chunk.iter().enumerate() {
                    direction(out, first + k, sample);
                }
            });
        let stroke = |out: &mut Blocks, stroke: &StrokeSamples, levels: Levels| {
            let range = stroke.levels.clone();
            if range.len() < 2 {
                return out.finish(0.0);
            }
            // The columns of every point any vertex weighs on (a cost needs none).
            let mut points: Vec<u32> = Vec::new();
            if with_jacobian {
                points.extend(
                    range
                        .clone()
                        .flat_map(|i| tables.levels.row(i).0.iter().copied()),
                );
                points.sort_unstable();
                points.dedup();
            }
            let width = points.len() * per_point;
            let slot = |j: u32| points.binary_search(&j).unwrap_or(0);
            if with_jacobian {
                extend_columns(&mut out.columns, &points, per_point);
            }
            // φ, image-gradient magnitude and ∂φ/∂θ, ∂g/∂θ (over the block's columns)
            // at every vertex.
            let mut vertices = Vec::with_capacity(range.len());
            let mut undefined: Vec<(f64, f64)> = Vec::new();
            for i in range {
                let sample = &obs.levels[i];
                let row = tables.levels.row(i);
                let l = self.evaluate(
                    &attributes,
                    sample.position,
                    row,
                    self.level_correction(i),
                    with_jacobian,
                );
                let Some(phi) = l.phase else { continue };
                let [ga, gb] = sample.image_gradient_rows;
                let image_gradient = DVec2::new(ga.dot(l.phase_gradient), gb.dot(l.phase_gradient));
                let g = image_gradient.length();
                if !(g > 1e-12 && g.is_finite()) {
                    // The phase does not change across the surface here: the vertex is
                    // as far from its vein as a residual can say.
                    let scale2 = s.level_scale_px * s.level_scale_px;
                    let r = UNDEFINED_RESIDUAL_SCALES * s.level_scale_px;
                    let (rho, drho) = s.loss.rho(r * r / scale2);
                    undefined.push((0.5 * scale2 * rho, drho.sqrt() * r));
                    continue;
                }
                let (mut dphi, mut dg) = (Vec::new(), Vec::new());
                if with_jacobian {
                    dphi = vec![0.0; width];
                    dg = vec![0.0; width];
                    let unit = image_gradient / g;
                    let columns =
                        self.columns(&attributes, &factors, row, tables.levels.log_row(i), &l);
                    for (e, &j) in row.0.iter().enumerate() {
                        let c = slot(j) * per_point;
                        for k in 0..per_point {
                            let column = &columns[e * per_point + k];
                            dphi[c + k] = column.phase;
                            let d = column.gradient;
                            dg[c + k] = unit.dot(DVec2::new(ga.dot(d), gb.dot(d)));
                        }
                    }
                }
                vertices.push((phi, g, dphi, dg));
            }
            let mut cost = 0.0;
            for (vertex_cost, r) in &undefined {
                cost += vertex_cost;
                out.residuals.push(*r);
                if with_jacobian {
                    out.jacobian.extend(std::iter::repeat_n(0.0, width));
                }
            }
            if vertices.len() < 2 {
                return out.finish(cost);
            }
            // The level: profiled (the mean weighted by u = 1/g², so it minimises the
            // squared pixel distances) or the crest nearest it.
            let weights: Vec<f64> = vertices.iter().map(|v| 1.0 / (v.1 * v.1)).collect();
            let total: f64 = weights.iter().sum();
            let mean = vertices
                .iter()
                .zip(&weights)
                .map(|(v, u)| v.0 * u)
                .sum::<f64>()
                / total;
            let (level, level_derivative) = match levels {
                Levels::Free => {
                    // dc = Σ [u dφ + du (φ − c)] / Σu, du = −2 dg / g³.
                    let mut dc = vec![0.0; if with_jacobian { width } else { 0 }];
                    for (v, u) in vertices.iter().zip(&weights) {
                        for (i, d) in dc.iter_mut().enumerate() {
                            let du = -2.0 * v.3[i] / (v.1 * v.1 * v.1);
                            *d += (u * v.2[i] + du * (v.0 - mean)) / total;
                        }
                    }
                    (mean, dc)
                }
                Levels::Crest => (
                    s.crest + (mean - s.crest).round(),
                    vec![0.0; if with_jacobian { width } else { 0 }],
                ),
            };
            let scale2 = s.level_scale_px * s.level_scale_px;
            for (phi, g, dphi, dg) in &vertices {
                let r = (phi - level) / g;
                let (rho, drho) = s.loss.rho(r * r / scale2);
                let root = drho.sqrt();
                cost += 0.5 * scale2 * rho;
                out.residuals.push(root * r);
                if with_jacobian {
                    // dr = (dφ − dc) / g − (φ − c) dg / g².
                    out.jacobian.extend((0..width).map(|i| {
                        root * ((dphi[i] - level_derivative[i]) / g
                            - (phi - level) * dg[i] / (g * g))
                    }));
                }
            }
            out.finish(cost)
        };
        if let Some(levels) = s.levels {
            stroke_pieces
                .par_iter_mut()
                .zip(obs.strokes.par_chunks(STROKE_PIECE))
                .for_each(|(out, chunk)| {
                    for sample in chunk {
                        stroke(out, sample, levels);
                    }
                });
        }
        if let (Some(photometric), Some(table)) = (&self.photometric, &tables.pixels) {
            let pixel = |out: &mut Blocks, i: usize, sample: &ColourSample| {
                let row = table.row(i);
                let a = self.values_at(&attributes, row, self.pixel_correction(i));
                let (blend, ids) = self.textures.blend(row, true);
                let (value, dvalue) = local_value(
                    &blend[..ids],
                    &self.params,
                    sample.position,
                    &a,
                    self.turbulence_on,
                    with_jacobian,
                );
                let row = (row, table.log_row(i));
                let start = with_jacobian.then_some(out.jacobian.len());
                if with_jacobian {
                    self.value_columns(&attributes, &factors, row, &dvalue, &mut out.jacobian);
                }
                self.pixel_rows(out, photometric, sample, row, value, start);
            };
            pixel_pieces
                .par_iter_mut()
                .zip(photometric.samples.par_chunks(PIECE))
                .enumerate()
                .for_each(|(c, (out, chunk))| {
                    let first = c * PIECE;
                    let points = (first..first + chunk.len())
                        .map(|i| table.row(i).0.len())
                        .sum();
                    let rows = if table.log_row(first).is_some() { 3 } else { 1 };
                    out.reserve(chunk.len(), room(chunk.len(), 3, 3, points, rows));
                    for (k, sample) in chunk.iter().enumerate() {
                        pixel(out, first + k, sample);
                    }
                });
        }
        if s.prior_weight > 0.0 || !self.rotation_prior.is_empty() {
            let rotation = ROTATION..ROTATION + 3;
            for i in 0..self.layout.len() {
                let (point, k) = (i / per_point, i % per_point);
                let weight = s.prior_weight
                    + if rotation.contains(&self.layout.local(k)) {
                        self.rotation_prior.get(point).copied().unwrap_or(0.0)
                    } else {
                        0.0
                    };
                if weight <= 0.0 {
                    continue;
                }
                let root = weight.sqrt();
                let r = root * (x[i] - self.start[i]);
                ties.residuals.push(r);
                if with_jacobian {
                    ties.columns.push(i);
                    ties.jacobian.push(root);
                }
                ties.finish(0.5 * r * r);
            }
        }
        // Every parameter of a point against the same of the other; positions only where
        // tied, for neighbours are not meant to meet.
        let pairs = [
            (s.smoothness_weight, &self.neighbours, false),
            (TIE_WEIGHT, &self.ties, true),
        ];
        for (weight, pairs, positions) in pairs
            .into_iter()
            .filter(|(w, p, _)| *w > 0.0 && !p.is_empty())
        {
            let root = weight.sqrt();
            for &(a, b) in pairs {
                for k in (0..per_point).filter(|&k| positions || self.layout.local(k) < POSITION) {
                    let (ia, ib) = (a * per_point + k, b * per_point + k);
                    let r = root * (x[ia] - x[ib]);
                    ties.residuals.push(r);
                    if with_jacobian {
                        ties.columns.extend([ia, ib]);
                        ties.jacobian.extend([root, -root]);
                    }
                    ties.finish(0.5 * r * r);
                }
            }
        }
        BlockList::new(pieces, &self.block_pool)
    }

    /// The residual block of one pixel of `photometric`, from the texture value `value` at
    /// its surface point (weight row `row`, and `ln f`'s derivatives when positions move),
    /// into `out`; with its Jacobian where the value's derivatives by the row's parameters
    /// ([`Self::value_columns`]) were appended to `out.jacobian` from `jacobian` on. A
    /// position moves the palette's weights too: `∂C/∂c_j = −w_j (C_j − C) ∇ln f_j`.
    fn pixel_rows(
        &self,
        out: &mut Blocks,
        photometric: &Photometric,
        sample: &ColourSample,
        (row, log): (Row, Option<LogRow>),
        value: f64,
        jacobian: Option<usize>,
    ) {
        let (points, w, _) = row;
        let (mut c1, mut c2) = ([0.0; 3], [0.0; 3]);
        for (&j, w) in points.iter().zip(w) {
            for c in 0..3 {
                c1[c] += w * photometric.colour1[j as usize][c];
                c2[c] += w * photometric.colour2[j as usize][c];
            }
        }
        let f = sample.shading;
        let r: [f64; 3] =
            std::array::from_fn(|c| f * (c1[c] + value * (c2[c] - c1[c])) - sample.observed[c]);
        let scale2 = photometric.scale * photometric.scale;
        let (rho, drho) = self
            .settings
            .loss
            .rho(r.iter().map(|v| v * v).sum::<f64>() / scale2);
        let root = (photometric.weight * drho).sqrt() / photometric.scale;
        out.residuals.extend(r.iter().map(|v| root * v));
        let cost = 0.5 * photometric.weight * rho;
        let Some(start) = jacobian else {
            return out.finish(cost);
        };
        let per_point = self.layout.per_point();
        extend_columns(&mut out.columns, points, per_point);
        if log.is_none() {
            // The palette's weights are fixed: row c is `root f (C2 − C1)_c ∂v/∂θ`.
            let a: [f64; 3] = std::array::from_fn(|c| root * f * (c2[c] - c1[c]));
            let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if norm > 0.0 {
                out.shares.extend(a.iter().map(|v| v / norm));
            } else {
                out.shares.extend([1.0, 0.0, 0.0]);
            }
            out.jacobian[start..].iter_mut().for_each(|d| *d *= norm);
            return out.finish(cost);
        }
        let columns = out.jacobian.split_off(start);
        let width = columns.len();
        out.jacobian.resize(start + 3 * width, 0.0);
        let jacobian = &mut out.jacobian[start..];
        for (i, column) in columns.iter().enumerate() {
            let (e, local) = (i / per_point, self.layout.local(i % per_point));
            // ∂(w_j)/∂c_j's share of the palette: −w_j ∇ln f_j times the colours'
            // departure from their interpolation.
            let palette_shift = match log {
                Some((gradients, _)) if local >= POSITION => -w[e] * gradients[e][local - POSITION],
                _ => 0.0,
            };
            let j = points[e] as usize;
            for c in 0..3 {
                let dc1 = palette_shift * (photometric.colour1[j][c] - c1[c]);
                let dc2 = palette_shift * (photometric.colour2[j][c] - c2[c]);
                let d = (1.0 - value) * dc1 + value * dc2 + (c2[c] - c1[c]) * column;
                jacobian[c * width + i] = root * f * d;
            }
        }
        out.finish(cost)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pieces of `lengths` blocks, block b of the whole list holding the one residual b.
    fn list<'p>(lengths: &[usize], pool: &'p BlockPool) -> BlockList<'p> {
        let mut next = 0.0;
        let pieces = lengths
            .iter()
            .map(|&n| {
                let mut piece = Blocks::default();
                for _ in 0..n {
                    piece.residuals.push(next);
                    piece.columns.push(next as usize);
                    piece.jacobian.push(1.0);
                    piece.finish(next);
                    next += 1.0;
                }
                piece
            })
            .collect();
        BlockList::new(pieces, pool)
    }

    #[test]
    fn a_range_of_blocks_crosses_pieces_and_skips_empty_ones() {
        let pool = BlockPool::default();
        let blocks = list(&[0, 3, 0, 0, 2, 4, 0], &pool);
        assert_eq!(blocks.len(), 9);
        assert_eq!(blocks.residual_count(), 9);
        assert_eq!(blocks.cost(), (0..9).sum::<usize>() as f64);
        for start in 0..=9 {
            for end in start..=9 {
                let seen: Vec<f64> = blocks.range(start..end).map(|b| b.residuals[0]).collect();
                let expected: Vec<f64> = (start..end).map(|b| b as f64).collect();
                assert_eq!(seen, expected, "blocks {start}..{end}");
            }
        }
        assert_eq!(list(&[], &pool).iter().count(), 0);
    }

    #[test]
    fn dropped_blocks_leave_their_vectors_to_the_next_evaluation() {
        let pool = BlockPool::default();
        let room = {
            let blocks = list(&[PIECE, 5], &pool);
            blocks.pieces[0].residuals.capacity()
        };
        let pieces = pool.take(3);
        assert_eq!(pieces.len(), 3);
        assert!(
            pieces
                .iter()
                .all(|p| p.costs.is_empty() && p.residuals.is_empty())
        );
        assert_eq!(pieces[0].residuals.capacity(), room);
    }

    #[test]
    fn a_rank_one_block_expands_to_its_rows() {
        let mut piece = Blocks::default();
        piece.residuals.extend([1.0, 2.0]);
        piece.columns.extend([4, 7]);
        piece.jacobian.extend([3.0, -2.0]);
        piece.shares.extend([0.6, 0.8]);
        piece.finish(0.0);
        let pool = BlockPool::default();
        let blocks = BlockList::new(vec![piece], &pool);
        let block = blocks.iter().next().unwrap();
        let mut row = Vec::new();
        block.jacobian_row(1, &mut row);
        assert_eq!(row, vec![0.8 * 3.0, 0.8 * -2.0]);
        let mut gradient = vec![0.0; 8];
        block.add_gradient(&mut gradient);
        // Jᵀr = (u · r) g with u · r = 0.6 + 1.6.
        assert!((gradient[4] - 2.2 * 3.0).abs() < 1e-12);
        assert!((gradient[7] + 2.2 * 2.0).abs() < 1e-12);
    }
}
