//! The geometric least-squares problem: the control points' rotations, scales, offsets and
//! turbulence fitted to the direction and level samples of the strokes.
//!
//! **Parameters**, per control point in this order, for each field being fitted: rotation
//! (3 angles, radians), scale as ln s (3, so it stays positive), offset (3, mesh units),
//! turbulence τ (1, clipped at 0), position (3, mesh units, world frame).
//!
//! **Positions** move the weights: with `u_i = ln f_i` (a function of `P − c_i`),
//! `b_i = A_i − A` per attribute and `e_i = ∇u_i − Σ_m w_m ∇u_m` (so `∇w_i = w_i e_i`),
//! `∂A/∂c_i = −w_i b_i ∇u_i` and `∂∇A/∂c_i = −w_i (e_i b_i − ∇A) ∇u_iᵀ − w_i b_i H_i`, H_i the
//! Hessian of u_i. While they are fitted, the weight tables are rebuilt from the set's
//! positions at every evaluation.
//!
//! **Direction residuals** (two per sample): the model's vein direction in the image is
//! `m = J (n × ∇φ)`, J the camera's ∂pixel/∂world; strokes are undirected, so the residual
//! is the difference of the doubled-angle unit vectors `(cos 2θ, sin 2θ)` of m and of the
//! stroke. **Level residuals** (one per stroke vertex): `(φ_k − c_s) / |∇φ_k|_image`, the
//! distance in pixels of vertex k from the stroke's level set, with `c_s` the stroke's
//! level profiled out ([`Levels::Free`]) or the crest nearest its mean ([`Levels::Crest`]).
//! The Jacobian is exact, the image gradient in the denominator and the profiled level
//! included (robust weights are held, as usual).
//!
//! Two priors, each with its weight: closeness of every parameter to its start (and of a
//! point's rotation angles, with a weight of the point's own where a stage asks it), and
//! smoothness, each parameter of a control point against the same of its neighbours.
//!
//! Every residual block r is robustly weighted: its cost is `½ σ² ρ(|r|²/σ²)` and its rows
//! enter the normal equations scaled by `√ρ′`.

mod far_field;
mod layout;
mod rows;

use glam::DVec2;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::project::{FitField, Levels, Loss, PhaseGradient, Project};
use crate::tcf::ControlSet;
use crate::texture::PatternParams;

use super::colours::ColourSample;
use super::lm::{Curvature, Linearisation, NormalEquations};
use super::local::LOCAL;
use super::observations::Observations;
use super::sparse::{BlockSparse, NormalPlan, RowGroup};
use super::weights::WeightTable;

pub use far_field::FarField;
use layout::point_attributes;
pub use layout::{Layout, Textures, field_and_component};
pub use rows::BlockPool;
use rows::{Block, BlockList};

/// Where the model has no vein direction or no phase gradient, the residual is this many
/// scales: as wrong as a stroke can be, so a degenerate set (veins lying in the surface)
/// never fits better than a real one. Its Jacobian is 0.
const UNDEFINED_RESIDUAL_SCALES: f64 = 10.0;

/// The geometric fields a [`Layout`] can hold, in parameter order.
pub const GEOMETRIC_FIELDS: [FitField; 5] = [
    FitField::Rotation,
    FitField::Scale,
    FitField::Offset,
    FitField::Turbulence,
    FitField::Position,
];

/// The parameter index of a position's x (y and z follow): past the local attributes, for
/// a position is no attribute of the TCF at a point but moves the weights.
pub const POSITION: usize = LOCAL;

/// Fitted scales stay within this factor of the control set's radius, either way.
pub const SCALE_RANGE: f64 = 1e9;

/// Which residuals a stage uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResidualSettings {
    /// Use direction samples.
    pub directions: bool,
    /// Use level samples, with this level model.
    pub levels: Option<Levels>,
    /// The crest level (φ ≡ crest mod 1) for [`Levels::Crest`].
    pub crest: f64,
    /// The robust loss.
    pub loss: Loss,
    /// Scale of direction residuals.
    pub direction_scale: f64,
    /// Scale of level residuals, pixels.
    pub level_scale_px: f64,
    /// Weight of the prior towards the start.
    pub prior_weight: f64,
    /// Weight of the prior pulling neighbouring control points' parameters together.
    pub smoothness_weight: f64,
    /// Whether `∇φ` includes the attributes' gradient (else they are held at the point).
    pub exact_phase_gradient: bool,
}

impl ResidualSettings {
    /// Directions, and levels by `levels` at the crest level `crest`, with the project's
    /// loss, scales, priors and phase gradient (`project.json` → `solver`).
    pub fn of_project(project: &Project, levels: Option<Levels>, crest: f64) -> Self {
        let s = &project.solver;
        Self {
            directions: true,
            levels,
            crest,
            loss: s.loss,
            direction_scale: s.direction_scale,
            level_scale_px: s.level_scale_px,
            prior_weight: s.prior_weight,
            smoothness_weight: s.smoothness_weight,
            exact_phase_gradient: s.phase_gradient == PhaseGradient::Exact,
        }
    }
}

/// Photograph pixels as residuals of the geometry, the palette colours held: per pixel the
/// model's linear colour `f ((1 − v) C1 + v C2)` (C the weighted palette colours, f the
/// shading, v the texture value) against the observed one, three residuals in linear
/// units over `scale`, with the stage's robust loss.
pub struct Photometric<'a> {
    /// The pixels.
    pub samples: &'a [ColourSample],
    /// The control points' weights at each pixel's surface point.
    pub weights: &'a WeightTable,
    /// colour1 of every control point, linear.
    pub colour1: Vec<[f64; 3]>,
    /// colour2 of every control point, linear.
    pub colour2: Vec<[f64; 3]>,
    /// Scale of a pixel's colour residual, linear units.
    pub scale: f64,
    /// Weight of the pixels against the strokes.
    pub weight: f64,
}

/// The problem of one stage.
pub struct GeometricProblem<'a> {
    /// The samples.
    pub observations: &'a Observations,
    /// The parameters.
    pub layout: Layout,
    /// The set the parameters are written into (its other fields stay).
    pub base: ControlSet,
    /// The texture ids of the set (blended where several weigh, SPEC §3.4). With several,
    /// positions are not fitted: the ids' summed weights would move with them.
    pub textures: Textures,
    /// Pattern settings.
    pub params: PatternParams,
    /// Whether turbulence octaves are evaluated.
    pub turbulence_on: bool,
    /// What residuals to use.
    pub settings: ResidualSettings,
    /// The start, for the prior.
    pub start: DVector<f64>,
    /// Per control point, the weight of a further prior towards the start on its rotation
    /// angles, per squared radian (empty: none; the directions stage's,
    /// [`crate::fit::stages::directions::ROTATION_PRIOR_WEIGHT`]).
    pub rotation_prior: Vec<f64>,
    /// Pairs of neighbouring control points, for the smoothness prior.
    pub neighbours: Vec<(usize, usize)>,
    /// Photograph pixels, when the stage fits the geometry to them too.
    pub photometric: Option<Photometric<'a>>,
    /// The K nearest control points kept in the weight tables rebuilt while positions are
    /// fitted (0: all), as in the observations' own.
    pub nearest: usize,
    /// Pairs of coincident control points: no observation can tell them apart, so every
    /// parameter of the one is tied to the same of the other (weight [`TIE_WEIGHT`]).
    pub ties: Vec<(usize, usize)>,
    /// What the K nearest control points leave out at each sample, held through the stage
    /// ([`GeometricProblem::with_far_field`]; `None`: the K nearest alone, renormalised).
    pub far_field: Option<FarField>,
    /// How the block-sparse `JᵀJ` is summed, planned at the first linearisation and kept
    /// while the residuals see the same parameters (empty to start with:
    /// `Default::default()`).
    pub normal_plan: std::sync::OnceLock<NormalPlan>,
    /// The vectors of the last residual blocks, kept for the next evaluation (empty to
    /// start with: `Default::default()`).
    pub block_pool: BlockPool,
}

/// Weight of the ties between coincident control points, per squared radian, squared
/// log-scale or squared mesh unit: stiff enough to hold them together, soft enough to
/// keep the normal equations well conditioned.
pub const TIE_WEIGHT: f64 = 1e4;

impl GeometricProblem<'_> {
    /// The same problem on `observations` (the strokes around control point `j`, see
    /// [`Observations::strokes_around`]) with the smoothness and ties of `j` alone: a change of
    /// `j`'s parameters moves this cost as it moves the whole one, at the cost of the
    /// strokes near `j`. Geometric residuals only (no pixels).
    pub fn around<'b>(&self, observations: &'b Observations, j: usize) -> GeometricProblem<'b> {
        let of_j = |pairs: &[(usize, usize)]| -> Vec<(usize, usize)> {
            pairs
                .iter()
                .copied()
                .filter(|&(a, b)| a == j || b == j)
                .collect()
        };
        GeometricProblem {
            observations,
            layout: self.layout.clone(),
            base: self.base.clone(),
            textures: self.textures.clone(),
            params: self.params,
            turbulence_on: self.turbulence_on,
            settings: self.settings,
            start: self.start.clone(),
            rotation_prior: self.rotation_prior.clone(),
            neighbours: of_j(&self.neighbours),
            photometric: None,
            nearest: self.nearest,
            ties: of_j(&self.ties),
            far_field: None,
            normal_plan: Default::default(),
            block_pool: Default::default(),
        }
    }

    /// The set at parameters `x`.
    pub fn set_at(&self, x: &DVector<f64>) -> ControlSet {
        let mut set = self.base.clone();
        self.layout.unpack(x, &mut set);
        set
    }

    /// The weighted residuals and the dense Jacobian at `x` (for tests and small problems).
    pub fn jacobian(&self, x: &DVector<f64>) -> (DVector<f64>, DMatrix<f64>) {
        let blocks = self.rows(x, true);
        let m = blocks.residual_count();
        let mut r = DVector::zeros(m);
        let mut j = DMatrix::zeros(m, self.layout.len());
        let mut row = 0;
        let mut values = Vec::new();
        for b in blocks.iter() {
            for (k, value) in b.residuals.iter().enumerate() {
                r[row] = *value;
                b.jacobian_row(k, &mut values);
                for (&column, v) in b.columns.iter().zip(&values) {
                    j[(row, column)] = *v;
                }
                row += 1;
            }
        }
        (r, j)
    }

    /// The residuals at `x` in plain units, per sample: the angle between the stroke and
    /// the model's vein direction (degrees, undirected; `None` where the model has none),
    /// and per level sample its distance from its stroke's level set (pixels; the level
    /// as the settings say).
    pub fn measures(&self, x: &DVector<f64>) -> (Vec<Option<f64>>, Vec<Option<f64>>) {
        (
            self.direction_angles(&self.model_directions(x)),
            self.level_distances(x),
        )
    }

    /// The angle between each direction sample's stroke and `model`, the model's vein
    /// direction there ([`Self::model_directions`]), degrees, undirected.
    pub fn direction_angles(&self, model: &[Option<DVec2>]) -> Vec<Option<f64>> {
        model
            .iter()
            .zip(&self.observations.directions)
            .map(|(m, sample)| {
                let cos = m.as_ref()?.dot(sample.tangent).abs().min(1.0);
                Some(cos.acos().to_degrees())
            })
            .collect()
    }

    /// Per level sample at `x`, its distance from its stroke's level set, pixels (the level
    /// as the settings say).
    pub fn level_distances(&self, x: &DVector<f64>) -> Vec<Option<f64>> {
        let set = self.set_at(x);
        let (attributes, _) = point_attributes(&set, &self.layout);
        let tables = self.tables(&set, false);
        let obs = self.observations;
        let mut levels = vec![None; obs.levels.len()];
        for stroke in &obs.strokes {
            let values: Vec<(usize, f64, f64)> = stroke
                .levels
                .clone()
                .filter_map(|i| {
                    let sample = &obs.levels[i];
                    let l = self.evaluate(
                        &attributes,
                        sample.position,
                        tables.levels.row(i),
                        self.level_correction(i),
                        false,
                    );
                    let g = DVec2::new(
                        sample.image_gradient_rows[0].dot(l.phase_gradient),
                        sample.image_gradient_rows[1].dot(l.phase_gradient),
                    )
                    .length();
                    (g > 1e-12 && g.is_finite()).then_some((i, l.phase?, g))
                })
                .collect();
            if values.len() < 2 {
                continue;
            }
            let total: f64 = values.iter().map(|v| 1.0 / (v.2 * v.2)).sum();
            let mean = values.iter().map(|v| v.1 / (v.2 * v.2)).sum::<f64>() / total;
            let level = match self.settings.levels {
                Some(Levels::Crest) => self.settings.crest + (mean - self.settings.crest).round(),
                _ => mean,
            };
            for (i, phi, g) in values {
                levels[i] = Some((phi - level).abs() / g);
            }
        }
        levels
    }

    /// The model's vein direction `n × ∇φ` at each direction sample at `x`, projected into
    /// the image and normalised (undirected; `None` where the model has no direction).
    pub fn model_directions(&self, x: &DVector<f64>) -> Vec<Option<DVec2>> {
        let set = self.set_at(x);
        let (attributes, _) = point_attributes(&set, &self.layout);
        let tables = self.tables(&set, false);
        let obs = self.observations;
        obs.directions
            .par_iter()
            .enumerate()
            .map(|(i, sample)| {
                let l = self.evaluate(
                    &attributes,
                    sample.position,
                    tables.directions.row(i),
                    self.direction_correction(i),
                    false,
                );
                l.phase?;
                let m = sample.image_vector(sample.normal.cross(l.phase_gradient));
                (m.length_squared().is_finite() && m.length_squared() > 1e-300)
                    .then(|| m.normalize())
            })
            .collect()
    }

    /// Residual count at `x`.
    pub fn residual_count(&self, x: &DVector<f64>) -> usize {
        self.rows(x, false).residual_count()
    }
}

impl NormalEquations for GeometricProblem<'_> {
    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error> {
        let cost = self.rows(x, false).cost();
        Ok(if cost.is_finite() {
            cost
        } else {
            f64::INFINITY
        })
    }

    fn linearise(&self, x: &DVector<f64>) -> Result<Linearisation, argmin::core::Error> {
        let clock = std::time::Instant::now();
        let blocks = self.rows(x, true);
        let evaluation_seconds = Some(clock.elapsed().as_secs_f64());
        let p = self.layout.len();
        let cost = blocks.cost();
        let residuals = blocks.residual_count();
        let gradient = ordered_sum(&blocks, p, |g, b| b.add_gradient(g));
        if p > DENSE_PARAMETERS {
            // JᵀJ block-sparse (a block per pair of control points some residual sees
            // together), for sparse Cholesky steps.
            let groups: Vec<RowGroup> = blocks
                .iter()
                .map(|b| (b.columns, b.normal_rows()))
                .collect();
            let size = self.layout.per_point();
            let plan = self
                .normal_plan
                .get_or_init(|| NormalPlan::new(&groups, p / size, size));
            let matrix = if plan.serves(&groups) {
                plan.normal_matrix(&groups)
            } else {
                BlockSparse::normal_matrix(&groups, p / size, size)
            };
            return Ok(Linearisation {
                cost,
                residuals,
                gradient: DVector::from_vec(gradient),
                hessian: Curvature::Sparse(matrix),
                evaluation_seconds,
            });
        }
        // JᵀJ block by block: each block's `J_Bᵀ J_B` is a small matrix product over the
        // columns it touches, added into place, in a fixed order (see `ordered_sum`).
        let hessian = ordered_sum(&blocks, p * p, |h, b| {
            let width = b.columns.len();
            for row in b.normal_rows().chunks_exact(width.max(1)) {
                for (a, &ca) in b.columns.iter().enumerate() {
                    let ja = row[a];
                    if ja == 0.0 {
                        continue;
                    }
                    let target = &mut h[ca * p..(ca + 1) * p];
                    for (&cb, jb) in b.columns.iter().zip(row) {
                        target[cb] += ja * jb;
                    }
                }
            }
        });
        Ok(Linearisation {
            cost,
            residuals,
            gradient: DVector::from_vec(gradient),
            hessian: Curvature::Dense(DMatrix::from_vec(p, p, hessian)),
            evaluation_seconds,
        })
    }
}

/// Parts the residual blocks are split into for a sum: a fixed number, not one per
/// thread, so that every sum adds the same numbers in the same order whatever the
/// number of threads, and a fit gives the same bits on one core or many.
const SUM_PARTS: usize = 4;

/// `Σ_b add_block(·, b)` over `blocks` into a vector of `len`: each of [`SUM_PARTS`]
/// runs of blocks summed on its own (in parallel), then the runs added in order.
fn ordered_sum(
    blocks: &BlockList,
    len: usize,
    add_block: impl Fn(&mut [f64], Block) + Sync,
) -> Vec<f64> {
    let n = blocks.len();
    let run = n.div_ceil(SUM_PARTS).max(1);
    let parts: Vec<Vec<f64>> = (0..n.div_ceil(run))
        .into_par_iter()
        .map(|k| {
            let mut sum = vec![0.0; len];
            let part = k * run..((k + 1) * run).min(n);
            blocks.range(part).for_each(|b| add_block(&mut sum, b));
            sum
        })
        .collect();
    let mut total = vec![0.0; len];
    for part in parts {
        total.iter_mut().zip(part).for_each(|(t, v)| *t += v);
    }
    total
}

/// Above this many parameters the normal matrix is formed block-sparse
/// ([`BlockSparse`]) and steps come from its sparse Cholesky factorisation. On
/// `scripts/fit_scaling.py`'s spheres (three rotation angles a point) the sparse path took
/// the fit of 30 points from 3.9 s to 3.4 s, of 100 from 9.0 s to 6.1 s and of 300 from
/// 44 s to 19.5 s, to the same errors; the bundled drum's 16 stay dense.
pub const DENSE_PARAMETERS: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_pack_and_unpack_in_file_units() {
        let mut set = ControlSet::from_json(
            r#"{"control_points": [{"position": [0, 0, 0], "rotation": [10, 20, 30], "scale": [2, 3, 4], "offset": [1, 2, 3], "turbulence": 0.5},
                                   {"position": [1, 0, 0]}]}"#,
            std::path::Path::new("c.json"),
        )
        .unwrap();
        let layout = Layout::new(&[FitField::Scale, FitField::Rotation, FitField::Colour1], 2);
        assert_eq!((layout.per_point(), layout.len()), (6, 12));
        let x = layout.pack(&set);
        assert!((x[0] - 10f64.to_radians()).abs() < 1e-15);
        assert!((x[3] - 2f64.ln()).abs() < 1e-15);
        let before = set.clone();
        layout.unpack(&x, &mut set);
        for (a, b) in set.control_points.iter().zip(&before.control_points) {
            for i in 0..3 {
                assert!((a.rotation[i] - b.rotation[i]).abs() < 1e-12);
                assert!((a.scale[i] - b.scale[i]).abs() < 1e-12);
            }
            assert_eq!(a.offset, b.offset);
        }
    }
}
