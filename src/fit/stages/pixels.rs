//! **Pixels**: the geometry of the last geometric stage again, from the strokes and the
//! photographs' pixels together. Every colour sample is three residuals, the model's
//! linear colour `f · ((1 − v) C1 + v C2)` less the observed one, over three times the
//! palette fit's robust RMS, with the stage's loss; the palette is held at its closed-form
//! solution for the geometry so far ([`crate::fit::colours::solve_colours`]) and solved
//! again between rounds, until a round lowers the cost by less than
//! [`PIXEL_ROUND_TOLERANCE`] or [`PIXEL_ROUNDS`] have run. A round ends when an iteration
//! lowers its cost by less than [`PIXEL_COST_TOLERANCE`] ([`TURBULENT_PIXEL_COST_TOLERANCE`]
//! where the set is turbulent; the solver's `tolerance` where that is larger).
//!
//! It comes after the crests, which put the geometry within the pixels' basin (a sine's
//! pixels have minima at every whole period, and no coarse image level widens them), and
//! before the observability, which the pixels sharpen. Turbulent sets run one round: the
//! pixels see the noise, which the strokes barely do (the roll about each vein normal,
//! and the scale the noise is drawn at, which the scales along the veins follow), but
//! each iteration costs the noise's derivatives at every pixel, and a second round's
//! palette moves the geometry little.

use crate::error::Result;
use crate::project::FitField;
use crate::tcf::{ControlSet, Tcf};

use super::{FitState, Stage};
use crate::fit::colours::{ColourFit, ColourSample, linear_palette, solve_colours};
use crate::fit::context::FitContext;
use crate::fit::problem::{BlockPool, GeometricProblem, Photometric};
use crate::fit::sparse::NormalPlan;
use crate::fit::weights::WeightTable;
use crate::texture::PatternParams;

/// Rounds of the pixel stage at most: geometry with the palette held, then the palette.
const PIXEL_ROUNDS: usize = 3;

/// Rounds of the pixel stage at most where the set is turbulent.
const TURBULENT_PIXEL_ROUNDS: usize = 1;

/// Where the set is turbulent, the pixel stage ends when an iteration lowers its cost by
/// less than this share: each costs the noise's derivatives at every pixel, and on the
/// hard round trips the iterations past it (up to 20 on a drum) moved the axes by 0.01°
/// at most but on one seed of fifteen (0.55° to 0.79°, within its goal).
const TURBULENT_PIXEL_COST_TOLERANCE: f64 = 1e-3;

/// Where the set is plain, each round ends when an iteration lowers its cost by less
/// than this share: the next round's palette and scale move the geometry further than the
/// iterations past it. On the 1 000-point round trip of `scripts/fit_scaling.py` the first
/// round's last 50 of 100 iterations lowered its cost by 0.15 %, and the second's last 71
/// of 87 by 3.5 %, most of it in one step where a few points changed minimum; ending the
/// rounds here took the pixel stage from 70 s to 28 s, the median axis error from 0.358°
/// to 0.371° and the points more than 20° off from 40 to 42.
const PIXEL_COST_TOLERANCE: f64 = 1e-4;

/// The pixel stage ends when a round lowers its cost by less than this share.
const PIXEL_ROUND_TOLERANCE: f64 = 1e-3;

/// Scale of the pixel residuals in units of the palette fit's robust RMS.
const PIXEL_SCALE_RMS: f64 = 3.0;

/// A palette, linear: every control point's colour1, and every one's colour2.
pub type Palette = (Vec<[f64; 3]>, Vec<[f64; 3]>);

/// The pixels of the pixel stage, their weights, and the scale and palette of its last
/// round.
pub struct PixelSamples {
    /// The pixels.
    pub samples: Vec<ColourSample>,
    /// The control points' weights at their surface points.
    table: WeightTable,
    /// Scale of a pixel's colour residual, linear units.
    scale: f64,
    /// The palette of the last round, linear.
    pub palette: Palette,
}

impl PixelSamples {
    /// The photographs' pixels at the fit's colour stride, weighted by `set`'s control
    /// points (whose positions the pixel stage does not move from these weights), and
    /// their palette and scale for `set`'s geometry.
    pub fn gather(fit: &FitContext<'_>, set: &ControlSet) -> Result<Self> {
        let samples = fit.colour_samples()?.to_vec();
        let positions: Vec<glam::DVec3> = samples.iter().map(|s| s.position).collect();
        let mut data = PixelSamples {
            table: fit.weighting(set).table(&positions),
            samples,
            scale: 0.0,
            palette: (Vec::new(), Vec::new()),
        };
        data.solve_palette(fit, set);
        Ok(data)
    }

    /// The palette of `set`'s geometry in closed form, and the residuals' scale from its
    /// fit: three times the colours' robust RMS, so that the loss bends only for pixels
    /// the model does not explain (highlights, stains, occluders).
    pub fn solve_palette(&mut self, fit: &FitContext<'_>, set: &ControlSet) {
        if self.samples.is_empty() {
            return;
        }
        let palette = closed_form_palette(fit, &self.samples, set, fit.project().pattern);
        self.scale = (PIXEL_SCALE_RMS * palette.rms).max(1e-4);
        self.palette = (palette.colour1, palette.colour2);
    }

    /// `problem` with these pixels as residuals too, with weight `weight` against the
    /// strokes and the palette `palette` (linear) held.
    pub fn attach<'a>(
        &'a self,
        mut problem: GeometricProblem<'a>,
        palette: Palette,
        weight: f64,
    ) -> GeometricProblem<'a> {
        problem.photometric = Some(Photometric {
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

/// The palette of `set`'s geometry drawn with `pattern` that fits the pixels `samples`
/// best, in closed form.
pub fn closed_form_palette(
    fit: &FitContext<'_>,
    samples: &[ColourSample],
    set: &ControlSet,
    pattern: PatternParams,
) -> ColourFit {
    solve_colours(
        &Tcf::new(set, pattern),
        &fit.weighting(set),
        samples,
        &linear_palette(set, 1),
        &linear_palette(set, 2),
        fit.has(FitField::Colour1),
        fit.has(FitField::Colour2),
    )
}

/// RMS of the pixels `samples` (linear units) against `set` drawn at `octaves` of
/// turbulence, with the palette that fits them best in closed form: how well a geometry
/// explains the photographs whatever its colours (infinite where there are no pixels).
pub fn pixels_rms(
    fit: &FitContext<'_>,
    samples: &[ColourSample],
    set: &ControlSet,
    octaves: u32,
) -> f64 {
    if samples.is_empty() {
        return f64::INFINITY;
    }
    closed_form_palette(fit, samples, set, fit.pattern(octaves)).rms
}

/// The pixel stage's rounds.
pub struct PixelRounds;

impl Stage for PixelRounds {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let solver = fit.solver();
        let mut data = PixelSamples::gather(fit, &state.set)?;
        let (rounds, cost_tolerance) = if fit.turbulence_on {
            (TURBULENT_PIXEL_ROUNDS, TURBULENT_PIXEL_COST_TOLERANCE)
        } else {
            (PIXEL_ROUNDS, PIXEL_COST_TOLERANCE)
        };
        // The plan of the normal equations and the residual blocks' vectors, handed from
        // round to round: the rounds' residuals see the same parameters, only the
        // palette and scale change (where positions are fitted, the weights' points move
        // with them, and each round plans its own).
        let mut carried: Option<(NormalPlan, BlockPool)> = None;
        for round in 1..=rounds {
            if data.samples.is_empty() || fit.control.interrupted() {
                break;
            }
            if round > 1 {
                data.solve_palette(fit, &state.set);
            }
            let mut problem = data.attach(
                fit.problem(
                    &state.free,
                    &state.set,
                    Some(solver.levels),
                    fit.full_octaves(),
                ),
                data.palette.clone(),
                solver.photometric_weight,
            );
            if let Some((plan, pool)) = carried.take() {
                problem.normal_plan = plan.into();
                problem.block_pool = pool;
            }
            let (x, summary) =
                fit.solve_within(&format!("pixels {round}"), &problem, cost_tolerance)?;
            state.set = problem.set_at(&x);
            if !problem.layout.moves_positions() {
                carried = problem
                    .normal_plan
                    .take()
                    .map(|plan| (plan, std::mem::take(&mut problem.block_pool)));
            }
            let settled =
                summary.start_cost - summary.end_cost <= PIXEL_ROUND_TOLERANCE * summary.start_cost;
            state.log.push(summary);
            if settled {
                break;
            }
        }
        state.colour_samples = data.samples.len();
        state.pixels = Some(data);
        Ok(state)
    }
}
