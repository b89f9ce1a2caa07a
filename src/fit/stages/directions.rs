//! **Directions**: the rotations (and turbulence, where there are octaves) from the
//! strokes' direction residuals and their free levels (each stroke's own level profiled
//! out), which do not depend on the scale along the vein normal nor on the offset: a start
//! that knows neither can still turn the veins right.
//!
//! Runs from the start, from the second start and from the photographs' field; a later run's end is kept if its cost is clearly lower
//! than the one kept so far (the field's always where no stroke lies on the object), and
//! every end is left for the periods stage to price again on the crests. The directions' cost has minima far from the truth, and either start may
//! lie in one; where the directions cannot tell the axes apart, as on a flat face, the
//! costs differ by noise and the scatter's candidates, chosen across the surface, are the
//! better guess. It comes after the start, whose normals it needs within its basin, and
//! before the periods, which read the strokes' spacing along the normals it finds.

use crate::error::Result;
use crate::project::Levels;
use crate::tcf::ControlSet;

use super::{DirectionEnd, FitState, Stage};
use crate::fit::context::{FitContext, Octave};
use crate::fit::summary::{NOT_KEPT, StageSummary};

/// Share of the cost a later start's end must save to be kept over an earlier one's (here
/// on the directions' cost; the periods stage prices the ends again on the crests').
pub const SECOND_START_GAIN: f64 = 0.05;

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
        // (name, start, whether its scales are the field's, whether it is the field's own)
        let mut starts: Vec<(String, ControlSet, bool, bool)> =
            vec![(name.clone(), state.set.clone(), false, false)];
        if let Some(second) = state.second_start.take() {
            let label = format!("{name} from the robust axes and a lattice");
            starts.push((label, second.set, false, false));
        }
        if let Some(field) = state.field_start.clone() {
            let label = format!("{name} from the photographs");
            starts.push((label, field, state.field_scaled, true));
        }
        let mut kept = 0;
        let mut runs: Vec<(StageSummary, ControlSet, bool)> = Vec::new();
        for (i, (label, start, field_scales, field_own)) in starts.into_iter().enumerate() {
            if i > 0 && fit.control.interrupted() {
                break;
            }
            let problem = fit.problem(&fields, &start, Some(Levels::Free), octaves);
            let (x, summary) = fit.solve(&label, &problem)?;
            // With no stroke on the object only the photographs' field determined anything.
            let better = match runs.get(kept) {
                None => true,
                Some(_) if fit.observations.directions.is_empty() => field_own,
                Some((best, ..)) => summary.end_cost < (1.0 - SECOND_START_GAIN) * best.end_cost,
            };
            if better {
                kept = runs.len();
            }
            runs.push((summary, problem.set_at(&x), field_scales));
        }
        state.direction_ends.clear();
        for (i, (mut summary, end, field_scales)) in runs.into_iter().enumerate() {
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
        state.free = fields;
        Ok(state)
    }
}
