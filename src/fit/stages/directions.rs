//! **Directions**: the rotations (and turbulence, where there are octaves) from the
//! strokes' direction residuals and their free levels (each stroke's own level profiled
//! out), which do not depend on the scale along the vein normal nor on the offset: a start
//! that knows neither can still turn the veins right.
//!
//! Runs from the start, from the second start and from the photographs' field, each run's
//! rotations held near its start ([`ROTATION_PRIOR_WEIGHT`]); a later run's end is kept if
//! its cost (the project's, without that prior) is clearly lower
//! than the one kept so far (the field's always where no stroke lies on the object), and
//! every end is left for the periods stage to price again on the crests. The directions' cost has minima far from the truth, and either start may
//! lie in one; where the directions cannot tell the axes apart, as on a flat face, the
//! costs differ by noise and the scatter's candidates, chosen across the surface, are the
//! better guess. It comes after the start, whose normals it needs within its basin, and
//! before the periods, which read the strokes' spacing along the normals it finds.
//!
//! Where the project asks for smoothness, the first start is also run stiff first: at
//! [`STIFF_SMOOTHNESS`] times the project's smoothness weight, then at the project's own
//! from there, and that end competes with the others on the project's cost. A start whose
//! points are each off by their own error turns the veins between them (the texture's
//! direction follows the attributes' gradient, which the errors' differences make), and with
//! hundreds of points the directions' cost is full of minima those twists leave; the stiff
//! run takes the differences out first. The competition keeps a run that unwound a real
//! winding from being kept.

use crate::error::Result;
use crate::project::{FitField, Levels};
use crate::tcf::ControlSet;

use super::{DirectionEnd, FitState, Stage};
use crate::fit::context::{FitContext, Octave};
use crate::fit::lm::NormalEquations;
use crate::fit::problem::GeometricProblem;
use crate::fit::summary::{NOT_KEPT, StageSummary};

/// Share of the cost a later start's end must save to be kept over an earlier one's (here
/// on the directions' cost; the periods stage prices the ends again on the crests').
pub const SECOND_START_GAIN: f64 = 0.05;

/// Factor on the project's smoothness weight for the stiff run before the continuation
/// from the first start. On 300 / 1 000 / 2 000 points from ±10° starts
/// (`scripts/fit_scaling.py`), 1 000 gave median axis errors of 0.04° / 0.36° / 3.6°
/// against 0.05° / 1.30° / 10.4° without it; 100 gave 0.55° at 1 000 points.
pub const STIFF_SMOOTHNESS: f64 = 1000.0;

/// Weight per squared radian of the prior that holds each rotation angle near its start
/// in every run of this stage (added to the project's `prior_weight`): a start's angles are
/// trusted to about 1/√10 rad, 18°, where the strokes do not say otherwise. The strokes see
/// a point's vein trace across the surface but barely its dip into it, the angle between
/// the vein normal and the surface, which changes only how far apart the veins lie (the
/// crests and the pixels see it). With nothing to hold the dips, at hundreds of points the
/// runs crept along them to the iteration cap, and a solver that followed them faster left
/// 2 000 points' dips a median 29.5° off, where no later stage brought them back. On
/// `scripts/fit_scaling.py`'s spheres it took the median axis error from 0.35° to 0.28° at
/// 1 000 points and from 3.8° to 0.83° at 2 000, where every run of the stage now ends on
/// the cost tolerance.
pub const ROTATION_PRIOR_WEIGHT: f64 = 10.0;

/// The problem of one run: the directions and free levels at `octaves` from `start`, the
/// rotations of the points the strokes see held by [`ROTATION_PRIOR_WEIGHT`]. Points no
/// stroke sees keep their start without it (the solver holds what no residual sees), and
/// a point coincident with another is held through the tie to it, for two anchors a
/// little apart would pull the pair apart.
fn directions_problem<'f>(
    fit: &'f FitContext<'_>,
    fields: &[FitField],
    start: &ControlSet,
    seen: &[bool],
    octaves: u32,
) -> GeometricProblem<'f> {
    let mut problem = fit.problem(fields, start, Some(Levels::Free), octaves);
    let mut weights: Vec<f64> = seen
        .iter()
        .map(|&seen| if seen { ROTATION_PRIOR_WEIGHT } else { 0.0 })
        .collect();
    for &(_, follower) in &problem.ties {
        if let Some(weight) = weights.get_mut(follower) {
            *weight = 0.0;
        }
    }
    problem.rotation_prior = weights;
    problem
}

/// The directions stage at one level of the turbulence schedule (the first).
pub struct Directions {
    /// The level.
    pub octave: Octave,
}

impl Stage for Directions {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let octaves = self.octave.octaves;
        let fields = self.octave.usable(&fit.direction_fields());
        let name = format!("directions{}", self.octave.suffix());
        // The starts, in order of preference: the strokes' scatter, their robust axes and
        // a lattice, and the photographs' field.
        let smoothness = fit.solver().smoothness_weight;
        let mut starts: Vec<Start> = vec![Start::plain(name.clone(), state.set.clone())];
        if smoothness > 0.0 {
            starts.push(Start {
                stiff: true,
                ..Start::plain(format!("{name} after a stiff run"), state.set.clone())
            });
        }
        if let Some(second) = state.second_start.take() {
            let label = format!("{name} from the robust axes and a lattice");
            starts.push(Start::plain(label, second.set));
        }
        if let Some(field) = state.field_start.clone() {
            starts.push(Start {
                field_scales: state.field_scaled,
                field_own: true,
                ..Start::plain(format!("{name} from the photographs"), field)
            });
        }
        let mut kept = 0;
        // The runs with their ends; the stiff run's own summary, with the index of the run
        // it precedes, is never kept.
        let mut runs: Vec<Run> = Vec::new();
        let mut stiff_run: Option<(usize, StageSummary)> = None;
        for (i, start) in starts.into_iter().enumerate() {
            if i > 0 && fit.control.interrupted() {
                break;
            }
            let Start {
                label,
                set: mut start,
                field_scales,
                field_own,
                stiff,
            } = start;
            if stiff {
                let mut problem = directions_problem(fit, &fields, &start, &state.seen, octaves);
                problem.settings.smoothness_weight = STIFF_SMOOTHNESS * smoothness;
                let label = format!("{name} at {STIFF_SMOOTHNESS}× the smoothness");
                let (x, mut summary) = fit.solve(&label, &problem)?;
                summary.name.push_str(NOT_KEPT);
                start = problem.set_at(&x);
                stiff_run = Some((runs.len(), summary));
                if fit.control.interrupted() {
                    break;
                }
            }
            let mut problem = directions_problem(fit, &fields, &start, &state.seen, octaves);
            let (x, summary) = fit.solve(&label, &problem)?;
            // The ends compete on the project's own cost: each run's prior holds it near a
            // start of its own.
            problem.rotation_prior.clear();
            let cost = NormalEquations::cost(&problem, &x).unwrap_or(f64::INFINITY);
            // With no stroke on the object only the photographs' field determined anything.
            let better = match runs.get(kept) {
                None => true,
                Some(_) if fit.observations.directions.is_empty() => field_own,
                Some(best) => cost < (1.0 - SECOND_START_GAIN) * best.cost,
            };
            if better {
                kept = runs.len();
            }
            runs.push(Run {
                summary,
                end: problem.set_at(&x),
                field_scales,
                cost,
            });
        }
        state.direction_ends.clear();
        for (i, run) in runs.into_iter().enumerate() {
            let Run {
                mut summary,
                end,
                field_scales,
                ..
            } = run;
            if let Some((_, summary)) = stiff_run.take_if(|(before, _)| *before == i) {
                state.log.push(summary);
            }
            if i == kept {
                state.set = end.clone();
            } else {
                summary.name.push_str(NOT_KEPT);
            }
            state.direction_ends.push(DirectionEnd {
                log_index: state.log.stages.len(),
                set: end,
                field_scales,
                kept: i == kept,
            });
            state.log.push(summary);
        }
        // A stiff run whose continuation was interrupted.
        if let Some((_, summary)) = stiff_run {
            state.log.push(summary);
        }
        state.free = fields;
        Ok(state)
    }
}

/// Where one run of the directions stage ended.
struct Run {
    /// Its summary.
    summary: StageSummary,
    /// The set at its end.
    end: ControlSet,
    /// Whether its scales are the photographs' field's.
    field_scales: bool,
    /// The project's cost at its end, without the stage's rotation prior.
    cost: f64,
}

/// One start of the directions stage.
struct Start {
    /// Its summary's name.
    label: String,
    /// The set it starts from.
    set: ControlSet,
    /// Whether its scales are the photographs' field's.
    field_scales: bool,
    /// Whether it is the photographs' field's own set.
    field_own: bool,
    /// Whether it runs at [`STIFF_SMOOTHNESS`] times the smoothness weight first.
    stiff: bool,
}

impl Start {
    /// From `set`, scales its own, run once.
    fn plain(label: String, set: ControlSet) -> Self {
        Self {
            label,
            set,
            field_scales: false,
            field_own: false,
            stiff: false,
        }
    }
}
