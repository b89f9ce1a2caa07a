//! What a fit reports (`summary.json`, SPEC §5): per stage its parameters, residuals,
//! iterations, costs and time; the observations used and dropped; the parameters the
//! observations do not determine; the residuals per photograph; and, for synthetic data,
//! the errors against the truth.

use serde::Serialize;

use crate::project::FitField;
use crate::tcf::ControlSet;

use crate::dataset::{Dataset, LeftOut};

use super::lm::{SolverProfile, Termination};
use super::observations::{Dropped, Observations};
use super::verdict::Verdict;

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
    /// Of an iterative stage, where the solver's time went (the rest of `seconds` built
    /// the stage's problem).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<SolverProfile>,
}

impl StageSummary {
    /// A stage that took no iterative steps (a search, a measurement, or a problem with
    /// nothing to fit): its costs 0 and no termination.
    pub fn without_iterations(
        name: &str,
        parameters: usize,
        residuals: usize,
        seconds: f64,
    ) -> Self {
        Self {
            name: name.into(),
            parameters,
            residuals,
            iterations: 0,
            start_cost: 0.0,
            end_cost: 0.0,
            termination: None,
            cost_history: Vec::new(),
            seconds,
            profile: None,
        }
    }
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
    /// Of those, strokes merged into another of their photograph that traces the same vein
    /// (`solver.same_vein_px`): each vein counts once.
    pub merged_strokes: usize,
    /// Direction samples used.
    pub direction_samples: usize,
    /// Level samples used.
    pub level_samples: usize,
    /// Colour samples used by the colours' fit, or by the pixel stage when the colours are
    /// not fitted (0: neither ran).
    pub colour_samples: usize,
    /// Samples of the photographs' own field of vein directions and spacings (0: not
    /// measured).
    pub field_samples: usize,
    /// Spacing of the direction samples along the strokes, pixels
    /// (`solver.sample_spacing_px`, or wider where `solver.max_direction_samples` binds).
    pub sample_spacing_px: f64,
    /// Every this many of a stroke's vertices is a level sample, and its last (1, or more
    /// where `solver.max_level_samples` binds).
    pub level_stride: usize,
    /// Pixel stride of the colour samples (`solver.colour_stride_px`, or wider where
    /// `solver.max_colour_samples` binds).
    pub colour_stride_px: u32,
    /// What was dropped and why.
    pub dropped: Dropped,
    /// Seconds spent taking the samples and their weights, before any stage.
    pub seconds: f64,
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
    /// Whether the fitted set explains its data, and where not.
    pub verdict: Verdict,
    /// The stages, in order.
    pub stages: Vec<StageSummary>,
    /// Observations.
    pub observations: ObservationSummary,
    /// What the dataset holds that the fit did not use.
    pub left_out: LeftOutSummary,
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

/// What a dataset holds that a fit or a verification did not use, named.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct LeftOutSummary {
    /// The files no photograph uses.
    #[serde(flatten)]
    pub files: LeftOut,
    /// The strokes every sample of which lies outside their photograph's mask.
    pub strokes_outside_masks: Vec<StrokeName>,
}

/// One stroke: its photograph's `NAME` and its index among the photograph's vein strokes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct StrokeName {
    /// The photograph.
    pub photo: String,
    /// Index among its vein strokes, in file order from 0.
    pub stroke: usize,
}

impl LeftOutSummary {
    /// What `dataset` and its `observations` (if measured) leave out.
    pub fn of(dataset: &Dataset, observations: Option<&Observations>) -> Self {
        Self {
            files: dataset.left_out.clone(),
            strokes_outside_masks: observations
                .map(|o| o.outside_mask_strokes.as_slice())
                .unwrap_or_default()
                .iter()
                .map(|&(photo, stroke)| StrokeName {
                    photo: dataset.photos[photo].name.clone(),
                    stroke,
                })
                .collect(),
        }
    }

    /// The line naming the strokes wholly outside their masks, if any, for the terminal.
    pub fn stroke_line(&self) -> Option<String> {
        let names: Vec<String> = self
            .strokes_outside_masks
            .iter()
            .map(|s| format!("{} stroke {}", s.photo, s.stroke))
            .collect();
        (!names.is_empty()).then(|| {
            format!(
                "left out {} strokes that lie wholly outside their photograph's mask: {}",
                names.len(),
                shortened(&names)
            )
        })
    }
}

/// At most eight of `names`, comma-separated, and how many more.
fn shortened(names: &[String]) -> String {
    const SHOWN: usize = 8;
    let mut shown = names
        .iter()
        .take(SHOWN)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > SHOWN {
        shown.push_str(&format!(", and {} more", names.len() - SHOWN));
    }
    shown
}

impl LeftOut {
    /// One line per kind of file left out (none when nothing is), for the terminal.
    pub fn lines(&self) -> Vec<String> {
        [
            (
                &self.unposed_photographs,
                "photographs under images/ the model does not pose (the photogrammetry tool \
                 did not register them)",
            ),
            (
                &self.annotations_without_photograph,
                "labelme files under annotations/ that belong to no posed photograph",
            ),
            (
                &self.masks_without_photograph,
                "mask images under masks/ that belong to no posed photograph",
            ),
        ]
        .into_iter()
        .filter(|(names, _)| !names.is_empty())
        .map(|(names, what)| format!("left out {} {what}: {}", names.len(), shortened(names)))
        .collect()
    }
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

/// What a stage's name ends with when its result did not go on (another start's, or the
/// set from before it, did).
pub const NOT_KEPT: &str = " (not kept)";

/// The stages run so far.
#[derive(Debug, Clone, Default)]
pub struct StageLog {
    /// The stages, in order.
    pub stages: Vec<StageSummary>,
}

impl StageLog {
    /// Appends a stage.
    pub fn push(&mut self, stage: StageSummary) {
        self.stages.push(stage);
    }

    /// The iterative stages whose results went on (not marked [`NOT_KEPT`]).
    fn kept_terminations(&self) -> impl Iterator<Item = Termination> + '_ {
        self.stages
            .iter()
            .filter(|s| !s.name.ends_with(NOT_KEPT))
            .filter_map(|s| s.termination)
    }

    /// Whether every iterative stage whose result went on converged: a run set aside
    /// does not make the fit unconverged, whatever stopped it.
    pub fn converged(&self) -> bool {
        self.kept_terminations().all(|t| t.converged())
    }

    /// Why the last iterative stage whose result went on stopped.
    pub fn termination(&self) -> Option<Termination> {
        self.kept_terminations().last()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stage(name: &str, termination: Option<Termination>) -> StageSummary {
        StageSummary {
            termination,
            ..StageSummary::without_iterations(name, 4, 10, 0.0)
        }
    }

    #[test]
    fn a_run_set_aside_does_not_make_the_fit_unconverged() {
        let mut log = StageLog::default();
        log.push(stage(
            &format!("directions{NOT_KEPT}"),
            Some(Termination::IterationCap),
        ));
        log.push(stage(
            "directions from the photographs",
            Some(Termination::CostTolerance),
        ));
        log.push(stage("phases", None));
        assert!(log.converged());
        assert_eq!(log.termination(), Some(Termination::CostTolerance));
        // A kept run that stopped at its cap does.
        log.push(stage("crests", Some(Termination::IterationCap)));
        assert!(!log.converged());
        assert_eq!(log.termination(), Some(Termination::IterationCap));
        assert!(StageLog::default().converged());
        assert_eq!(StageLog::default().termination(), None);
    }
}
