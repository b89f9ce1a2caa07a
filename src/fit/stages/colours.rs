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
use crate::fit::summary::{StageSummary, Unobservable};
use crate::fit::verdict::{ColourExplained, MIN_REGION_PIXELS, RegionColour};
use crate::tcf::ControlSet;
use glam::DVec3;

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
            &positions(set),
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
/// the photographs: its pixels against the fitted set as it is written, its colours the
/// ones the pixel stage held, so that veins which miss the photographs' are named. (Both
/// colours of every point solved for the pixels instead would make up for much of a
/// wrong geometry: at 1 000 control points they named 15 points where the set's own
/// colours name 156.) `None` where no pixel was compared.
pub fn geometry_against_pixels(fit: &FitContext<'_>, state: &FitState) -> Option<ColourExplained> {
    let samples = &state.pixels.as_ref()?.samples;
    if samples.is_empty() {
        return None;
    }
    let set = &state.set;
    Some(colour_explained(
        &Tcf::new(set, fit.project().pattern),
        &positions(set),
        samples,
    ))
}

/// The control points' positions.
fn positions(set: &ControlSet) -> Vec<DVec3> {
    set.control_points
        .iter()
        .map(|p| DVec3::from_array(p.position))
        .collect()
}

/// The pixels `samples` against the fitted set `tcf` (its control points at `positions`):
/// the residuals `observed − f · colour(P)` (f the sample's shading) and the share of the
/// observed colours' variance they leave, every channel about its own mean, over all of
/// them and around each control point: over the pixels where it weighs most, with those
/// of its nearest neighbours added, nearest first, while they are fewer than
/// [`MIN_REGION_PIXELS`] (at hundreds of control points each has too few of its own; a
/// point with none is left with none, and so not judged). With
/// no variance to explain (one flat colour, or no pixels) the texture explains all of it.
fn colour_explained(tcf: &Tcf, positions: &[DVec3], samples: &[ColourSample]) -> ColourExplained {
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
    // Per point's own pixels in one pass: the count, the residuals, and the colours' sums
    // and sums of squares (colours in [0, 1]: the variance from them loses ~1e-11 at
    // 500 000 pixels).
    let mut own = vec![RegionSums::default(); tcf.len()];
    for (s, &(j, r)) in samples.iter().zip(&per_pixel) {
        own[j].add_pixel(s, r);
    }
    let per_pixel_total = whole.total / whole.pixels.max(1) as f64;
    let regions = (0..own.len())
        .into_par_iter()
        .map(|j| {
            let mut region = own[j];
            let mut points = 1;
            // A point with no pixel of its own is not judged: the photographs do not see
            // where it weighs most.
            if (1..MIN_REGION_PIXELS).contains(&region.pixels) {
                let distance = |k: usize| positions[k].distance_squared(positions[j]);
                let mut nearest: Vec<usize> = (0..own.len()).filter(|&k| k != j).collect();
                nearest.sort_by(|&a, &b| distance(a).total_cmp(&distance(b)));
                for k in nearest {
                    if region.pixels >= MIN_REGION_PIXELS {
                        break;
                    }
                    region.add(&own[k]);
                    points += 1;
                }
            }
            let n = region.pixels;
            let total: f64 = (0..3)
                .map(|c| {
                    (region.squares[c] - region.sum[c] * region.sum[c] / n.max(1) as f64).max(0.0)
                })
                .sum();
            let explained = Explained {
                pixels: n,
                residual: region.residual,
                total,
            };
            RegionColour {
                control_point: j,
                pixels: n,
                points,
                variance_explained: explained.share(),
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

/// A region's pixels: their count, their squared residuals (summed over the channels), and
/// the observed colours' sums and sums of squares per channel.
#[derive(Debug, Clone, Copy, Default)]
struct RegionSums {
    pixels: usize,
    residual: f64,
    sum: [f64; 3],
    squares: [f64; 3],
}

impl RegionSums {
    fn add_pixel(&mut self, s: &ColourSample, residual: f64) {
        self.pixels += 1;
        self.residual += residual;
        for c in 0..3 {
            self.sum[c] += s.observed[c];
            self.squares[c] += s.observed[c] * s.observed[c];
        }
    }

    fn add(&mut self, other: &RegionSums) {
        self.pixels += other.pixels;
        self.residual += other.residual;
        for c in 0..3 {
            self.sum[c] += other.sum[c];
            self.squares[c] += other.squares[c];
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::verdict::MIN_COLOUR_VARIANCE_EXPLAINED;
    use crate::texture::PatternParams;
    use glam::DVec2;
    use std::path::Path;

    /// Twelve sine control points along x, 0.1 apart, the vein normal of point j turned
    /// `turn(j)` degrees about z.
    fn line(turn: impl Fn(usize) -> f64) -> ControlSet {
        let points: Vec<String> = (0..12)
            .map(|j| {
                format!(
                    r##"{{"position": [{}, 0, 0], "texture": "sine", "rotation": [0, 0, {}],
                    "scale": [0.03, 0.03, 0.03], "colour1": "#f0ece4", "colour2": "#4a4038"}}"##,
                    0.1 * j as f64,
                    turn(j)
                )
            })
            .collect();
        let json = format!(
            r#"{{"version": 1, "order": 2, "radius": 0.1, "control_points": [{}]}}"#,
            points.join(",")
        );
        ControlSet::from_json(&json, Path::new("c.json")).unwrap()
    }

    #[test]
    fn regions_with_too_few_pixels_are_judged_with_their_nearest() {
        let fitted = line(|_| 30.0);
        let tcf = Tcf::new(&fitted, PatternParams::default());
        let other = Tcf::new(&line(|_| 90.0), PatternParams::default());
        let mut scratch = Scratch::default();
        // 60 pixels around each point: too few to judge one alone. Between points 4 and
        // 6 the photographs show veins turned 60° from the fitted ones.
        let mut samples = |patch: bool| -> Vec<ColourSample> {
            (0..720)
                .map(|i| {
                    let x = -0.05 + 1.2 * i as f64 / 720.0;
                    let y = ((i * 7919) % 101) as f64 / 101.0 * 0.06 - 0.03;
                    let position = DVec3::new(x, y, 0.0);
                    let drawn = if patch && (0.4..0.6).contains(&x) {
                        &other
                    } else {
                        &tcf
                    };
                    ColourSample {
                        photo: 0,
                        pixel: DVec2::ZERO,
                        position,
                        shading: 1.0,
                        observed: drawn.evaluate(position, &mut scratch).colour,
                    }
                })
                .collect()
        };
        let right = colour_explained(&tcf, &positions(&fitted), &samples(false));
        for r in &right.regions {
            assert!(r.judged() && r.points == 4, "{r:?}");
            assert!(r.variance_explained > 1.0 - 1e-9, "{r:?}");
        }
        let patched = colour_explained(&tcf, &positions(&fitted), &samples(true));
        assert!(
            patched.variance_explained > MIN_COLOUR_VARIANCE_EXPLAINED,
            "{patched:?}"
        );
        let share = |j: usize| patched.regions[j].variance_explained;
        assert!(
            share(5) < MIN_COLOUR_VARIANCE_EXPLAINED,
            "{:?}",
            patched.regions[5]
        );
        assert!(
            share(0) > 1.0 - 1e-9 && share(11) > 1.0 - 1e-9,
            "{patched:?}"
        );
        // Point 5 with 4 and 6, then 3 (as near as 7, and first in order).
        assert_eq!(
            (patched.regions[5].points, patched.regions[5].pixels),
            (4, 240)
        );
        // A point no pixel sees is not judged, whatever its neighbours show.
        let unseen: Vec<ColourSample> = samples(true)
            .into_iter()
            .filter(|s| (s.position.x - 0.5).abs() > 0.05)
            .collect();
        let judged = colour_explained(&tcf, &positions(&fitted), &unseen);
        assert_eq!(judged.regions[5].pixels, 0);
        assert!(!judged.regions[5].judged() && judged.regions[4].judged());
    }
}
