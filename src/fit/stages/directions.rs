//! **Directions**: the rotations (and turbulence, where there are octaves) from the
//! strokes' direction residuals and their free levels (each stroke's own level profiled
//! out), which do not depend on the scale along the vein normal nor on the offset: a start
//! that knows neither can still turn the veins right.
//!
//! Runs from the start and from the second start; the second's end is kept if its cost is
//! clearly lower. The directions' cost has minima far from the truth, and either start may
//! lie in one; where the directions cannot tell the axes apart, as on a flat face, the
//! costs differ by noise and the scatter's candidates, chosen across the surface, are the
//! better guess. It comes after the start, whose normals it needs within its basin, and
//! before the periods, which read the strokes' spacing along the normals it finds.

use crate::error::Result;
use crate::project::Levels;

use super::{FitState, Stage};
use crate::fit::context::{FitContext, Octave};

/// Share of the directions' cost the fit from the second start must save to be kept.
const SECOND_START_GAIN: f64 = 0.05;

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
        let problem = fit.problem(&fields, &state.set, Some(Levels::Free), octaves);
        let (x, summary) = fit.solve(&name, &problem)?;
        state.set = problem.set_at(&x);
        let mut runs = vec![summary];
        let mut kept = 0;
        if let Some(second) = state.second_start.take()
            && !fit.control.interrupted()
        {
            let other = fit.problem(&fields, &second.set, Some(Levels::Free), octaves);
            let (y, summary) = fit.solve(
                &format!("{name} from the robust axes and a lattice"),
                &other,
            )?;
            if summary.end_cost < (1.0 - SECOND_START_GAIN) * runs[kept].end_cost {
                state.set = other.set_at(&y);
                kept = runs.len();
            }
            runs.push(summary);
        }
        for (i, mut summary) in runs.into_iter().enumerate() {
            if i != kept {
                summary.name.push_str(" (not kept)");
            }
            state.log.push(summary);
        }
        state.free = fields;
        Ok(state)
    }
}
