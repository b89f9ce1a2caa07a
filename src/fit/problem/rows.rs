//! The residual blocks of a problem at a parameter vector, and their Jacobian rows: the
//! local attributes interpolated at every sample, the texture's phase, gradient and value
//! there with their derivatives (dual numbers, [`crate::fit::local`]), chained through the
//! weights to every parameter of the control points the sample's weight row holds.

use std::borrow::Cow;

use glam::{DMat3, DVec2, DVec3};
use nalgebra::DVector;
use rayon::prelude::*;

use crate::project::Levels;
use crate::tcf::ControlSet;

use super::far_field::Correction;
use super::layout::point_attributes;
use super::{GeometricProblem, POSITION, Photometric, TIE_WEIGHT, UNDEFINED_RESIDUAL_SCALES};
use crate::fit::colours::ColourSample;
use crate::fit::local::{LOCAL, LocalDerivatives, local_derivatives, local_value};
use crate::fit::weights::{LogRow, Row, WeightTable, Weighting};
/// Residual blocks of one sample or stroke: residuals, the parameter columns their
/// Jacobian touches, its rows over those columns (row-major) and the block's robust cost.
#[derive(Default)]
pub(super) struct Rows {
    pub(super) residuals: Vec<f64>,
    pub(super) columns: Vec<usize>,
    /// One row per residual; or, where the block's Jacobian is rank one
    /// (`shares` not empty), its one row `g`.
    pub(super) jacobian: Vec<f64>,
    /// Of a rank-one Jacobian `J = u gᵀ`, the unit vector u, one share per residual: then
    /// `JᵀJ = g gᵀ` and `Jᵀr = (u · r) g`, a third of the work for a pixel's three
    /// colours.
    pub(super) shares: Vec<f64>,
    pub(super) cost: f64,
}

impl Rows {
    /// Rows whose `JᵀJ` is the block's: the Jacobian's own, or a rank-one block's `g`.
    pub(super) fn normal_rows(&self) -> &[f64] {
        &self.jacobian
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
            let along = self.shares.iter().zip(&self.residuals).map(|(u, r)| u * r);
            add(along.sum(), &self.jacobian);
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

/// The parameter columns of the control points `points` (sorted, each point's block).
fn columns_of(points: &[u32], per_point: usize) -> Vec<usize> {
    points
        .iter()
        .flat_map(|&j| (0..per_point).map(move |k| j as usize * per_point + k))
        .collect()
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
    /// attributes) by every parameter of every point of the row, point by point: `w_j ∂v/∂A`
    /// chained to the parameter, and for a position `−w_j (∂v/∂A · (A_j − A)) ∇ln f_j`.
    fn value_columns(
        &self,
        attributes: &[[f64; LOCAL]],
        factors: &[f64],
        row: Row,
        log: Option<LogRow>,
        dvalue: &[f64; LOCAL],
    ) -> Vec<f64> {
        let (points, w, _) = row;
        let per_point = self.layout.per_point();
        let mean = log.map(|_| self.values_at(attributes, row, None));
        let mut out = vec![0.0; points.len() * per_point];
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
        out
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
    pub(super) fn rows(&self, x: &DVector<f64>, with_jacobian: bool) -> Vec<Rows> {
        let set = self.set_at(x);
        let (attributes, factors) = point_attributes(&set, &self.layout);
        let tables = self.tables(&set, with_jacobian);
        let obs = self.observations;
        let s = &self.settings;
        let per_point = self.layout.per_point();
        let mut blocks: Vec<Rows> = Vec::new();
        if s.directions {
            blocks.par_extend(obs.directions.par_iter().enumerate().map(|(i, sample)| {
                let row = tables.directions.row(i);
                let l = self.evaluate(
                    &attributes,
                    sample.position,
                    row,
                    self.direction_correction(i),
                    with_jacobian,
                );
                let mut rows = Rows::default();
                if l.phase.is_none() {
                    return rows;
                }
                let points = row.0;
                let width = points.len() * per_point;
                if with_jacobian {
                    rows.columns = columns_of(points, per_point);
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
                    rows.cost = 0.5 * scale2 * rho;
                    rows.residuals = vec![drho.sqrt() * r, 0.0];
                    if with_jacobian {
                        rows.jacobian = vec![0.0; 2 * width];
                    }
                    return rows;
                }
                let u = DVec2::new(m.x * m.x - m.y * m.y, 2.0 * m.x * m.y) / q;
                let t = sample.tangent;
                let target = DVec2::new(t.x * t.x - t.y * t.y, 2.0 * t.x * t.y);
                let r = u - target;
                let (rho, drho) = s.loss.rho(r.length_squared() / scale2);
                let root = drho.sqrt();
                rows.cost = 0.5 * scale2 * rho;
                rows.residuals = vec![root * r.x, root * r.y];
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
                    let mut jac = vec![0.0; 2 * width];
                    for (c, column) in columns.iter().enumerate() {
                        jac[c] = e0.dot(column.gradient);
                        jac[width + c] = e1.dot(column.gradient);
                    }
                    rows.jacobian = jac;
                }
                rows
            }));
        }
        if let Some(levels) = s.levels {
            blocks.par_extend(obs.strokes.par_iter().map(|stroke| {
                let mut rows = Rows::default();
                let range = stroke.levels.clone();
                if range.len() < 2 {
                    return rows;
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
                    rows.columns = columns_of(&points, per_point);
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
                    let image_gradient =
                        DVec2::new(ga.dot(l.phase_gradient), gb.dot(l.phase_gradient));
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
                for (cost, r) in &undefined {
                    rows.cost += cost;
                    rows.residuals.push(*r);
                    if with_jacobian {
                        rows.jacobian.extend(std::iter::repeat_n(0.0, width));
                    }
                }
                if vertices.len() < 2 {
                    return rows;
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
                    rows.cost += 0.5 * scale2 * rho;
                    rows.residuals.push(root * r);
                    if with_jacobian {
                        // dr = (dφ − dc) / g − (φ − c) dg / g².
                        rows.jacobian.extend((0..width).map(|i| {
                            root * ((dphi[i] - level_derivative[i]) / g
                                - (phi - level) * dg[i] / (g * g))
                        }));
                    }
                }
                rows
            }));
        }
        if let (Some(photometric), Some(table)) = (&self.photometric, &tables.pixels) {
            blocks.par_extend(
                photometric
                    .samples
                    .par_iter()
                    .enumerate()
                    .map(|(i, sample)| {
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
                        let log = table.log_row(i);
                        let columns = with_jacobian
                            .then(|| self.value_columns(&attributes, &factors, row, log, &dvalue));
                        self.pixel_rows(photometric, sample, (row, log), value, columns)
                    }),
            );
        }
        if s.prior_weight > 0.0 {
            let root = s.prior_weight.sqrt();
            for i in 0..self.layout.len() {
                let r = root * (x[i] - self.start[i]);
                blocks.push(Rows {
                    residuals: vec![r],
                    columns: if with_jacobian { vec![i] } else { Vec::new() },
                    jacobian: if with_jacobian {
                        vec![root]
                    } else {
                        Vec::new()
                    },
                    cost: 0.5 * r * r,
                    ..Rows::default()
                });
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
                    blocks.push(Rows {
                        residuals: vec![r],
                        columns: if with_jacobian {
                            vec![ia, ib]
                        } else {
                            Vec::new()
                        },
                        jacobian: if with_jacobian {
                            vec![root, -root]
                        } else {
                            Vec::new()
                        },
                        cost: 0.5 * r * r,
                        ..Rows::default()
                    });
                }
            }
        }
        blocks
    }

    /// The residual block of one pixel of `photometric`, from the texture value `value` at
    /// its surface point (weight row `row`, and `ln f`'s derivatives when positions move),
    /// with its Jacobian if given the value's derivatives by the row's parameters,
    /// `columns` ([`Self::value_columns`]). A position moves the palette's weights too:
    /// `∂C/∂c_j = −w_j (C_j − C) ∇ln f_j`.
    fn pixel_rows(
        &self,
        photometric: &Photometric,
        sample: &ColourSample,
        (row, log): (Row, Option<LogRow>),
        value: f64,
        columns: Option<Vec<f64>>,
    ) -> Rows {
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
        let mut rows = Rows {
            residuals: r.iter().map(|v| root * v).collect(),
            cost: 0.5 * photometric.weight * rho,
            ..Rows::default()
        };
        let Some(columns) = columns else {
            return rows;
        };
        let per_point = self.layout.per_point();
        rows.columns = columns_of(points, per_point);
        if log.is_none() {
            // The palette's weights are fixed: row c is `root f (C2 − C1)_c ∂v/∂θ`.
            let a: [f64; 3] = std::array::from_fn(|c| root * f * (c2[c] - c1[c]));
            let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            rows.shares = if norm > 0.0 {
                a.iter().map(|v| v / norm).collect()
            } else {
                vec![1.0, 0.0, 0.0]
            };
            let mut g = columns;
            g.iter_mut().for_each(|d| *d *= norm);
            rows.jacobian = g;
            return rows;
        }
        let width = columns.len();
        let mut jacobian = vec![0.0; 3 * width];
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
        rows.jacobian = jacobian;
        rows
    }
}
