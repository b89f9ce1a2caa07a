//! **Rolls and signs**: for turbulent sets, at the first level of the schedule with
//! turbulence octaves, each seen control point's roll about its vein normal and the
//! normal's sign, searched over whole eighths of a turn on the strokes' residuals and,
//! where the pixels are fitted (`photometric_weight` > 0), the photographs' pixels.
//!
//! The plain veins (no octaves) do not see the roll about the normal nor the normal's
//! sign, but turbulence's noise does, and its fine octaves change with the slightest turn,
//! so a local step cannot find them: the search comes before the crests stage of the first
//! level with octaves, from the geometry the plain veins gave.

use nalgebra::DVector;

use crate::error::Result;
use crate::project::FitField;

use super::start::TURN_GAIN;
use super::{FitState, PixelSamples, Stage};
use crate::fit::context::{FitContext, Octave};
use crate::fit::lm::NormalEquations;
use crate::fit::problem::GeometricProblem;

/// The roll and sign search at one level of the turbulence schedule.
pub struct RollsAndSigns {
    /// The level.
    pub octave: Octave,
}

impl Stage for RollsAndSigns {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let solver = fit.solver();
        let problem = fit.problem(
            &[FitField::Rotation],
            &state.set,
            Some(solver.levels),
            self.octave.octaves,
        );
        if solver.photometric_weight <= 0.0 {
            state.set = problem.set_at(&search_roll_and_sign(&problem, &state.seen));
            return Ok(state);
        }
        // The pixels see the noise over the whole object, the strokes only along a few
        // veins: both price every roll, the palette in closed form for the plain veins.
        let pixels = PixelSamples::gather(fit, &state.set)?;
        let problem = pixels.attach(problem, pixels.palette.clone(), solver.photometric_weight);
        state.set = problem.set_at(&search_roll_and_sign(&problem, &state.seen));
        Ok(state)
    }
}

/// Rolls tried about each vein normal, degrees.
const ROLLS: [f64; 8] = [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0];

/// For turbulent textures: for each seen control point (one sweep), the roll about its
/// vein normal (`rx` + [`ROLLS`]) and the normal's sign with the lowest cost.
fn search_roll_and_sign(problem: &GeometricProblem, seen: &[bool]) -> DVector<f64> {
    let mut x = problem.start.clone();
    let per_point = problem.layout.per_point();
    let cost = |x: &DVector<f64>| NormalEquations::cost(problem, x).unwrap_or(f64::INFINITY);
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
