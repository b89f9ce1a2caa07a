//! **Crests**: every geometric field `fit` lists (rotation, scale, offset, turbulence and,
//! at the finest level, position) from the direction residuals and the level residuals at
//! the crest nearest each stroke (`solver.levels` `"crest"`, SPEC §4's φ ≡ ¼ for sine and
//! marble), which see the vein spacing and placement; or at each stroke's own level
//! (`"free"`), named `levels`.
//!
//! Comes last at each level of the turbulence schedule: the nearest-crest rule is periodic
//! in the scale, so it needs the directions and the periods before it to start within a
//! fraction of a period of the truth. Where the photographs' pixels refine the geometry
//! after it (`solver.photometric_weight` above 0, and pixels on the object), it ends when
//! an iteration lowers its cost by less than [`REFINED_COST_TOLERANCE`], and so do the
//! crests the periods stage prices ends on and hands on to this stage ([`cost_tolerance`]):
//! a cost within a fraction of a per cent of the converged one does not blur the 5 % and
//! 1 % margins those comparisons ask for.

use crate::error::Result;
use crate::project::Levels;

use super::{FitState, Stage};
use crate::fit::context::{FitContext, Octave};

/// Where the pixel stage refines the crests' geometry, the crests end when an iteration
/// lowers their cost by less than this share (the solver's `tolerance` where that is
/// larger). On the 1 000-point round trip of `scripts/fit_scaling.py` they then end at
/// iteration 22 instead of the cap of 100, at a cost 0.5 % above the cap's, in 2.7 s
/// instead of 12 s; after the pixels the median axis error is 0.347°, against 0.371° from
/// crests run to the cap. On the hard round trips (`scripts/hard_round_trips.py --seeds 5`)
/// the periods' pricing crests ending so left every scene meeting its goal on the same
/// seeds, with and without the photographs' field, and the 25 fits with it took 131 s
/// instead of 156 s.
const REFINED_COST_TOLERANCE: f64 = 1e-5;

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
        let (x, summary) = fit.solve_within(&name, &problem, cost_tolerance(fit)?)?;
        state.set = problem.set_at(&x);
        state.free = fields;
        state.log.push(summary);
        Ok(state)
    }
}

/// The share of their cost below which an iteration's gain ends the crests, here and where
/// the periods stage prices ends on them: [`REFINED_COST_TOLERANCE`] where the pixel stage
/// refines the geometry after them (`solver.photometric_weight` above 0, and pixels on
/// the object), else 0 (the solver's `tolerance` rules).
pub(super) fn cost_tolerance(fit: &FitContext<'_>) -> Result<f64> {
    let refined = fit.solver().photometric_weight > 0.0 && !fit.colour_samples()?.is_empty();
    Ok(if refined { REFINED_COST_TOLERANCE } else { 0.0 })
}
