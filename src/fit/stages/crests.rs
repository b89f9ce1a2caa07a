//! **Crests**: every geometric field `fit` lists (rotation, scale, offset, turbulence and,
//! at the finest level, position) from the direction residuals and the level residuals at
//! the crest nearest each stroke (`solver.levels` `"crest"`, SPEC §4's φ ≡ ¼ for sine and
//! marble), which see the vein spacing and placement; or at each stroke's own level
//! (`"free"`), named `levels`.
//!
//! Comes last at each level of the turbulence schedule: the nearest-crest rule is periodic
//! in the scale, so it needs the directions and the periods before it to start within a
//! fraction of a period of the truth.

use crate::error::Result;
use crate::project::Levels;

use super::{FitState, Stage};
use crate::fit::context::{FitContext, Octave};

/// The crests stage at one level of the turbulence schedule.
pub struct Crests {
    /// The level.
    pub octave: Octave,
}

impl Stage for Crests {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let levels = fit.solver().levels;
        let fields = self.octave.usable(&fit.geometric_fields());
        let name = match levels {
            Levels::Crest => "crests",
            Levels::Free => "levels",
        };
        let name = format!("{name}{}", self.octave.suffix());
        // Run already, from this start on this problem, by the periods stage.
        if let Some((set, mut summary)) = state.crests.take() {
            summary.name = name;
            state.set = set;
            state.free = fields;
            state.log.push(summary);
            return Ok(state);
        }
        let problem = fit.problem(&fields, &state.set, Some(levels), self.octave.octaves);
        let (x, summary) = fit.solve(&name, &problem)?;
        state.set = problem.set_at(&x);
        state.free = fields;
        state.log.push(summary);
        Ok(state)
    }
}
