//! **Phases** of the control points no stroke sees, for planar textures (sine, marble,
//! stripes), where the scale is fitted. A point's phase on the object is `φ = n · (P − T)
//! / sx` (SPEC §3.3, `n` its vein normal, `T` its offset): where the offset is not fitted
//! the scale alone places the crests, and a point a few periods from `T` moves its crests
//! by a period for a few per cent of scale. Strokes lie on the crests and pin the phase
//! (the crests stage); without them the photographs' field gives the spacing only to a
//! few per cent, which is a quarter of a period on the object, and the pixels' cost, which
//! the pixel stage descends, has a minimum at every whole period.
//!
//! So each unseen point's scale is searched over the values that move its phase at its
//! own position by eighths of a period, up to half a period either way (the scales along
//! the veins moved with it), each priced by the photographs' pixels with the palette
//! solved again in closed form, in sweeps until none changes.
//!
//! Where no stroke sees any point of a sine set, which of the two colours is the vein is
//! then not determined: `v(−φ) = 1 − v(φ)`, so the normals turned over with the colours
//! exchanged is the same texture. The order marble shows is taken: the veins (`colour2`,
//! at the crests) darker than the ground (`colour1`) by linear luminance over all points,
//! every point turned over by `ry + 180°` where they came out the other way (the blended
//! normal turns over everywhere, so the texture is the same). Comes before the pixel
//! stage, which fits from the phases found.

use std::time::Instant;

use glam::DVec3;

use crate::colour::luminance;
use crate::error::Result;
use crate::project::FitField;
use crate::tcf::ControlSet;
use crate::tcf::texture_space::rotation;
use crate::texture::TextureKind;

use super::pixels::{closed_form_palette, pixels_rms};
use super::{FitState, Stage};
use crate::fit::context::FitContext;
use crate::fit::summary::StageSummary;

/// Sweeps over the unseen points at most.
const SWEEPS: usize = 3;

/// Phase steps tried, in eighths of a period either way.
const EIGHTHS: i32 = 4;

/// A scale is not moved by more than this share in the search (a phase that would need
/// more is near the offset, where the scale hardly moves it).
const MAX_SCALE_STEP: f64 = 0.2;

/// A step is kept if it lowers the pixels' RMS by at least this share.
const PHASE_GAIN: f64 = 1e-3;

/// Unseen points searched at most: every step tried solves the whole palette again, so
/// the search costs (unseen points) × (steps) × (a palette fit); past this many the
/// pixel stage alone places them.
pub const MAX_SEARCHED_POINTS: usize = 16;

/// The unseen points' phases, by their scales, from the photographs' pixels.
pub struct UnseenPhases;

impl UnseenPhases {
    /// Whether the stage applies: planar textures, the scale fitted, and between one and
    /// [`MAX_SEARCHED_POINTS`] points no stroke sees.
    pub fn applies(fit: &FitContext<'_>, state: &FitState) -> bool {
        let unseen = state.seen.iter().filter(|seen| !**seen).count();
        fit.planar
            && fit.has(FitField::Scale)
            && (1..=MAX_SEARCHED_POINTS).contains(&unseen)
            && state.set.control_points.iter().all(|p| {
                matches!(
                    p.texture,
                    TextureKind::Sine | TextureKind::Marble | TextureKind::Stripes
                )
            })
    }
}

/// The scales across the veins that move point `j`'s phase at its own position by whole
/// eighths of a period, up to [`EIGHTHS`] either way, within [`MAX_SCALE_STEP`].
fn phase_scales(set: &ControlSet, j: usize) -> Vec<f64> {
    let p = &set.control_points[j];
    let angles = DVec3::from_array(p.rotation.map(f64::to_radians));
    let normal = rotation(angles).col(0);
    let distance = normal.dot(DVec3::from_array(p.position) - DVec3::from_array(p.offset));
    let phase = distance / p.scale[0];
    (-EIGHTHS..=EIGHTHS)
        .filter(|&k| k != 0)
        .filter_map(|k| {
            let scale = distance / (phase + f64::from(k) / 8.0);
            let step = scale / p.scale[0];
            (step.is_finite() && step > 0.0 && step.ln().abs() <= MAX_SCALE_STEP.ln_1p())
                .then_some(scale)
        })
        .collect()
}

impl Stage for UnseenPhases {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let clock = Instant::now();
        let pixels = fit.colour_samples()?;
        let octaves = fit.full_octaves();
        let mut best = pixels_rms(fit, pixels, &state.set, octaves);
        let mut moved = 0;
        for _ in 0..SWEEPS {
            let mut changed = false;
            for j in (0..state.set.control_points.len()).filter(|&j| !state.seen[j]) {
                for scale in phase_scales(&state.set, j) {
                    let mut candidate = state.set.clone();
                    candidate.control_points[j].set_scale_across(scale);
                    let rms = pixels_rms(fit, pixels, &candidate, octaves);
                    if rms < best * (1.0 - PHASE_GAIN) {
                        (best, state.set, changed) = (rms, candidate, true);
                        moved += 1;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        // No stroke anywhere on a sine set: the veins darker, by convention.
        let sine = state
            .set
            .control_points
            .iter()
            .all(|p| p.texture == TextureKind::Sine);
        let mut turned = false;
        if sine && state.seen.iter().all(|seen| !seen) {
            let solved = closed_form_palette(fit, pixels, &state.set, fit.project().pattern);
            let (ground, veins) = solved
                .colour1
                .iter()
                .zip(&solved.colour2)
                .fold((0.0, 0.0), |(g, v), (c1, c2)| {
                    (g + luminance(*c1), v + luminance(*c2))
                });
            if veins > ground {
                for p in &mut state.set.control_points {
                    p.rotation[1] += 180.0;
                    std::mem::swap(&mut p.colour1, &mut p.colour2);
                }
                turned = true;
            }
        }
        let name = format!(
            "phases of the unseen points ({moved} moved{})",
            if turned {
                "; every normal turned over, the veins the darker colour"
            } else {
                ""
            }
        );
        state.log.push(StageSummary::without_iterations(
            &name,
            state.seen.iter().filter(|seen| !**seen).count(),
            3 * pixels.len(),
            clock.elapsed().as_secs_f64(),
        ));
        Ok(state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tcf::{Scratch, Tcf};
    use crate::texture::PatternParams;
    use std::path::Path;

    fn set(json: &str) -> ControlSet {
        ControlSet::from_json(json, Path::new("c.json")).unwrap()
    }

    const SINES: &str = r##"{"version": 1, "order": 2, "radius": 1.0, "control_points": [
        {"position": [1.5, 0.2, 0.4], "texture": "sine", "rotation": [0, 30, 40],
         "scale": [0.25, 0.25, 0.25], "colour1": "#f0ece4", "colour2": "#4a4038"},
        {"position": [-1, 0.5, 0.8], "texture": "sine", "rotation": [10, -20, 75],
         "scale": [0.4, 0.4, 0.4], "colour1": "#e9e4d8", "colour2": "#5a3c32"}]}"##;

    #[test]
    fn the_scales_tried_move_the_phase_at_the_point_by_whole_eighths() {
        let set = set(SINES);
        for j in 0..2 {
            let p = &set.control_points[j];
            let normal = rotation(DVec3::from_array(p.rotation.map(f64::to_radians))).col(0);
            let distance = normal.dot(DVec3::from_array(p.position));
            let phase = distance / p.scale[0];
            let scales = phase_scales(&set, j);
            assert!(!scales.is_empty(), "point {j}");
            for scale in scales {
                let eighths = (distance / scale - phase) * 8.0;
                assert!((eighths - eighths.round()).abs() < 1e-9, "{eighths}");
                assert!(eighths.round() != 0.0 && eighths.round().abs() <= 4.0);
                assert!((scale / p.scale[0]).ln().abs() <= MAX_SCALE_STEP.ln_1p());
            }
        }
    }

    #[test]
    fn a_point_at_its_offset_has_no_scale_that_moves_its_phase() {
        // n · (P − T) = 0: the phase there is 0 at every scale, and nothing is tried.
        let mut set = set(SINES);
        set.control_points[0].offset = set.control_points[0].position;
        assert!(phase_scales(&set, 0).is_empty());
    }

    #[test]
    fn every_normal_turned_over_with_the_colours_exchanged_is_the_same_sine_texture() {
        let before = set(SINES);
        let mut after = before.clone();
        for p in &mut after.control_points {
            p.rotation[1] += 180.0;
            std::mem::swap(&mut p.colour1, &mut p.colour2);
        }
        let params = PatternParams::default();
        let (a, b) = (Tcf::new(&before, params), Tcf::new(&after, params));
        let (mut sa, mut sb) = (Scratch::default(), Scratch::default());
        for i in 0..200 {
            let t = f64::from(i);
            let p = DVec3::new((0.37 * t).sin() * 2.0, (0.91 * t).cos(), (0.13 * t).sin());
            let (ea, eb) = (a.evaluate(p, &mut sa), b.evaluate(p, &mut sb));
            assert!((ea.value + eb.value - 1.0).abs() < 1e-9, "{p}");
            for c in 0..3 {
                assert!((ea.colour[c] - eb.colour[c]).abs() < 1e-9, "{p}");
            }
        }
    }
}
