//! **Photographs**: the whole blended model fitted to the photographs' own field of vein
//! directions and spacings ([`crate::fit::field`]), measured wherever the object shows
//! texture, stroke or not.
//!
//! The field's directions are direction samples like the strokes' (one stroke of one
//! sample each), so the start and the directions stage run on them as they run on strokes:
//! vein normals from their scatter, robust axes and a lattice, the half-turn search, then
//! every point's rotation at once on the exact model. The field covers every face the
//! photographs see, oblique ones too, so it shows the normal's tilt out of a flat face that
//! a face's strokes alone cannot. Then the scales, all points at once: at each sample the
//! model's phase gradient in the image at the current scales, against the measured
//! frequency, says the scale `s(P) = Σ wⱼ(P) sⱼ` the sample needs; the `sⱼ` are the linear
//! least-squares solution of those, relative, with Huber weights. Neither residual wraps,
//! so both converge from the default start.
//!
//! It comes first: its set is the third start of the directions stage, and its scales are
//! every start's, since the strokes' direction cost depends on the scale wherever
//! neighbouring points blend.

use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::error::Result;
use crate::project::FitField;
use crate::tcf::{ControlSet, Scratch, Tcf};

use super::{Directions, FitState, Stage, Start};
use crate::fit::context::FitContext;
use crate::fit::field::{self, PhotoField};
use crate::fit::observations::Observations;
use crate::fit::summary::StageSummary;

/// Field samples the photographs need for the stage to fit anything.
pub const MIN_FIELD_SAMPLES: usize = 20;

/// Reweighting passes of the scales' fit.
const SCALE_PASSES: usize = 5;

/// Huber scale of the scales' relative residuals, in robust standard deviations.
const SCALE_HUBER: f64 = 2.0;

/// A point whose summed weight over the samples is below this share of the largest keeps
/// its scale.
const UNSEEN_SCALE_SUPPORT: f64 = 1e-3;

/// The photographs' field and the set fitted to it.
pub struct PhotographField;

impl Stage for PhotographField {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let clock = Instant::now();
        let measured = field::measure(fit.dataset)?;
        let count = measured.samples.len();
        state.field_samples = count;
        state.log.push(StageSummary::without_iterations(
            "photographs: measured",
            0,
            count,
            clock.elapsed().as_secs_f64(),
        ));
        if count < MIN_FIELD_SAMPLES {
            return Ok(state);
        }
        let PhotoField {
            samples,
            frequencies,
            stride_px,
        } = measured;
        let observations =
            Observations::of_directions(samples, &fit.weighting(&state.set), stride_px);
        let on_field = fit.with_observations(observations);
        let inner = Start.run(&on_field, FitState::new(state.set.clone()))?;
        let inner = Directions {
            octave: on_field.octave(0),
        }
        .run(&on_field, inner)?;
        let mut set = inner.set;
        for mut summary in inner.log.stages {
            summary.name = format!("photographs: {}", summary.name);
            state.log.push(summary);
        }
        if fit.has(FitField::Scale) {
            let scales_clock = Instant::now();
            state.field_scaled = fit_scales(&on_field.observations, &frequencies, &mut set, fit);
            state.log.push(StageSummary {
                iterations: SCALE_PASSES as u64,
                ..StageSummary::without_iterations(
                    "photographs: scales",
                    set.control_points.len(),
                    count,
                    scales_clock.elapsed().as_secs_f64(),
                )
            });
        }
        state.field_start = Some(set);
        Ok(state)
    }
}

/// Every control point's scale across the veins from the field's frequencies (cycles per
/// pixel) at its samples, the scales along the veins kept in proportion; points the
/// samples do not weigh on keep theirs. Whether any scale was set.
fn fit_scales(
    observations: &Observations,
    frequencies: &[Option<f64>],
    set: &mut ControlSet,
    fit: &FitContext<'_>,
) -> bool {
    let n = set.control_points.len();
    // The plain veins' phase (no turbulence): its gradient is the vein normal over the
    // scale, which turbulence's noise, itself scaled, would swamp at a wrong scale.
    let tcf = Tcf::new(set, fit.pattern(0));
    // Per sample, the scale across the veins it needs: the interpolated one times the
    // model's image frequency there over the measured.
    let needed: Vec<Option<f64>> = observations
        .directions
        .par_iter()
        .zip(frequencies)
        .map_init(Scratch::default, |scratch, (sample, measured)| {
            let measured = (*measured)?;
            let (attributes, _) = tcf.attributes_with_gradient(sample.position, scratch);
            let gradient = tcf
                .evaluate_with_gradient(sample.position, scratch)
                .phase_gradient;
            let rows = sample.image_gradient_rows;
            let image = glam::DVec2::new(rows[0].dot(gradient), rows[1].dot(gradient)).length();
            let scale = attributes.frame().scale.x * image / measured;
            (scale.is_finite() && scale > 0.0).then_some(scale)
        })
        .collect();
    let table = &observations.direction_weights;
    let mut support = vec![0.0; n];
    for (i, m) in needed.iter().enumerate() {
        if m.is_some() {
            let (points, w, _) = table.row(i);
            for (&j, w) in points.iter().zip(w) {
                support[j as usize] += w;
            }
        }
    }
    let most = support.iter().copied().fold(0.0, f64::max);
    if most.is_nan() || most <= 0.0 {
        return false;
    }
    let seen: Vec<bool> = support
        .iter()
        .map(|s| *s > UNSEEN_SCALE_SUPPORT * most)
        .collect();
    let current: Vec<f64> = set.control_points.iter().map(|p| p.scale[0]).collect();
    let mut robust = vec![1.0; needed.len()];
    let mut solution = current.clone();
    for _ in 0..SCALE_PASSES {
        // Σ_i h_i (w_i·s / m_i − 1)²: relative residuals, so a fine period counts as a
        // coarse one. Unseen points are held by a ridge towards their scale.
        let mut a = DMatrix::<f64>::zeros(n, n);
        let mut b = DVector::<f64>::zeros(n);
        for (i, m) in needed.iter().enumerate() {
            let Some(m) = m else { continue };
            let (points, w, _) = table.row(i);
            let h = robust[i] / (m * m);
            for (&ja, wa) in points.iter().zip(w) {
                b[ja as usize] += h * wa * m;
                for (&jb, wb) in points.iter().zip(w) {
                    a[(ja as usize, jb as usize)] += h * wa * wb;
                }
            }
        }
        let trace = (0..n)
            .map(|j| a[(j, j)])
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        for j in 0..n {
            let ridge = if seen[j] { 1e-9 } else { 1.0 } * trace / n as f64;
            a[(j, j)] += ridge / (current[j] * current[j]);
            b[j] += ridge / current[j];
        }
        let Some(cholesky) = a.cholesky() else {
            return false;
        };
        let s = cholesky.solve(&b);
        if s.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return false;
        }
        solution = s.iter().copied().collect();
        // Huber weights of the relative residuals, at SCALE_HUBER robust deviations.
        let residuals: Vec<f64> = needed
            .iter()
            .enumerate()
            .map(|(i, m)| {
                m.map_or(0.0, |m| {
                    let (points, w, _) = table.row(i);
                    let model: f64 = points
                        .iter()
                        .zip(w)
                        .map(|(&j, w)| w * solution[j as usize])
                        .sum();
                    model / m - 1.0
                })
            })
            .collect();
        let mut sorted: Vec<f64> = residuals.iter().map(|r| r.abs()).collect();
        sorted.sort_by(f64::total_cmp);
        let mad = sorted[sorted.len() / 2].max(1e-6);
        let limit = SCALE_HUBER * mad / 0.6745;
        robust = residuals
            .iter()
            .map(|r| {
                if r.abs() <= limit {
                    1.0
                } else {
                    limit / r.abs()
                }
            })
            .collect();
    }
    for (j, p) in set.control_points.iter_mut().enumerate() {
        if seen[j] {
            p.set_scale_across(solution[j]);
        }
    }
    true
}
