//! The estimator (`tcf fit`): control-point attributes fitted to annotated photographs by
//! nonlinear least squares on the TCF's own output.
//!
//! A fit is a list of [`stages`], each taking the [`FitState`] the ones before it left
//! (the control set, the fields held free, the stage log) and the [`FitContext`] all of
//! them share (the dataset, the strokes' observations, the settings), and returning the
//! state after it: the global start of [`init`] (vein normals from the stroke tangents)
//! for sine, marble and stripes; the directions, which do not depend on the scale along
//! the vein normal; the periods; the crests, which see the vein spacing and placement,
//! coarse to fine over the turbulence octaves; the phases of points no stroke sees; the
//! pixels; the observability; and the
//! colours in closed form ([`colours`]). [`fit`] says which run and in what order.
//!
//! Positions stay where the user placed them unless `fit` lists `position`: then they join
//! the crests stage at the finest turbulence level, the pixel stage after it, and the
//! weights are rebuilt from them for the colours. Parameters the observations cannot see are
//! found from the last Jacobian, held at their start (the solver never moves them) and
//! reported with `null` uncertainty.

pub mod colours;
pub mod context;
pub mod field;
pub mod init;
pub mod lm;
pub mod local;
pub mod observations;
pub mod placement;
pub mod problem;
pub mod residuals;
pub mod sparse;
pub mod stages;
pub mod summary;
pub mod tracings;
pub mod verdict;
pub mod weights;

use std::time::Instant;

use crate::dataset::Dataset;
use crate::error::{InputError, Result};
use crate::project::{FitField, Levels};

use lm::Termination;
use stages::observability::against_truth;
use stages::{
    Colours, Crests, Directions, Observability, Periods, PhotographField, PixelRounds,
    RollsAndSigns, Stage, Start, UnseenPhases,
};
use summary::{AgainstTruth, LeftOutSummary, NeglectedWeight};
use verdict::Verdict;

pub use context::FitContext;
pub use placement::place_control_points;
pub use residuals::{StrokeMeasures, measure_strokes, photo_residuals, unexplained_limit_deg};
pub use stages::FitState;
pub use summary::{
    FitOutcome, FitSummary, ObservationSummary, PhotoResiduals, SUMMARY_VERSION, Spread,
    StageSummary, Unobservable,
};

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
    /// Whether the caller asked the fit to stop.
    fn interrupted(&self) -> bool {
        self.interrupt
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::SeqCst))
    }
}

/// Fits the dataset's control set.
pub fn fit(dataset: &Dataset, control: &FitControl) -> Result<FitOutcome> {
    let clock = Instant::now();
    let (fit, start) = FitContext::prepare(dataset, control)?;
    let solver = fit.solver();
    let fit = &fit;
    let mut state = FitState::new(start);
    let searched = fit.has(FitField::Rotation) && solver.global_start;
    let field_start = searched && fit.planar && solver.photograph_field;
    if let Some(found) = dataset.no_strokes_found()
        && !field_start
        && solver.photometric_weight == 0.0
        && !fit.geometric_fields().is_empty()
    {
        return Err(nothing_determines_the_geometry(dataset, &found).into());
    }
    if field_start {
        state = PhotographField.run(fit, state)?;
    }
    let mut state = Start.run(fit, state)?;
    for level in 0..fit.schedule.len() {
        if control.interrupted() {
            break;
        }
        let octave = fit.octave(level);
        // The directions and periods at the first level only: later levels start from them.
        if level == 0 && !octave.usable(&fit.direction_fields()).is_empty() {
            state = Directions { octave }.run(fit, state)?;
            // Periods need the start's normals and crest levels to choose the normals' sign.
            if fit.planar && solver.global_start && solver.levels == Levels::Crest {
                state = Periods { octave }.run(fit, state)?;
            }
        }
        // The first level with turbulence sees what the plain veins could not: the roll
        // about each vein normal and the normal's sign move the noise.
        if octave.octaves > 0 && fit.schedule[0] == 0 && level == 1 && searched {
            state = RollsAndSigns { octave }.run(fit, state)?;
        }
        if control.interrupted() {
            break;
        }
        if !octave.usable(&fit.geometric_fields()).is_empty() {
            state = Crests { octave }.run(fit, state)?;
        }
    }
    if solver.photometric_weight > 0.0 && !state.free.is_empty() && !control.interrupted() {
        if searched && UnseenPhases::applies(fit, &state) {
            state = UnseenPhases.run(fit, state)?;
        }
        state = PixelRounds.run(fit, state)?;
    }
    if !state.free.is_empty() {
        state = Observability.run(fit, state)?;
    }
    let against_truth = against_truth(fit, &state);
    let (photos, levels) = fit.stroke_residuals(&state.free, &state.set);
    if (fit.has(FitField::Colour1) || fit.has(FitField::Colour2)) && !control.interrupted() {
        state = Colours.run(fit, state)?;
    } else if !control.interrupted() {
        state.colour_explained = stages::colours::geometry_against_pixels(fit, &state);
    }
    let mut verdict = verdict::judge(
        fit.points(),
        &fit.observations,
        &photos,
        &levels,
        state.colour_explained.clone(),
        state.field_start.is_some(),
        solver.level_scale_px,
    );
    verdict.suggest_smoothness(fit.points(), solver.smoothness_weight);
    Ok(outcome(fit, state, against_truth, photos, verdict, clock))
}

/// The refusal of a fit of the veins' geometry that nothing can determine: no stroke
/// (`found` says what was looked for), no photographs' field, no pixel stage.
fn nothing_determines_the_geometry(dataset: &Dataset, found: &str) -> InputError {
    InputError::new(
        dataset.dir.join("annotations"),
        "vein strokes",
        format!(
            "expected something that determines the veins' geometry, found {found}, with \
             solver.photograph_field or solver.global_start off (no start from the \
             photographs' own field) and solver.photometric_weight 0 (no pixel stage): \
             draw vein strokes in labelme (a line strip along each vein you can follow, \
             labelled {:?}), or let the photographs speak (photograph_field and global_start \
             true, photometric_weight above 0)",
            dataset.project.vein_label
        ),
    )
}

/// The fitted set and `summary.json` from the state the stages left; `clock` started with
/// the fit.
fn outcome(
    fit: &FitContext<'_>,
    state: FitState,
    against_truth: Option<AgainstTruth>,
    photos: Vec<PhotoResiduals>,
    verdict: Verdict,
    clock: Instant,
) -> FitOutcome {
    let solver = fit.solver();
    let observations = &fit.observations;
    let points = fit.points();
    let mut set = state.set;
    for (p, u) in set
        .control_points
        .iter_mut()
        .zip(state.uncertainty.per_point)
    {
        p.uncertainty = Some(u);
    }
    let (converged, termination) = if fit.control.interrupted() {
        (false, Some(Termination::Interrupted))
    } else {
        (state.log.converged(), state.log.termination())
    };
    let (d, l) = (&observations.direction_weights, &observations.level_weights);
    let summary = FitSummary {
        version: SUMMARY_VERSION,
        converged,
        termination,
        verdict,
        stages: state.log.stages,
        observations: ObservationSummary {
            strokes: observations.annotated_strokes(),
            merged_strokes: observations.annotated_strokes() - observations.strokes.len(),
            direction_samples: observations.directions.len(),
            level_samples: observations.levels.len(),
            colour_samples: state.colour_samples,
            field_samples: state.field_samples,
            sample_spacing_px: observations.spacing_px,
            level_stride: observations.level_stride,
            colour_stride_px: fit.colour_stride,
            dropped: observations.dropped.clone(),
            seconds: fit.observations_seconds,
            nearest: (solver.nearest > 0 && (solver.nearest as usize) < points)
                .then_some(solver.nearest),
            neglected_weight: NeglectedWeight {
                bound_max: d.neglected_max.max(l.neglected_max),
                bound_mean: 0.5 * (d.neglected_mean + l.neglected_mean),
                measured_max: d.neglected_measured_max.max(l.neglected_measured_max),
                measured_mean: 0.5 * (d.neglected_measured_mean + l.neglected_measured_mean),
            },
        },
        left_out: LeftOutSummary::of(fit.dataset, Some(observations)),
        unobservable: state.uncertainty.unobservable,
        uncertainty: state.uncertainty.method,
        colour_rms: state.colour_rms,
        against_truth,
        photos,
        seconds: clock.elapsed().as_secs_f64(),
    };
    set.fit = Some(serde_json::json!({
        "converged": summary.converged,
        "explained": summary.verdict.explained,
        "termination": summary.termination,
        "iterations": summary.stages.iter().map(|s| s.iterations).sum::<u64>(),
        "final_cost": summary.stages.iter().rev().find(|s| s.termination.is_some()).map(|s| s.end_cost),
        "unobservable": summary.unobservable.len(),
    }));
    FitOutcome {
        controls: set,
        summary,
    }
}
