//! **Periods**: the scale along each vein normal (and the offset, where it is fitted)
//! read off the strokes' spacing in the set's own phase ([`init::initialise_periods`]:
//! the largest coherent period of the strokes' distances along the normal), and the
//! normals' common sign.
//!
//! Directions and free levels cannot tell a vein normal from its opposite, but crests can
//! (the sine turned over puts its crests half a period away): of the set and the set with
//! every seen normal turned over, each with its periods, the one whose crest residuals
//! cost less is kept. Fits nothing by least squares; it comes after the directions, since
//! the spacing is measured along the normals they found, and before the crests, whose
//! nearest-crest rule has a basin of a fraction of a period.

use crate::error::Result;
use crate::project::{FitField, Levels};
use crate::tcf::ControlSet;

use super::{FitState, Stage};
use crate::fit::context::{FitContext, Octave};
use crate::fit::init;
use crate::fit::lm::NormalEquations;

/// The periods and the normals' sign, at one level of the turbulence schedule (the first).
pub struct Periods {
    /// The level.
    pub octave: Octave,
}

impl Stage for Periods {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let octaves = self.octave.octaves;
        let flipped = flip_normals(&state.set, &state.seen);
        let candidates: Vec<ControlSet> = [state.set.clone(), flipped]
            .into_iter()
            .map(|mut candidate| {
                if fit.has(FitField::Scale) {
                    init::initialise_periods(
                        &mut candidate,
                        &fit.observations,
                        fit.pattern(octaves),
                        fit.crest,
                        fit.has(FitField::Offset),
                    );
                }
                candidate
            })
            .collect();
        let fields = self.octave.usable(&fit.geometric_fields());
        let cost = |candidate: &ControlSet| {
            let p = fit.problem(&fields, candidate, Some(Levels::Crest), octaves);
            NormalEquations::cost(&p, &p.start).unwrap_or(f64::INFINITY)
        };
        let costs: Vec<f64> = candidates.iter().map(cost).collect();
        let best = usize::from(costs[1] < costs[0]);
        state.set = candidates[best].clone();
        Ok(state)
    }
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
