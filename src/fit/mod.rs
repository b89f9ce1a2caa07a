//! The estimator (`tcf fit`): control-point attributes fitted to annotated photographs by
//! nonlinear least squares on the TCF's own output.
//!
//! The stages, each reported in the summary:
//! 1. **start**: the global start of [`init`] (vein normals from the stroke tangents,
//!    periods and crests from the strokes' spacing) for sine, marble and stripes;
//! 2. **directions**: rotations (and anisotropic scales, turbulence) from the direction
//!    samples and the free-level residuals, which do not depend on the scale along the
//!    vein normal;
//! 3. **crests**: every geometric field from directions and crest-level residuals
//!    (`solver.levels = "crest"`), which see the vein spacing and placement;
//! 4. **colours**: the palette in closed form from the photographs ([`colours`]).
//!
//! Positions stay where the user placed them unless `fit` lists `position`: then they join
//! the crests stage at the finest turbulence level, the pixel stage after it, and the
//! weights are rebuilt from them for the colours. Parameters the observations cannot see are
//! found from the last Jacobian, held at their start (the solver never moves them) and
//! reported with `null` uncertainty.

pub mod colours;
pub mod dataset;
pub mod init;
pub mod lm;
pub mod local;
pub mod observations;
pub mod problem;
pub mod sparse;
pub mod weights;

use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::colour::{rgb_linear_to_srgb, rgb_srgb_to_linear};
use crate::error::{Error, InputError, Result};
use crate::project::{FitField, Levels, PhaseGradient, Project};
use crate::simulate::crest_level;
use crate::tcf::control_set::Uncertainty;
use crate::tcf::{ControlPoint, ControlSet, Tcf};
use crate::texture::TextureKind;

use dataset::Dataset;
use lm::{LevenbergMarquardt, Termination, minimise};
use observations::{Dropped, Observations, SamplingSettings};
use problem::{GeometricProblem, Layout, ResidualSettings};
use sparse::BlockSparse;

/// The summary.json format version.
pub const SUMMARY_VERSION: u32 = 1;

/// One stage of the fit.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct StageSummary {
    /// What it fitted.
    pub name: String,
    /// Parameters.
    pub parameters: usize,
    /// Residuals.
    pub residuals: usize,
    /// Iterations.
    pub iterations: u64,
    /// Cost at the start and the end.
    pub start_cost: f64,
    /// Cost at the end.
    pub end_cost: f64,
    /// Why it stopped (`null` for closed-form stages).
    pub termination: Option<Termination>,
    /// Cost after every iteration, the start first.
    pub cost_history: Vec<f64>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// A parameter the observations do not determine.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Unobservable {
    /// Control-point index.
    pub control_point: usize,
    /// The field.
    pub field: FitField,
    /// The component (0–2; 0 for turbulence).
    pub component: usize,
}

/// Observation counts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObservationSummary {
    /// Strokes read.
    pub strokes: usize,
    /// Direction samples used.
    pub direction_samples: usize,
    /// Level samples used.
    pub level_samples: usize,
    /// Colour samples used by the colours' fit, or by the pixel stage when the colours are
    /// not fitted (0: neither ran).
    pub colour_samples: usize,
    /// Spacing of the direction samples along the strokes, pixels
    /// (`solver.sample_spacing_px`, or wider where `solver.max_direction_samples` binds).
    pub sample_spacing_px: f64,
    /// Pixel stride of the colour samples (`solver.colour_stride_px`, or wider where
    /// `solver.max_colour_samples` binds).
    pub colour_stride_px: u32,
    /// What was dropped and why.
    pub dropped: Dropped,
    /// Control points whose weights are kept at each sample (`null`: all).
    pub nearest: Option<u32>,
    /// The weight the truncation leaves out (all 0 when every point is kept).
    pub neglected_weight: NeglectedWeight,
}

/// The weight left out by keeping only the nearest control points, over the direction
/// and level samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeglectedWeight {
    /// The largest bound.
    pub bound_max: f64,
    /// The mean bound.
    pub bound_mean: f64,
    /// The largest weight left out, computed exactly at up to a thousand samples per kind.
    pub measured_max: f64,
    /// Its mean.
    pub measured_mean: f64,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitSummary {
    /// Format version.
    pub version: u32,
    /// Whether every stage converged.
    pub converged: bool,
    /// Why the last iterative stage stopped.
    pub termination: Option<Termination>,
    /// The stages, in order.
    pub stages: Vec<StageSummary>,
    /// Observations.
    pub observations: ObservationSummary,
    /// Parameters not determined by the observations.
    pub unobservable: Vec<Unobservable>,
    /// How uncertainties were found: `"covariance"` (the pseudo-inverse of the normal
    /// matrix, or above 1 500 geometric parameters the inverse of its sparse factor on the
    /// observable parameters) or, should that sparse factorisation fail, `"diagonal"`
    /// (σ/√(JᵀJ)_ii, which ignores correlations and so understates them).
    pub uncertainty: &'static str,
    /// RMS of the colour residuals, linear units (`null` without a colour stage).
    pub colour_rms: Option<f64>,
    /// Where the dataset has a `truth.json`: the fit's errors against the Cramér–Rao bound.
    pub against_truth: Option<AgainstTruth>,
    /// Residuals at the fitted set, per photograph.
    pub photos: Vec<PhotoResiduals>,
    /// Total wall time, seconds.
    pub seconds: f64,
}

/// The geometric parameters' errors against the truth, in units of their Cramér–Rao
/// bound: the standard deviation `σ (JᵀJ)⁺` at the truth (J the robustly weighted
/// Jacobian there, σ² the residual variance there). For an efficient estimator the
/// z-scores `(fitted − true) / bound` are standard normal: RMS 1, median |z| 0.67.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgainstTruth {
    /// Observable parameters compared.
    pub parameters: usize,
    /// RMS of the z-scores.
    pub rms_z: Option<f64>,
    /// Median |z|.
    pub median_abs_z: Option<f64>,
    /// Per parameter: control point, field, component, error (file units: degrees, scale
    /// ratio − 1, mesh units) and z-score.
    pub errors: Vec<ParameterError>,
}

/// One parameter's error against the truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParameterError {
    /// Control-point index.
    pub control_point: usize,
    /// Field.
    pub field: FitField,
    /// Component.
    pub component: usize,
    /// Fitted minus true, in file units (degrees for rotation, relative for scale).
    pub error: f64,
    /// Error over its Cramér–Rao bound.
    pub z: f64,
}

/// Median and 95th percentile of a set of values (`null` when empty).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Spread {
    /// Values.
    pub count: usize,
    /// Median.
    pub median: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
}

impl Spread {
    /// The spread of the finite values.
    pub fn of(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            v.get(((v.len() as f64 - 1.0) * q).round() as usize)
                .copied()
        };
        Self {
            count: v.len(),
            median: at(0.5),
            p95: at(0.95),
        }
    }
}

/// The residuals of one photograph at the fitted set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhotoResiduals {
    /// The image NAME.
    pub name: String,
    /// Strokes read.
    pub strokes: usize,
    /// Angles between strokes and fitted vein directions, degrees.
    pub direction_deg: Spread,
    /// Distances of stroke vertices from their vein, pixels.
    pub level_px: Spread,
    /// Strokes (indices in the photograph's labelme file) the fitted texture does not
    /// explain: their median direction error is beyond where the robust loss gives them
    /// a fifth of a good stroke's weight.
    pub unexplained_strokes: Vec<usize>,
}

/// A fitted set and its summary.
pub struct FitOutcome {
    /// The fitted control set, with uncertainties and a `fit` summary.
    pub controls: ControlSet,
    /// The summary.
    pub summary: FitSummary,
}

/// Control points placed by farthest-point sampling over the annotated surface, with
/// SPEC's defaults and a radius of the mean nearest-neighbour spacing.
pub fn place_control_points(observations_positions: &[glam::DVec3], count: usize) -> ControlSet {
    let mut chosen: Vec<glam::DVec3> = Vec::new();
    if let Some(first) = observations_positions.first() {
        let centroid = observations_positions
            .iter()
            .fold(glam::DVec3::ZERO, |a, p| a + *p)
            / observations_positions.len() as f64;
        let start = observations_positions
            .iter()
            .min_by(|a, b| a.distance(centroid).total_cmp(&b.distance(centroid)))
            .copied()
            .unwrap_or(*first);
        chosen.push(start);
        let mut nearest: Vec<f64> = observations_positions
            .iter()
            .map(|p| p.distance(start))
            .collect();
        while chosen.len() < count {
            let (i, d) = nearest.iter().enumerate().fold((0, -1.0), |best, (i, d)| {
                if *d > best.1 { (i, *d) } else { best }
            });
            if d <= 0.0 {
                break;
            }
            let p = observations_positions[i];
            chosen.push(p);
            for (n, q) in nearest.iter_mut().zip(observations_positions) {
                *n = n.min(q.distance(p));
            }
        }
    }
    let spacing = if chosen.len() > 1 {
        chosen
            .iter()
            .map(|p| {
                chosen
                    .iter()
                    .filter(|q| *q != p)
                    .map(|q| q.distance(*p))
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / chosen.len() as f64
    } else {
        1.0
    };
    ControlSet {
        version: crate::tcf::control_set::CONTROL_SET_VERSION,
        order: 2.0,
        radius: if spacing.is_finite() && spacing > 0.0 {
            spacing
        } else {
            1.0
        },
        control_points: chosen
            .into_iter()
            .map(|p| ControlPoint {
                position: p.to_array(),
                texture: TextureKind::default(),
                colour1: [0.0; 3],
                colour2: [1.0; 3],
                turbulence: 0.0,
                scale: [1.0; 3],
                rotation: [0.0; 3],
                offset: [0.0; 3],
                uncertainty: None,
            })
            .collect(),
        fit: None,
    }
}

fn geometric_settings(project: &Project, levels: Option<Levels>, crest: f64) -> ResidualSettings {
    let s = &project.solver;
    ResidualSettings {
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

/// Observability and standard deviations of the parameters at the end of a stage, from
/// the normal matrix `h = JᵀJ` of `m` residuals with cost `cost`: from the column-scaled
/// `JᵀJ`, eigenvalues below 1e-9 of the largest are the unseen
/// directions; a parameter mostly in them (or in no residual) is unobservable. The
/// covariance is `σ² (JᵀJ)⁺` on the seen subspace, σ² the residual variance.
fn observability(h: &DMatrix<f64>, m: usize, cost: f64) -> (Vec<bool>, Vec<Option<f64>>) {
    let p = h.ncols();
    let max_diagonal = (0..p).map(|i| h[(i, i)]).fold(0.0, f64::max);
    if p == 0 || max_diagonal <= 0.0 {
        return (vec![false; p], vec![None; p]);
    }
    let scale: Vec<f64> = (0..p)
        .map(|i| {
            let d = h[(i, i)];
            if d > 1e-14 * max_diagonal {
                1.0 / d.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let scaled = DMatrix::from_fn(p, p, |i, j| h[(i, j)] * scale[i] * scale[j]);
    let eigen = scaled.symmetric_eigen();
    let largest = eigen.eigenvalues.iter().copied().fold(0.0, f64::max);
    let seen: Vec<bool> = eigen
        .eigenvalues
        .iter()
        .map(|&l| l > 1e-9 * largest)
        .collect();
    let rank = seen.iter().filter(|s| **s).count();
    let sigma2 = 2.0 * cost / (m as f64 - rank as f64).max(1.0);
    let mut observable = vec![true; p];
    let mut deviation = vec![None; p];
    for i in 0..p {
        if scale[i] == 0.0 {
            observable[i] = false;
            continue;
        }
        let unseen: f64 = (0..p)
            .filter(|&k| !seen[k])
            .map(|k| eigen.eigenvectors[(i, k)].powi(2))
            .sum();
        if unseen > 0.5 {
            observable[i] = false;
            continue;
        }
        let variance: f64 = (0..p)
            .filter(|&k| seen[k])
            .map(|k| eigen.eigenvectors[(i, k)].powi(2) / eigen.eigenvalues[k])
            .sum::<f64>()
            * scale[i]
            * scale[i]
            * sigma2;
        deviation[i] = Some(variance.max(0.0).sqrt());
    }
    (observable, deviation)
}

/// Variance inflation `(JᵀJ)_ii (JᵀJ)⁻¹_ii` above which a parameter lies in a direction the
/// observations do not see (the sparse counterpart of the dense test's eigenvalues below
/// 1e-9 of the largest): a roll held only by the smoothness prior to its neighbours', say.
const UNSEEN_INFLATION: f64 = 1e9;

/// The covariance is taken of `JᵀJ + SINGULAR_SHIFT · diag(JᵀJ)`: a shift far below any
/// parameter's own information, which makes a singular matrix regular (its unseen
/// directions then inflate their variances by about 1/SINGULAR_SHIFT ≫
/// [`UNSEEN_INFLATION`]) and leaves the rest as it was.
const SINGULAR_SHIFT: f64 = 1e-13;

/// For problems whose normal matrix is block-sparse: a parameter is unobservable when its
/// diagonal of `JᵀJ` is below [`lm::HOLD_BELOW`] of the largest, and the covariance of the
/// rest is `σ² (JᵀJ)⁻¹` on them, its diagonal from the sparse factor (`"covariance"`); a
/// parameter whose variance that inflates past [`UNSEEN_INFLATION`] is unobservable too.
/// Should the factorisation fail even with [`SINGULAR_SHIFT`], the standard deviation is
/// `σ / √(JᵀJ)_ii`, which ignores correlations and so understates them (`"diagonal"`).
fn sparse_observability(
    h: &BlockSparse,
    m: usize,
    cost: f64,
) -> (Vec<bool>, Vec<Option<f64>>, &'static str) {
    let p = h.len();
    let diagonal = h.diagonal();
    let largest = diagonal.iter().copied().fold(0.0, f64::max);
    let sigma2 = 2.0 * cost / (m as f64 - p as f64).max(1.0);
    let mut observable: Vec<bool> = diagonal
        .iter()
        .map(|&d| d > lm::HOLD_BELOW * largest)
        .collect();
    let held: Vec<bool> = observable.iter().map(|o| !o).collect();
    let shift: Vec<f64> = diagonal.iter().map(|d| SINGULAR_SHIFT * d).collect();
    let (variances, method) = match h.inverse_diagonal(&shift, &held) {
        Some(inverse) => {
            for (i, o) in observable.iter_mut().enumerate() {
                *o = *o && inverse[i] * diagonal[i] <= UNSEEN_INFLATION;
            }
            (inverse, "covariance")
        }
        None => (diagonal.iter().map(|d| 1.0 / d).collect(), "diagonal"),
    };
    let deviation = (0..p)
        .map(|i| observable[i].then(|| (sigma2 * variances[i]).sqrt()))
        .collect();
    (observable, deviation, method)
}

/// [`observability`] of a problem at `x`, from its normal equations there, and how the
/// uncertainties were found (`"covariance"` or `"diagonal"`, see [`sparse_observability`]).
fn observability_at(
    problem: &GeometricProblem,
    x: &DVector<f64>,
) -> (Vec<bool>, Vec<Option<f64>>, &'static str) {
    match lm::NormalEquations::linearise(problem, x) {
        Ok(lin) => match &lin.hessian {
            lm::Curvature::Dense(h) => {
                let (observable, deviation) = observability(h, lin.residuals, lin.cost);
                (observable, deviation, "covariance")
            }
            lm::Curvature::Sparse(h) => sparse_observability(h, lin.residuals, lin.cost),
        },
        Err(_) => (vec![false; x.len()], vec![None; x.len()], "covariance"),
    }
}

/// The stages run so far, and how the iterative ones stopped.
struct StageLog {
    stages: Vec<StageSummary>,
    /// Whether every iterative stage converged.
    converged: bool,
    /// Why the last iterative stage stopped.
    termination: Option<Termination>,
}

impl Default for StageLog {
    fn default() -> Self {
        Self {
            stages: Vec::new(),
            converged: true,
            termination: None,
        }
    }
}

impl StageLog {
    fn push(&mut self, stage: StageSummary) {
        if let Some(t) = stage.termination {
            self.converged &= t.converged();
            self.termination = Some(t);
        }
        self.stages.push(stage);
    }
}

/// Runs one geometric LM stage, returning the solution and its summary.
fn run_stage(
    name: &str,
    problem: &GeometricProblem,
    start: DVector<f64>,
    settings: &crate::project::Solver,
    control: &FitControl,
) -> Result<(DVector<f64>, StageSummary)> {
    let clock = Instant::now();
    let residuals = problem.residual_count(&start);
    if problem.layout.is_empty() || residuals == 0 {
        return Ok((
            start,
            StageSummary {
                name: name.into(),
                parameters: problem.layout.len(),
                residuals,
                iterations: 0,
                start_cost: 0.0,
                end_cost: 0.0,
                termination: None,
                cost_history: Vec::new(),
                seconds: clock.elapsed().as_secs_f64(),
            },
        ));
    }
    let observer: Option<lm::IterationObserver> = control.observer.clone().map(|o| {
        let name = name.to_string();
        std::sync::Arc::new(move |iteration: u64, cost: f64| o(&name, iteration, cost))
            as lm::IterationObserver
    });
    let mut solver = LevenbergMarquardt::controlled(control.interrupt.clone(), observer);
    solver.cost_tolerance = settings.tolerance;
    solver.gradient_tolerance = settings.tolerance;
    solver.step_tolerance = settings.tolerance;
    let m = minimise(problem, start, solver, settings.max_iterations)
        .map_err(|e| Error::Failed(format!("the {name} stage failed: {e}")))?;
    let summary = StageSummary {
        name: name.into(),
        parameters: problem.layout.len(),
        residuals,
        iterations: m.iterations,
        start_cost: m.history.first().copied().unwrap_or(m.cost),
        end_cost: m.cost,
        termination: Some(m.termination),
        cost_history: m.history.clone(),
        seconds: clock.elapsed().as_secs_f64(),
    };
    Ok((m.x, summary))
}

impl<T: lm::NormalEquations + ?Sized> lm::NormalEquations for &T {
    fn cost(&self, x: &DVector<f64>) -> std::result::Result<f64, argmin::core::Error> {
        (**self).cost(x)
    }
    fn linearise(
        &self,
        x: &DVector<f64>,
    ) -> std::result::Result<lm::Linearisation, argmin::core::Error> {
        (**self).linearise(x)
    }
}

/// Half-turns each control point may be off by after the global start: `rz + kπ` with
/// `ry → (−1)^k ry` keeps the vein normal's axis and flips its sign for odd k.
const TURNS: [i32; 9] = [0, 1, -1, 2, -2, 3, -3, 4, -4];

/// Axes of the second start's lattice: 32 over the hemisphere, every axis within 23° of
/// one (64, within 16°, took the drum's start from 0.2 s to 0.33 s for the same minima).
const LATTICE_AXES: usize = 32;

/// Share of the directions' cost the fit from the second start must save to be kept.
const SECOND_START_GAIN: f64 = 0.05;

/// Weight a stroke needs on a control point (at one of its samples) for the point's
/// searches to count its residuals.
const AROUND_WEIGHT: f64 = 0.01;

/// Direction samples a control point's strokes need for its searches.
const MIN_SEARCH_SAMPLES: usize = 3;

/// The global start knows each vein normal only roughly, and up to its sign and whole
/// turns, and angles are interpolated as numbers (the paper's Fig. 7), so a neighbour off
/// by half a turn twists the veins between them. For each control point in turn (two
/// sweeps), on the cost of the direction and level residuals of the strokes around it
/// (the same change of cost as the whole problem's, at the price of those strokes): first
/// the best of the start's `candidates` (each at the winding nearest the point's), then
/// the best of its [`TURNS`]. `around` holds each point's strokes
/// ([`Observations::strokes_around`] at [`AROUND_WEIGHT`]). A point whose strokes have
/// samples is marked in `seen`.
fn resolve_turns(
    problem: &GeometricProblem,
    around: &[Vec<usize>],
    seen: &mut [bool],
    candidates: &[Vec<glam::DVec3>],
) -> DVector<f64> {
    let mut x = problem.start.clone();
    let per_point = problem.layout.per_point();
    for _sweep in 0..2 {
        for (j, strokes) in around.iter().enumerate() {
            let observations = problem.observations.subset(strokes);
            if observations.directions.len() < MIN_SEARCH_SAMPLES {
                continue;
            }
            seen[j] = true;
            let local = problem.around(&observations, j);
            let cost =
                |x: &DVector<f64>| lm::NormalEquations::cost(&local, x).unwrap_or(f64::INFINITY);
            let (ry, rz) = (j * per_point + 1, j * per_point + 2);
            let mut best = cost(&x);
            // Only a clear improvement moves a point (the current choice first).
            let mut try_angles = |x: &mut DVector<f64>, angles: (f64, f64)| {
                let mut candidate = x.clone();
                (candidate[ry], candidate[rz]) = angles;
                let c = cost(&candidate);
                if c < best - TURN_GAIN * best.abs() {
                    best = c;
                    *x = candidate;
                }
            };
            for &axis in candidates.get(j).into_iter().flatten().skip(1) {
                let (a, b) = init::normal_angles(axis);
                let turns = ((x[rz] - b) / std::f64::consts::TAU).round();
                try_angles(&mut x, (a, b + turns * std::f64::consts::TAU));
            }
            let (a, b) = (x[ry], x[rz]);
            for k in TURNS.into_iter().filter(|&k| k != 0) {
                let flipped = if k % 2 == 0 { a } else { -a };
                try_angles(&mut x, (flipped, b + f64::from(k) * std::f64::consts::PI));
            }
        }
    }
    x
}

/// Share of the cost a further half-turn, roll or flip must save to be taken.
const TURN_GAIN: f64 = 1e-6;

/// Rolls tried about each vein normal, degrees.
const ROLLS: [f64; 8] = [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0];

/// For turbulent textures: for each seen control point (one sweep), the roll about its
/// vein normal (`rx` + [`ROLLS`]) and the normal's sign with the lowest cost.
fn search_roll_and_sign(problem: &GeometricProblem, seen: &[bool]) -> DVector<f64> {
    let mut x = problem.start.clone();
    let per_point = problem.layout.per_point();
    let cost = |x: &DVector<f64>| lm::NormalEquations::cost(problem, x).unwrap_or(f64::INFINITY);
    let mut best = cost(&x);
    for j in (0..problem.layout.points).filter(|&j| seen[j]) {
        let base = [0, 1, 2].map(|c| x[j * per_point + c]);
        let mut choice = base;
        for flip in [false, true] {
            for roll in ROLLS {
                if !flip && roll == 0.0 {
                    continue;
                }
                let mut candidate = x.clone();
                let angles = [
                    base[0] + roll.to_radians(),
                    if flip { -base[1] } else { base[1] },
                    if flip {
                        base[2] + std::f64::consts::PI
                    } else {
                        base[2]
                    },
                ];
                for (c, a) in angles.iter().enumerate() {
                    candidate[j * per_point + c] = *a;
                }
                let c = cost(&candidate);
                if c < best - TURN_GAIN * best.abs() {
                    best = c;
                    choice = angles;
                }
            }
        }
        for (c, a) in choice.iter().enumerate() {
            x[j * per_point + c] = *a;
        }
    }
    x
}

/// Every seen control point's vein normal turned over, `(ry, rz) → (−ry, rz + π)`.
fn flip_normals(set: &ControlSet, seen: &[bool]) -> ControlSet {
    let mut flipped = set.clone();
    for (p, _) in flipped
        .control_points
        .iter_mut()
        .zip(seen)
        .filter(|(_, seen)| **seen)
    {
        p.rotation[1] = -p.rotation[1];
        p.rotation[2] += 180.0;
    }
    flipped
}

/// Neighbours per control point for the smoothness prior.
const SMOOTHNESS_NEIGHBOURS: usize = 4;

/// Each control point with its [`SMOOTHNESS_NEIGHBOURS`] nearest others (k-d tree), as
/// pairs `(a, b)`, `a < b`, each once.
fn neighbour_pairs(positions: &[[f64; 3]]) -> Vec<(usize, usize)> {
    let Ok(tree) = kiddo::ImmutableKdTree::<f64, 3>::new_from_slice(positions) else {
        return Vec::new();
    };
    let wanted = (SMOOTHNESS_NEIGHBOURS + 1).min(positions.len());
    let Some(wanted) = std::num::NonZero::new(wanted) else {
        return Vec::new();
    };
    let mut pairs: Vec<(usize, usize)> = positions
        .iter()
        .enumerate()
        .flat_map(|(a, p)| {
            tree.query(p)
                .nearest_n::<kiddo::SquaredEuclidean<f64>>(wanted)
                .execute()
                .into_iter()
                .map(move |r| r.item as usize)
                .filter(move |&b| b != a)
                .map(move |b| (a.min(b), a.max(b)))
                .collect::<Vec<_>>()
        })
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}

/// The residuals per photograph: for each, the spread of its samples' direction angles
/// (degrees) and level distances (pixels), and the strokes the set does not explain:
/// those whose median direction error and median level distance are both beyond where
/// the robust loss gives a residual a fifth of a good one's weight (two scales). Both,
/// because either alone misjudges good strokes: on turbulent marble a stroke drawn
/// through its vertices cannot follow the finest wiggles of the vein's direction, and a
/// stroke along the right vein direction may sit between veins when the scale is off.
pub fn photo_residuals(
    dataset: &Dataset,
    observations: &Observations,
    directions: &[Option<f64>],
    levels: &[Option<f64>],
    solver: &crate::project::Solver,
) -> Vec<PhotoResiduals> {
    let limit = unexplained_limit_deg(solver.direction_scale);
    let level_limit = 2.0 * solver.level_scale_px;
    dataset
        .photos
        .iter()
        .enumerate()
        .map(|(index, photo)| {
            let strokes: Vec<&observations::StrokeSamples> = observations
                .strokes
                .iter()
                .filter(|s| s.photo == index)
                .collect();
            let angles: Vec<f64> = strokes
                .iter()
                .flat_map(|s| s.directions.clone().filter_map(|i| directions[i]))
                .collect();
            let distances: Vec<f64> = strokes
                .iter()
                .flat_map(|s| s.levels.clone().filter_map(|i| levels[i]))
                .collect();
            let unexplained = strokes
                .iter()
                .filter(|s| {
                    let a: Vec<f64> = s.directions.clone().filter_map(|i| directions[i]).collect();
                    let d: Vec<f64> = s.levels.clone().filter_map(|i| levels[i]).collect();
                    Spread::of(&a).median.is_some_and(|m| m > limit)
                        && Spread::of(&d).median.is_none_or(|m| m > level_limit)
                })
                .map(|s| s.index)
                .collect();
            PhotoResiduals {
                name: photo.name.clone(),
                strokes: photo.strokes.len(),
                direction_deg: Spread::of(&angles),
                level_px: Spread::of(&distances),
                unexplained_strokes: unexplained,
            }
        })
        .collect()
}

/// The direction error (degrees) beyond which a stroke counts as unexplained: where the
/// Cauchy weight 1/(1 + s) of its doubled-angle residual |Δu| = 2 sin Δθ falls below a
/// fifth, two scales out.
pub fn unexplained_limit_deg(direction_scale: f64) -> f64 {
    direction_scale.clamp(0.0, 1.0).asin().to_degrees() * 2.0
}

/// A control set's stroke residuals on a dataset, measured as the fit measures them.
pub struct StrokeMeasures {
    /// The samples.
    pub observations: Observations,
    /// Per direction sample, the angle between stroke and model direction, degrees.
    pub directions: Vec<Option<f64>>,
    /// Per direction sample, the model's unit vein direction in the image.
    pub model_directions: Vec<Option<glam::DVec2>>,
    /// Per level sample, its distance from its stroke's vein, pixels.
    pub levels: Vec<Option<f64>>,
    /// Per photograph.
    pub photos: Vec<PhotoResiduals>,
}

/// Measures `set` against the dataset's strokes with the project's sampling and level
/// settings; `None` when the set has no vein texture (nothing to compare with).
pub fn measure_strokes(dataset: &Dataset, set: &ControlSet) -> Option<StrokeMeasures> {
    let project = &dataset.project;
    let solver = &project.solver;
    let textures = problem::Textures::of_set(set);
    let crest = crate::simulate::set_crest_level(set, &project.pattern)?;
    let weighting = weights::Weighting::of_set(set, solver.nearest as usize);
    let observations =
        Observations::new(dataset, &weighting, &SamplingSettings::of_dataset(dataset));
    let points = set.control_points.len();
    let turbulent = set.control_points.iter().any(|p| p.turbulence > 0.0);
    let problem = GeometricProblem {
        observations: &observations,
        layout: Layout::for_textures(&[FitField::Rotation], points, textures.ids()),
        base: set.clone(),
        textures: textures.clone(),
        params: project.pattern,
        turbulence_on: turbulent && project.pattern.octaves > 0,
        settings: geometric_settings(project, Some(solver.levels), crest),
        start: Layout::for_textures(&[FitField::Rotation], points, textures.ids()).pack(set),
        neighbours: Vec::new(),
        photometric: None,
        nearest: solver.nearest as usize,
        ties: Vec::new(),
        far_field: None,
    }
    .with_far_field();
    let x = problem.start.clone();
    let model_directions = problem.model_directions(&x);
    let directions = problem.direction_angles(&model_directions);
    let levels = problem.level_distances(&x);
    let photos = photo_residuals(dataset, &observations, &directions, &levels, solver);
    Some(StrokeMeasures {
        directions,
        model_directions,
        levels,
        photos,
        observations,
    })
}

/// For every control point, the first point at exactly its position (itself if none).
fn coincident_leaders(set: &ControlSet) -> Vec<usize> {
    let position = |j: usize| set.control_points[j].position;
    let mut order: Vec<usize> = (0..set.control_points.len()).collect();
    order.sort_by(|&a, &b| {
        let (pa, pb) = (position(a), position(b));
        (0..3)
            .map(|c| pa[c].total_cmp(&pb[c]))
            .find(|o| o.is_ne())
            .unwrap_or(a.cmp(&b))
    });
    let mut leader: Vec<usize> = (0..order.len()).collect();
    for pair in order.windows(2) {
        if position(pair[0]) == position(pair[1]) {
            leader[pair[1]] = leader[pair[0]];
        }
    }
    leader
}

/// Rounds of the pixel stage at most: geometry with the palette held, then the palette.
const PIXEL_ROUNDS: usize = 3;

/// The pixel stage ends when a round lowers its cost by less than this share.
const PIXEL_ROUND_TOLERANCE: f64 = 1e-3;

/// Scale of the pixel residuals in units of the palette fit's robust RMS.
const PIXEL_SCALE_RMS: f64 = 3.0;

/// The pixels of the pixel stage, their weights, and the scale and palette of its last
/// round.
struct Pixels {
    samples: Vec<colours::ColourSample>,
    table: weights::WeightTable,
    scale: f64,
    palette: (Vec<[f64; 3]>, Vec<[f64; 3]>),
}

impl Pixels {
    /// `problem` with these pixels as residuals too, the palette (linear) held.
    fn attach<'a>(
        &'a self,
        mut problem: GeometricProblem<'a>,
        palette: (Vec<[f64; 3]>, Vec<[f64; 3]>),
        weight: f64,
    ) -> GeometricProblem<'a> {
        problem.photometric = Some(problem::Photometric {
            samples: &self.samples,
            weights: &self.table,
            colour1: palette.0,
            colour2: palette.1,
            scale: self.scale,
            weight,
        });
        // The far field again, now with the pixels.
        problem.with_far_field()
    }
}

/// Every control point's palette colour 1 or 2, linear.
fn linear_palette(set: &ControlSet, palette: u8) -> Vec<[f64; 3]> {
    set.control_points
        .iter()
        .map(|p| rgb_srgb_to_linear(if palette == 1 { p.colour1 } else { p.colour2 }))
        .collect()
}

/// Told of every iteration: the stage, the iteration and the cost.
pub type FitObserver = std::sync::Arc<dyn Fn(&str, u64, f64) + Send + Sync>;

/// How a caller follows and stops a fit.
#[derive(Clone, Default)]
pub struct FitControl {
    /// Set to stop: the current stage ends after its iteration, later stages are skipped,
    /// and the best set so far is returned, marked interrupted.
    pub interrupt: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Told of every iteration.
    pub observer: Option<FitObserver>,
}

impl FitControl {
    fn interrupted(&self) -> bool {
        self.interrupt
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::SeqCst))
    }
}

/// Fits the dataset's control set.
pub fn fit(dataset: &Dataset, control: &FitControl) -> Result<FitOutcome> {
    let clock = Instant::now();
    let project = &dataset.project;
    let solver = &project.solver;
    let sampling = SamplingSettings::of_dataset(dataset);
    let mut set = match &dataset.start {
        Some(s) => s.clone(),
        None => {
            // Place points over the annotated surface, from samples with a throw-away kernel.
            let probe = weights::Weighting::new(&[glam::DVec3::ZERO], 2.0, 1.0, 0);
            let o = Observations::new(dataset, &probe, &sampling);
            let positions: Vec<glam::DVec3> = o.levels.iter().map(|s| s.position).collect();
            if positions.is_empty() {
                return Err(InputError::new(
                    dataset.dir.join("annotations"),
                    "strokes",
                    "expected vein strokes on the object to place control points over",
                )
                .into());
            }
            place_control_points(&positions, solver.control_points as usize)
        }
    };
    let textures = problem::Textures::of_set(&set);
    let ids = textures.ids().to_vec();
    let controls_file = dataset.dir.join("controls.json");
    // The crest level of the strokes: the vein ids' (they must agree for crest levels).
    let crests: Vec<f64> = ids
        .iter()
        .filter_map(|k| crest_level(*k, &project.pattern))
        .collect();
    let Some(&crest) = crests.first() else {
        return Err(InputError::new(
            &controls_file,
            "control_points[].texture",
            "expected a vein texture (sine, marble, wood, stripes): checker has no veins to fit",
        )
        .into());
    };
    if solver.levels == Levels::Crest && crests.iter().any(|c| (c - crest).abs() > 1e-12) {
        return Err(InputError::new(
            &controls_file,
            "control_points[].texture",
            format!(
                "expected texture ids whose vein crests are one level of the phase for \
                 solver.levels \"crest\" ({} differ); set solver.levels to \"free\"",
                ids.iter()
                    .map(|k| format!("{k:?}").to_lowercase())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
        .into());
    }
    if ids.len() > 1 && project.fit.contains(&FitField::Position) {
        return Err(InputError::new(
            dataset.dir.join("project.json"),
            "fit",
            "expected no \"position\" for a set of several texture ids (the ids' summed \
             weights would move with the positions); fit the rest, or give every point one id",
        )
        .into());
    }
    // The weights of a set's control points as they are now (they move if positions are
    // fitted).
    let weighting_at = |set: &ControlSet| weights::Weighting::of_set(set, solver.nearest as usize);
    let observations = Observations::new(dataset, &weighting_at(&set), &sampling);
    let fields = &project.fit;
    let has = |f: FitField| fields.contains(&f);
    let mut log = StageLog::default();

    // 1. The global start.
    let start_clock = Instant::now();
    // Planar veins: every id with a phase is.
    let planar = ids.iter().all(|k| {
        matches!(
            k,
            TextureKind::Sine | TextureKind::Marble | TextureKind::Stripes | TextureKind::Checker
        )
    });
    // Coincident points: each tied to the first at its position.
    let leader = coincident_leaders(&set);
    let ties: Vec<(usize, usize)> = leader
        .iter()
        .enumerate()
        .filter(|(j, l)| *j != **l)
        .map(|(j, l)| (*l, j))
        .collect();
    // Which points the strokes see (the others keep their start through every search).
    let mut seen = vec![true; set.control_points.len()];
    let mut normal_candidates = vec![Vec::new(); set.control_points.len()];
    // A second start and its candidates: each point's robust axis (where it has one), the
    // scatter's candidates and a lattice of axes, searched point by point.
    let mut second_start: Option<(ControlSet, Vec<Vec<glam::DVec3>>)> = None;
    if planar && has(FitField::Rotation) && solver.global_start {
        let robust = init::robust_normals(
            &set,
            &observations,
            &leader,
            solver.loss,
            solver.direction_scale,
        );
        normal_candidates = init::initialise_normals(&mut set, &observations, &leader);
        seen = normal_candidates.iter().map(|c| !c.is_empty()).collect();
        let lattice = init::hemisphere_axes(LATTICE_AXES);
        let mut second = set.clone();
        let mut candidates = Vec::with_capacity(second.control_points.len());
        for (j, point) in second.control_points.iter_mut().enumerate() {
            let robust_axis = robust[leader[j]];
            if let Some(axis) = robust_axis {
                let (ry, rz) = init::normal_angles(axis);
                point.rotation[1] = ry.to_degrees();
                point.rotation[2] = rz.to_degrees();
                seen[j] = true;
            }
            let mut c: Vec<glam::DVec3> = robust_axis
                .into_iter()
                .chain(normal_candidates[j].iter().copied())
                .collect();
            if seen[j] {
                c.extend(&lattice);
            }
            candidates.push(c);
        }
        second_start = Some((second, candidates));
    }
    log.push(StageSummary {
        name: "start".into(),
        parameters: 0,
        residuals: observations.directions.len(),
        iterations: 0,
        start_cost: 0.0,
        end_cost: 0.0,
        termination: None,
        cost_history: Vec::new(),
        seconds: start_clock.elapsed().as_secs_f64(),
    });
    let turbulence_on =
        has(FitField::Turbulence) || set.control_points.iter().any(|p| p.turbulence > 0.0);
    // Neighbouring control points, for the smoothness prior.
    let neighbours = neighbour_pairs(
        &set.control_points
            .iter()
            .map(|p| p.position)
            .collect::<Vec<_>>(),
    );
    // Coarse to fine in turbulence: the finest octaves change with the slightest turn of a
    // control point, so a far start sees only noise in them. Fit the plain veins first
    // (no octaves), then add octaves.
    let full = project.pattern.octaves;
    let schedule: Vec<u32> = if turbulence_on && full > 0 {
        let mut s = vec![0, 1.min(full), 2.min(full), full];
        s.dedup();
        s
    } else {
        vec![full]
    };
    // A stage's problem without the far field of the K nearest: the half-turn searches
    // price each point on its own strokes (`GeometricProblem::around`), which drop it.
    let search_problem =
        |layout: Layout, base: &ControlSet, levels: Option<Levels>, octaves: u32| {
            let start = layout.pack(base);
            GeometricProblem {
                observations: &observations,
                layout,
                base: base.clone(),
                textures: textures.clone(),
                params: crate::texture::PatternParams {
                    octaves,
                    ..project.pattern
                },
                turbulence_on: turbulence_on && octaves > 0,
                settings: geometric_settings(project, levels, crest),
                start,
                neighbours: neighbours.clone(),
                photometric: None,
                nearest: solver.nearest as usize,
                ties: ties.clone(),
                far_field: None,
            }
        };
    let make_problem = |layout: Layout, base: &ControlSet, levels: Option<Levels>, octaves: u32| {
        search_problem(layout, base, levels, octaves).with_far_field()
    };
    let points = set.control_points.len();
    if has(FitField::Rotation) && solver.global_start {
        let problem = search_problem(
            Layout::for_textures(&[FitField::Rotation], points, &ids),
            &set,
            Some(Levels::Free),
            schedule[0],
        );
        let around = observations.strokes_around(AROUND_WEIGHT);
        set = problem.set_at(&resolve_turns(
            &problem,
            &around,
            &mut seen,
            &normal_candidates,
        ));
        if let Some((start, candidates)) = &mut second_start {
            let problem = search_problem(
                Layout::for_textures(&[FitField::Rotation], points, &ids),
                start,
                Some(Levels::Free),
                schedule[0],
            );
            *start = problem.set_at(&resolve_turns(&problem, &around, &mut seen, candidates));
        }
        // The start's time includes the searches over its candidates.
        if let Some(start) = log.stages.first_mut() {
            start.seconds = start_clock.elapsed().as_secs_f64();
        }
    }
    let mut last_problem_fields: Vec<FitField> = Vec::new();
    let geometric: Vec<FitField> = problem::GEOMETRIC_FIELDS
        .into_iter()
        .filter(|f| has(*f))
        .collect();
    for (level, &octaves) in schedule.iter().enumerate() {
        if control.interrupted() {
            break;
        }
        let suffix = if schedule.len() > 1 {
            format!(" ({octaves} octaves)")
        } else {
            String::new()
        };
        // Turbulence once there are octaves; positions at the finest level alone, from
        // the best geometry there is (they move only the weights' transitions).
        let last = level + 1 == schedule.len();
        let usable = |fields: &[FitField]| -> Vec<FitField> {
            fields
                .iter()
                .copied()
                .filter(|f| *f != FitField::Turbulence || octaves > 0)
                .filter(|f| *f != FitField::Position || last)
                .collect()
        };
        // 2. Directions: what the veins' directions see (first level only).
        let direction_fields = usable(
            &[FitField::Rotation, FitField::Turbulence]
                .into_iter()
                .filter(|f| has(*f))
                .collect::<Vec<_>>(),
        );
        if level == 0 && !direction_fields.is_empty() {
            // From the start, and from the second start: its end is kept if its cost is
            // clearly lower (the directions' cost has minima far from the truth, and either
            // start may lie in one; where the directions cannot tell the axes apart, as on
            // a flat face, the costs differ by noise and the scatter's candidates, chosen
            // across the surface, are the better guess).
            let name = format!("directions{suffix}");
            let problem = make_problem(
                Layout::for_textures(&direction_fields, points, &ids),
                &set,
                Some(Levels::Free),
                octaves,
            );
            let (x, summary) = run_stage(&name, &problem, problem.start.clone(), solver, control)?;
            set = problem.set_at(&x);
            let mut runs = vec![summary];
            let mut kept = 0;
            if let Some((start, _)) = second_start.take()
                && !control.interrupted()
            {
                let other = make_problem(
                    Layout::for_textures(&direction_fields, points, &ids),
                    &start,
                    Some(Levels::Free),
                    octaves,
                );
                let (y, summary) = run_stage(
                    &format!("{name} from the robust axes and a lattice"),
                    &other,
                    other.start.clone(),
                    solver,
                    control,
                )?;
                if summary.end_cost < (1.0 - SECOND_START_GAIN) * runs[kept].end_cost {
                    set = other.set_at(&y);
                    kept = runs.len();
                }
                runs.push(summary);
            }
            for (i, mut summary) in runs.into_iter().enumerate() {
                if i != kept {
                    summary.name.push_str(" (not kept)");
                }
                log.push(summary);
            }
            last_problem_fields = direction_fields;
            // Periods read off the strokes, once the normals are right. Directions and free
            // levels cannot tell a vein normal from its opposite, but crests can (the sine
            // turned over puts its crests half a period away): keep the sign whose crests
            // fit the strokes better.
            if planar && solver.global_start && solver.levels == Levels::Crest {
                let flipped = flip_normals(&set, &seen);
                let candidates: Vec<ControlSet> = [set.clone(), flipped]
                    .into_iter()
                    .map(|mut candidate| {
                        if has(FitField::Scale) {
                            init::initialise_periods(
                                &mut candidate,
                                &observations,
                                problem.params,
                                crest,
                                has(FitField::Offset),
                            );
                        }
                        candidate
                    })
                    .collect();
                let fields = usable(&geometric);
                let cost = |candidate: &ControlSet| {
                    let p = make_problem(
                        Layout::for_textures(&fields, points, &ids),
                        candidate,
                        Some(Levels::Crest),
                        octaves,
                    );
                    lm::NormalEquations::cost(&p, &p.start).unwrap_or(f64::INFINITY)
                };
                let costs: Vec<f64> = candidates.iter().map(cost).collect();
                let best = usize::from(costs[1] < costs[0]);
                set = candidates[best].clone();
            }
        }
        // The first level with turbulence sees what the plain veins could not: the roll
        // about each vein normal and the normal's sign move the noise.
        if octaves > 0
            && schedule[0] == 0
            && level == 1
            && has(FitField::Rotation)
            && solver.global_start
        {
            let problem = make_problem(
                Layout::for_textures(&[FitField::Rotation], points, &ids),
                &set,
                Some(solver.levels),
                octaves,
            );
            set = problem.set_at(&search_roll_and_sign(&problem, &seen));
        }
        // 3. Crests: every geometric field.
        if control.interrupted() {
            break;
        }
        let fields = usable(&geometric);
        if !fields.is_empty() {
            let problem = make_problem(
                Layout::for_textures(&fields, points, &ids),
                &set,
                Some(solver.levels),
                octaves,
            );
            let name = match solver.levels {
                Levels::Crest => "crests",
                Levels::Free => "levels",
            };
            let (x, summary) = run_stage(
                &format!("{name}{suffix}"),
                &problem,
                problem.start.clone(),
                solver,
                control,
            )?;
            set = problem.set_at(&x);
            last_problem_fields = fields;
            log.push(summary);
        }
    }

    // 3b. Pixels: the geometry refined against the photographs' colours too, the palette
    // held at its closed-form solution for the geometry so far and solved again after
    // each round. Not for turbulent sets: there the noise the strokes cannot pin down
    // dominates the pixels' residuals, and each iteration costs the noise's derivatives
    // at every pixel.
    let colour_fitted = has(FitField::Colour1) || has(FitField::Colour2);
    let colour_stride = colours::colour_stride(dataset);
    let mut pixels: Option<Pixels> = None;
    if solver.photometric_weight > 0.0
        && !turbulence_on
        && !last_problem_fields.is_empty()
        && !control.interrupted()
    {
        let samples = colours::colour_samples(dataset, colour_stride)?;
        let positions: Vec<glam::DVec3> = samples.iter().map(|s| s.position).collect();
        let mut data = Pixels {
            table: weighting_at(&set).table(&positions),
            samples,
            scale: 0.0,
            palette: (Vec::new(), Vec::new()),
        };
        for round in 1..=PIXEL_ROUNDS {
            if data.samples.is_empty() || control.interrupted() {
                break;
            }
            let palette = colours::solve_colours(
                &Tcf::new(&set, project.pattern),
                &weighting_at(&set),
                &data.samples,
                &linear_palette(&set, 1),
                &linear_palette(&set, 2),
                has(FitField::Colour1),
                has(FitField::Colour2),
            );
            // Three times the colours' robust RMS: the loss bends only for pixels the
            // model does not explain (highlights, stains, occluders).
            data.scale = (PIXEL_SCALE_RMS * palette.rms).max(1e-4);
            data.palette = (palette.colour1, palette.colour2);
            let problem = data.attach(
                make_problem(
                    Layout::for_textures(&last_problem_fields, points, &ids),
                    &set,
                    Some(solver.levels),
                    full,
                ),
                data.palette.clone(),
                solver.photometric_weight,
            );
            let (x, summary) = run_stage(
                &format!("pixels {round}"),
                &problem,
                problem.start.clone(),
                solver,
                control,
            )?;
            set = problem.set_at(&x);
            let settled =
                summary.start_cost - summary.end_cost <= PIXEL_ROUND_TOLERANCE * summary.start_cost;
            log.push(summary);
            if settled {
                break;
            }
        }
        pixels = Some(data);
    }
    // The stage that settles the geometry: the strokes, and the pixels where they were
    // fitted too (with the palette `palette`, linear).
    let final_problem = |base: &ControlSet, palette: (Vec<[f64; 3]>, Vec<[f64; 3]>)| {
        let problem = make_problem(
            Layout::for_textures(&last_problem_fields, points, &ids),
            base,
            Some(solver.levels),
            full,
        );
        match &pixels {
            Some(data) => data.attach(problem, palette, solver.photometric_weight),
            None => problem,
        }
    };

    // Observability and uncertainty of the geometric parameters at the solution.
    let mut uncertainty_method = "covariance";
    let mut unobservable = Vec::new();
    let mut uncertainties: Vec<Uncertainty> = vec![Uncertainty::default(); points];
    if !last_problem_fields.is_empty() {
        let palette = pixels
            .as_ref()
            .map(|d| d.palette.clone())
            .unwrap_or_default();
        let problem = final_problem(&set, palette);
        let x = problem.start.clone();
        let (observable, deviation, method) = observability_at(&problem, &x);
        uncertainty_method = method;
        let layout = &problem.layout;
        for (jp, u) in uncertainties.iter_mut().enumerate() {
            let point = &set.control_points[jp];
            for field in &layout.fields {
                let count = if *field == FitField::Turbulence { 1 } else { 3 };
                let mut values = [None; 3];
                // Components the layout holds (the scales along the veins) stay `None`.
                let mut seen = [false; 3];
                for k in 0..layout.per_point() {
                    let (f, c) = problem::field_and_component(layout.local(k));
                    if f != *field {
                        continue;
                    }
                    let i = jp * layout.per_point() + k;
                    seen[c] = observable[i];
                    values[c] = deviation[i].map(|d| match field {
                        FitField::Rotation => d.to_degrees(),
                        FitField::Scale => d * point.scale[c],
                        _ => d,
                    });
                }
                for (c, _) in seen.iter().enumerate().take(count).filter(|(_, s)| !**s) {
                    unobservable.push(Unobservable {
                        control_point: jp,
                        field: *field,
                        component: c,
                    });
                }
                match field {
                    FitField::Rotation => u.rotation = Some(values),
                    FitField::Scale => u.scale = Some(values),
                    FitField::Offset => u.offset = Some(values),
                    FitField::Turbulence => u.turbulence = Some(values[0]),
                    FitField::Position => u.position = Some(values),
                    _ => {}
                }
            }
        }
    }

    // The errors against the truth, in units of the bound there.
    let against_truth = match &dataset.truth {
        Some(truth) if truth.control_points.len() == points && !last_problem_fields.is_empty() => {
            let problem =
                final_problem(truth, (linear_palette(truth, 1), linear_palette(truth, 2)));
            let x_true = problem.start.clone();
            let x_fit = problem.layout.pack(&set);
            let (observable, bound, _) = observability_at(&problem, &x_true);
            let layout = &problem.layout;
            let mut errors = Vec::new();
            for i in 0..layout.len() {
                let (Some(sigma), true) = (bound[i], observable[i]) else {
                    continue;
                };
                if sigma.is_nan() || sigma <= 0.0 {
                    continue;
                }
                let (jp, k) = (i / layout.per_point(), i % layout.per_point());
                let local = layout.local(k);
                let (field, component) = problem::field_and_component(local);
                let delta = x_fit[i] - x_true[i];
                let error = match field {
                    FitField::Rotation => delta.to_degrees(),
                    FitField::Scale => delta.exp() - 1.0,
                    _ => delta,
                };
                errors.push(ParameterError {
                    control_point: jp,
                    field,
                    component,
                    error,
                    z: delta / sigma,
                });
            }
            let z: Vec<f64> = errors.iter().map(|e| e.z).collect();
            let rms = (!z.is_empty())
                .then(|| (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt());
            let abs: Vec<f64> = z.iter().map(|v| v.abs()).collect();
            Some(AgainstTruth {
                parameters: errors.len(),
                rms_z: rms,
                median_abs_z: Spread::of(&abs).median,
                errors,
            })
        }
        _ => None,
    };

    // Residuals per photograph at the fitted geometry.
    let photos = {
        let problem = make_problem(
            Layout::for_textures(&last_problem_fields, points, &ids),
            &set,
            Some(solver.levels),
            full,
        );
        let (directions, levels) = problem.measures(&problem.start);
        photo_residuals(dataset, &observations, &directions, &levels, solver)
    };

    // 4. Colours.
    let mut colour_rms = None;
    // The pixels the pixel stage compared, unless the colours' fit below says otherwise.
    let mut colour_samples = pixels.as_ref().map_or(0, |data| data.samples.len());
    if colour_fitted && !control.interrupted() {
        let clock = Instant::now();
        let samples = match pixels {
            Some(data) => data.samples,
            None => colours::colour_samples(dataset, colour_stride)?,
        };
        let tcf = Tcf::new(&set, project.pattern);
        let (start1, start2) = (linear_palette(&set, 1), linear_palette(&set, 2));
        let fit = colours::solve_colours(
            &tcf,
            &weighting_at(&set),
            &samples,
            &start1,
            &start2,
            has(FitField::Colour1),
            has(FitField::Colour2),
        );
        for (j, p) in set.control_points.iter_mut().enumerate() {
            p.colour1 = rgb_linear_to_srgb(fit.colour1[j]);
            p.colour2 = rgb_linear_to_srgb(fit.colour2[j]);
            let to_srgb = |linear: [f64; 3], sigma: Option<f64>| {
                linear.map(|v| sigma.map(|s| colours::srgb_sigma(v, s)))
            };
            if has(FitField::Colour1) {
                uncertainties[j].colour1 = Some(to_srgb(fit.colour1[j], fit.colour1_sigma[j]));
                if fit.colour1_sigma[j].is_none() {
                    (0..3).for_each(|c| {
                        unobservable.push(Unobservable {
                            control_point: j,
                            field: FitField::Colour1,
                            component: c,
                        })
                    });
                }
            }
            if has(FitField::Colour2) {
                uncertainties[j].colour2 = Some(to_srgb(fit.colour2[j], fit.colour2_sigma[j]));
                if fit.colour2_sigma[j].is_none() {
                    (0..3).for_each(|c| {
                        unobservable.push(Unobservable {
                            control_point: j,
                            field: FitField::Colour2,
                            component: c,
                        })
                    });
                }
            }
        }
        colour_rms = Some(fit.rms);
        colour_samples = fit.samples;
        log.push(StageSummary {
            name: "colours".into(),
            parameters: set.control_points.len()
                * 3
                * (usize::from(has(FitField::Colour1)) + usize::from(has(FitField::Colour2))),
            residuals: 3 * fit.samples,
            iterations: 4,
            start_cost: 0.0,
            end_cost: 0.5 * 3.0 * fit.samples as f64 * fit.rms * fit.rms,
            termination: None,
            cost_history: Vec::new(),
            seconds: clock.elapsed().as_secs_f64(),
        });
    }
    for (p, u) in set.control_points.iter_mut().zip(uncertainties) {
        p.uncertainty = Some(u);
    }
    if control.interrupted() {
        log.converged = false;
        log.termination = Some(Termination::Interrupted);
    }
    let summary = FitSummary {
        version: SUMMARY_VERSION,
        converged: log.converged,
        termination: log.termination,
        stages: log.stages,
        observations: ObservationSummary {
            strokes: observations.strokes.len(),
            direction_samples: observations.directions.len(),
            level_samples: observations.levels.len(),
            colour_samples,
            sample_spacing_px: observations.spacing_px,
            colour_stride_px: colour_stride,
            dropped: observations.dropped.clone(),
            nearest: (solver.nearest > 0 && (solver.nearest as usize) < points)
                .then_some(solver.nearest),
            neglected_weight: {
                let (d, l) = (&observations.direction_weights, &observations.level_weights);
                NeglectedWeight {
                    bound_max: d.neglected_max.max(l.neglected_max),
                    bound_mean: 0.5 * (d.neglected_mean + l.neglected_mean),
                    measured_max: d.neglected_measured_max.max(l.neglected_measured_max),
                    measured_mean: 0.5 * (d.neglected_measured_mean + l.neglected_measured_mean),
                }
            },
        },
        unobservable,
        uncertainty: uncertainty_method,
        colour_rms,
        against_truth,
        photos,
        seconds: clock.elapsed().as_secs_f64(),
    };
    set.fit = Some(serde_json::json!({
        "converged": summary.converged,
        "termination": summary.termination,
        "iterations": summary.stages.iter().map(|s| s.iterations).sum::<u64>(),
        "final_cost": summary.stages.iter().rev().find(|s| s.termination.is_some()).map(|s| s.end_cost),
        "unobservable": summary.unobservable.len(),
    }));
    Ok(FitOutcome {
        controls: set,
        summary,
    })
}
