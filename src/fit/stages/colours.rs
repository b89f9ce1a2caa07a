//! **Colours**: every control point's palette colours in closed form from the
//! photographs' pixels, the geometry held as fitted ([`crate::fit::colours`]: linear least
//! squares of `f · ((1 − v) Σ w_i c1_i + v Σ w_i c2_i)`, one Cholesky for the three
//! channels, reweighted by Huber weights), with their standard deviations in sRGB.
//!
//! Comes last: the colours are linear once the geometry is fixed, and the geometry does
//! not depend on them (the pixel stage held its own palette, solved the same way).

use std::time::Instant;

use crate::colour::rgb_linear_to_srgb;
use crate::error::Result;
use crate::project::FitField;
use rayon::prelude::*;

use crate::tcf::{Scratch, Tcf};

use super::{FitState, Stage};
use crate::fit::colours::{ColourSample, linear_palette, solve_colours, srgb_sigma};
use crate::fit::context::FitContext;
use crate::fit::stages::pixels::closed_form_palette;
use crate::fit::summary::{StageSummary, Unobservable};
use crate::fit::verdict::{ColourExplained, RegionColour};

/// The palette's closed-form fit.
pub struct Colours;

impl Stage for Colours {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let clock = Instant::now();
        let (fit1, fit2) = (fit.has(FitField::Colour1), fit.has(FitField::Colour2));
        // The pixels the pixel stage compared, if it ran.
        let samples = match state.pixels.take() {
            Some(data) => data.samples,
            None => fit.colour_samples()?.to_vec(),
        };
        let set = &mut state.set;
        let tcf = Tcf::new(set, fit.project().pattern);
        let (start1, start2) = (linear_palette(set, 1), linear_palette(set, 2));
        let solved = solve_colours(
            &tcf,
            &fit.weighting(set),
            &samples,
            &start1,
            &start2,
            fit1,
            fit2,
        );
        let uncertainty = &mut state.uncertainty;
        for (j, p) in set.control_points.iter_mut().enumerate() {
            p.colour1 = rgb_linear_to_srgb(solved.colour1[j]);
            p.colour2 = rgb_linear_to_srgb(solved.colour2[j]);
            let to_srgb = |linear: [f64; 3], sigma: Option<f64>| {
                linear.map(|v| sigma.map(|s| srgb_sigma(v, s)))
            };
            let fitted = [
                (
                    fit1,
                    FitField::Colour1,
                    solved.colour1[j],
                    solved.colour1_sigma[j],
                ),
                (
                    fit2,
                    FitField::Colour2,
                    solved.colour2[j],
                    solved.colour2_sigma[j],
                ),
            ];
            for (fitted, field, colour, sigma) in fitted {
                if !fitted {
                    continue;
                }
                let u = &mut uncertainty.per_point[j];
                let value = Some(to_srgb(colour, sigma));
                match field {
                    FitField::Colour1 => u.colour1 = value,
                    _ => u.colour2 = value,
                }
                if sigma.is_none() {
                    uncertainty
                        .unobservable
                        .extend((0..3).map(|component| Unobservable {
                            control_point: j,
                            field,
                            component,
                        }));
                }
            }
        }
        state.colour_explained = Some(colour_explained(
            &Tcf::new(set, fit.project().pattern),
            &samples,
        ));
        state.colour_rms = Some(solved.rms);
        state.colour_samples = solved.samples;
        state.log.push(StageSummary {
            name: "colours".into(),
            parameters: set.control_points.len() * 3 * (usize::from(fit1) + usize::from(fit2)),
            residuals: 3 * solved.samples,
            iterations: 4,
            start_cost: 0.0,
            end_cost: 0.5 * 3.0 * solved.samples as f64 * solved.rms * solved.rms,
            termination: None,
            cost_history: Vec::new(),
            seconds: clock.elapsed().as_secs_f64(),
            profile: None,
        });
        Ok(state)
    }
}

/// The verdict's colours where the palette is not fitted but the pixel stage compared
/// the photographs: its pixels against the fitted geometry drawn with the palette that
/// fits them best in closed form (the one the pixel stage held), so that veins which miss
/// the photographs' are named whatever colours the start had. `None` where no pixel was
/// compared.
pub fn geometry_against_pixels(fit: &FitContext<'_>, state: &FitState) -> Option<ColourExplained> {
    let samples = &state.pixels.as_ref()?.samples;
    if samples.is_empty() {
        return None;
    }
    let pattern = fit.project().pattern;
    let palette = closed_form_palette(fit, samples, &state.set, pattern);
    let mut set = state.set.clone();
    for (j, p) in set.control_points.iter_mut().enumerate() {
        p.colour1 = rgb_linear_to_srgb(palette.colour1[j]);
        p.colour2 = rgb_linear_to_srgb(palette.colour2[j]);
    }
    Some(colour_explained(&Tcf::new(&set, pattern), samples))
}

/// The pixels `samples` against the fitted set `tcf`: the residuals `observed − f ·
/// colour(P)` (f the sample's shading) and the share of the observed colours' variance
/// they leave, every channel about its own mean, over all of them and over each control
/// point's region (the pixels where it weighs most). With no variance to explain (one flat
/// colour, or no pixels) the texture explains all of it.
fn colour_explained(tcf: &Tcf, samples: &[ColourSample]) -> ColourExplained {
    // Per pixel in parallel, summed in order: the same bits on any number of threads.
    let per_pixel: Vec<(usize, f64)> = samples
        .par_iter()
        .map_init(Scratch::default, |scratch, s| {
            let model = tcf.evaluate(s.position, scratch).colour;
            let residual = (0..3)
                .map(|c| (s.observed[c] - s.shading * model[c]).powi(2))
                .sum::<f64>();
            let weights = tcf.weights(s.position, scratch);
            let dominant = (0..weights.len())
                .max_by(|&a, &b| weights[a].total_cmp(&weights[b]))
                .unwrap_or(0);
            (dominant, residual)
        })
        .collect();
    let whole = Explained::of(samples.iter().zip(&per_pixel).map(|(s, (_, r))| (s, *r)));
    // Per region in one pass: the count, the residuals, and the colours' sums and sums of
    // squares (colours in [0, 1]: the variance from them loses ~1e-11 at 500 000 pixels).
    let mut sums = vec![(0usize, 0.0, [0.0; 3], [0.0; 3]); tcf.len()];
    for (s, &(j, r)) in samples.iter().zip(&per_pixel) {
        let (n, residual, sum, squares) = &mut sums[j];
        *n += 1;
        *residual += r;
        for c in 0..3 {
            sum[c] += s.observed[c];
            squares[c] += s.observed[c] * s.observed[c];
        }
    }
    let per_pixel_total = whole.total / whole.pixels.max(1) as f64;
    let regions = sums
        .iter()
        .enumerate()
        .map(|(j, &(n, residual, sum, squares))| {
            let total: f64 = (0..3)
                .map(|c| (squares[c] - sum[c] * sum[c] / n.max(1) as f64).max(0.0))
                .sum();
            let region = Explained {
                pixels: n,
                residual,
                total,
            };
            RegionColour {
                control_point: j,
                pixels: n,
                variance_explained: region.share(),
                relative_variance: if per_pixel_total > 0.0 && n > 0 {
                    total / n as f64 / per_pixel_total
                } else {
                    0.0
                },
            }
        })
        .collect();
    ColourExplained {
        rms: (whole.residual / (3.0 * whole.pixels.max(1) as f64)).sqrt(),
        variance_explained: whole.share(),
        pixels: samples.len(),
        regions,
    }
}

/// Sums of squares over some pixels: the residuals' and the observed colours' about
/// their own mean (per channel).
struct Explained {
    pixels: usize,
    residual: f64,
    total: f64,
}

impl Explained {
    /// Over `(sample, squared residual summed over the channels)` pairs, in order.
    fn of<'a>(pixels: impl Iterator<Item = (&'a ColourSample, f64)> + Clone) -> Self {
        let n = pixels.clone().count();
        let mean: [f64; 3] = std::array::from_fn(|c| {
            pixels.clone().map(|(s, _)| s.observed[c]).sum::<f64>() / n.max(1) as f64
        });
        let total = pixels
            .clone()
            .map(|(s, _)| {
                (0..3)
                    .map(|c| (s.observed[c] - mean[c]).powi(2))
                    .sum::<f64>()
            })
            .sum();
        Self {
            pixels: n,
            residual: pixels.map(|(_, r)| r).sum(),
            total,
        }
    }

    /// The share of the variance explained, `1 − residual / total` (1 where there is no
    /// variance to explain).
    fn share(&self) -> f64 {
        if self.total > 0.0 {
            1.0 - self.residual / self.total
        } else {
            1.0
        }
    }
}
