//! **Periods**: the scale along each vein normal (and the offset, where it is fitted)
//! read off the strokes' spacing in the set's own phase ([`init::initialise_periods`]:
//! the largest coherent period of the strokes' distances along the normal), and the
//! normals' common sign.
//!
//! Directions and free levels cannot tell a vein normal from its opposite, but crests can
//! (the sine turned over puts its crests half a period away): of the set and the set with
//! every seen normal turned over, each with its periods (and each as it is, where the
//! photographs' field gave the scales), the one whose crest residuals cost least is kept.
//!
//! Where a point's strokes are also coherent at about twice its period (neighbours'
//! strokes pooled half a period out of phase halve it), the longer period is tried on the
//! kept set, both refined by the crests, and kept if the photographs' pixels are explained
//! better by it: the strokes cannot tell a period from its half, the pixels can.
//!
//! Fits nothing by least squares itself; it comes after the directions, since the spacing
//! is measured along the normals they found, and before the crests, whose nearest-crest
//! rule has a basin of a fraction of a period.

use crate::error::Result;
use crate::project::{FitField, Levels};
use glam::DVec3;

use crate::tcf::ControlSet;
use crate::tcf::texture_space::rotation;

use super::crests;
use super::directions::SECOND_START_GAIN;
use super::pixels::pixels_rms;
use super::{DirectionEnd, FitState, Stage};
use crate::fit::context::{FitContext, Octave};
use crate::fit::init::{self, StrokePeriod};
use crate::fit::lm::NormalEquations;
use crate::fit::summary::{NOT_KEPT, StageSummary};

/// The periods and the normals' sign, at one level of the turbulence schedule (the first).
pub struct Periods {
    /// The level.
    pub octave: Octave,
}

impl Stage for Periods {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let octaves = self.octave.octaves;
        let fields = self.octave.usable(&fit.geometric_fields());
        let cost = |candidate: &ControlSet| {
            let p = fit.problem(&fields, candidate, Some(Levels::Crest), octaves);
            NormalEquations::cost(&p, &p.start).unwrap_or(f64::INFINITY)
        };
        // Every end of the directions stage (the kept one first), priced at its best sign
        // and periods on the crests.
        let mut ends = std::mem::take(&mut state.direction_ends);
        ends.sort_by_key(|e| !e.kept);
        // Starts that ended in the same place are one end (the first of them).
        let mut distinct: Vec<DirectionEnd> = Vec::new();
        for end in ends {
            if !distinct.iter().any(|d| same_geometry(&d.set, &end.set)) {
                distinct.push(end);
            }
        }
        let mut ends = distinct;
        if ends.is_empty() {
            ends.push(DirectionEnd {
                log_index: usize::MAX,
                set: state.set.clone(),
                field_scales: false,
                kept: true,
            });
        }
        // With one end there is nothing to choose; with several, each is refined by the
        // crests at this level before they are compared, for the crests' minima are
        // narrow: a right geometry a little off in scale costs more, unrefined, than a
        // wrong one whose periods the strokes just gave.
        let levels = fit.solver().levels;
        let tolerance = crests::cost_tolerance(fit)?;
        let mut best: Option<(usize, f64, WithPeriods)> = None;
        let mut pricing = Vec::new();
        let mut refined = Vec::new();
        for (e, end) in ends.iter().enumerate() {
            let (WithPeriods { set, longer }, unrefined) = self.best_of(fit, &state, end, &cost);
            let c = if ends.len() > 1 {
                let problem = fit.problem(&fields, &set, Some(levels), octaves);
                let label = state
                    .log
                    .stages
                    .get(end.log_index)
                    .map_or("directions".into(), |s| s.name.replace(NOT_KEPT, ""));
                let name = format!("crests pricing the {label}");
                let (x, summary) = fit.solve_within(&name, &problem, tolerance)?;
                let c = summary.end_cost;
                pricing.push(summary);
                refined.push(problem.set_at(&x));
                c
            } else {
                unrefined
            };
            let better = match &best {
                None => true,
                Some((_, best_cost, _)) => c < (1.0 - SECOND_START_GAIN) * best_cost,
            };
            if better {
                best = Some((e, c, WithPeriods { set, longer }));
            }
        }
        let Some((chosen, _, WithPeriods { set, longer })) = best else {
            return Ok(state);
        };
        state.set = set;
        // The chosen end's crests are the crests stage's at this level, from the same start
        // on the same problem: it takes them as they are.
        for (e, (mut summary, end)) in pricing.into_iter().zip(refined).enumerate() {
            if e == chosen {
                state.crests = Some((end, summary));
            } else {
                summary.name.push_str(NOT_KEPT);
                state.log.push(summary);
            }
        }
        // The summaries say which start went on.
        for (e, end) in ends.iter().enumerate() {
            let Some(summary) = state.log.stages.get_mut(end.log_index) else {
                continue;
            };
            let marked = summary.name.ends_with(NOT_KEPT);
            if e == chosen && marked {
                summary.name.truncate(summary.name.len() - NOT_KEPT.len());
            } else if e != chosen && !marked {
                summary.name.push_str(NOT_KEPT);
            }
        }
        self.longer_periods(fit, state, &longer, &fields)
    }
}

/// A candidate set and, per control point, the longer period its strokes allow.
struct WithPeriods {
    set: ControlSet,
    longer: Vec<Option<StrokePeriod>>,
}

/// Vein axes closer than this are the same, degrees.
const SAME_AXIS_DEG: f64 = 0.5;

/// Scales across the veins closer than this share are the same.
const SAME_SCALE: f64 = 0.01;

/// Whether two sets have every vein axis within [`SAME_AXIS_DEG`] and every scale across
/// the veins within [`SAME_SCALE`] of each other's.
fn same_geometry(a: &ControlSet, b: &ControlSet) -> bool {
    let axis = |r: [f64; 3]| rotation(DVec3::from_array(r.map(f64::to_radians))) * DVec3::X;
    a.control_points
        .iter()
        .zip(&b.control_points)
        .all(|(p, q)| {
            axis(p.rotation).dot(axis(q.rotation)).abs() >= SAME_AXIS_DEG.to_radians().cos()
                && (p.scale[0] / q.scale[0]).ln().abs() <= SAME_SCALE
        })
}

impl Periods {
    /// Of one end of the directions stage, the set and its normals turned over, each with
    /// the periods the strokes show (and each as it is, where its scales are the
    /// photographs'), the one whose crests cost least, and that cost.
    fn best_of(
        &self,
        fit: &FitContext<'_>,
        state: &FitState,
        end: &DirectionEnd,
        cost: &dyn Fn(&ControlSet) -> f64,
    ) -> (WithPeriods, f64) {
        let flipped = flip_normals(&end.set, &state.seen);
        let (periodic, longer): (Vec<ControlSet>, Vec<Vec<Option<StrokePeriod>>>) =
            [end.set.clone(), flipped.clone()]
                .into_iter()
                .map(|mut candidate| {
                    let mut longer = vec![None; candidate.control_points.len()];
                    if fit.has(FitField::Scale) {
                        let periods = init::initialise_periods(
                            &mut candidate,
                            &fit.observations,
                            fit.pattern(self.octave.octaves),
                            fit.crest,
                            fit.has(FitField::Offset),
                        );
                        longer = periods.iter().map(|p| p.and_then(|p| p.longer)).collect();
                    }
                    (candidate, longer)
                })
                .unzip();
        // The photographs' scales, each within a factor of the strokes' own spacing where
        // the strokes see the point: the crests cost falls as a scale shrinks (each stroke
        // finds a crest of its own), so a field misled by fine turbulence would win.
        let measured: Vec<ControlSet> = if end.field_scales {
            [end.set.clone(), flipped]
                .into_iter()
                .zip(&periodic)
                .map(|(mut candidate, periods)| {
                    within_spacing(&mut candidate, periods, &state.seen);
                    candidate
                })
                .collect()
        } else {
            Vec::new()
        };
        let candidates: Vec<ControlSet> = periodic.into_iter().chain(measured).collect();
        let costs: Vec<f64> = candidates.iter().map(cost).collect();
        // The first of the lowest.
        let best =
            (1..costs.len()).fold(0, |best, i| if costs[i] < costs[best] { i } else { best });
        // The measured candidates are the periodic ones' normals, in the same order.
        let longer = longer[best % 2].clone();
        let set = candidates[best].clone();
        (WithPeriods { set, longer }, costs[best])
    }

    /// Each seen point's longer period, where its strokes allow one, tried on the chosen
    /// set: refined by the crests at this level and kept if the photographs' pixels (the
    /// palette solved for each, [`pixels_rms`]) are explained better by it. The crests
    /// cannot choose (a period's every crest is also a crest of half of it, so its strokes
    /// fit both), and a period that halved where neighbours' strokes pool out of phase
    /// would stay halved through every later stage, which descend from it. Needs the
    /// pixels to be fitted (`photometric_weight` > 0).
    fn longer_periods(
        &self,
        fit: &FitContext<'_>,
        mut state: FitState,
        longer: &[Option<StrokePeriod>],
        fields: &[FitField],
    ) -> Result<FitState> {
        let tried: Vec<(usize, StrokePeriod)> = longer
            .iter()
            .enumerate()
            .filter(|(j, _)| state.seen[*j])
            .filter_map(|(j, p)| p.map(|p| (j, p)))
            .collect();
        if tried.is_empty() || fit.solver().photometric_weight <= 0.0 {
            return Ok(state);
        }
        let pixels = fit.colour_samples()?;
        if pixels.is_empty() {
            return Ok(state);
        }
        let (octaves, levels) = (self.octave.octaves, fit.solver().levels);
        let tolerance = crests::cost_tolerance(fit)?;
        let refine = |set: &ControlSet, name: &str| -> Result<(ControlSet, StageSummary)> {
            let problem = fit.problem(fields, set, Some(levels), octaves);
            let (x, summary) = fit.solve_within(name, &problem, tolerance)?;
            Ok((problem.set_at(&x), summary))
        };
        let (mut refined, mut summary) = match state.crests.take() {
            Some(crests) => crests,
            None => refine(&state.set, "crests")?,
        };
        let mut best = pixels_rms(fit, pixels, &refined, octaves);
        for (j, period) in tried {
            let mut candidate = state.set.clone();
            period.apply(
                &mut candidate.control_points[j],
                fit.crest,
                fit.has(FitField::Offset),
            );
            let (end, mut end_summary) = refine(
                &candidate,
                &format!("crests pricing point {j}'s longer period"),
            )?;
            let rms = pixels_rms(fit, pixels, &end, octaves);
            if rms < (1.0 - LONGER_PERIOD_GAIN) * best {
                summary.name.push_str(NOT_KEPT);
                state.log.push(std::mem::replace(&mut summary, end_summary));
                (state.set, refined, best) = (candidate, end, rms);
            } else {
                end_summary.name.push_str(NOT_KEPT);
                state.log.push(end_summary);
            }
        }
        state.crests = Some((refined, summary));
        Ok(state)
    }
}

/// A longer period is kept if it lowers the pixels' RMS by at least this share.
const LONGER_PERIOD_GAIN: f64 = 0.01;

/// The photographs' scales may differ from the strokes' spacing by this factor at most.
const FIELD_SPACING_FACTOR: f64 = 1.5;

/// Every seen point's scales in `set` brought within [`FIELD_SPACING_FACTOR`] of its
/// scale across the veins in `periods` (the strokes' spacing), the ratios between the
/// three kept.
fn within_spacing(set: &mut ControlSet, periods: &ControlSet, seen: &[bool]) {
    for ((p, q), _) in set
        .control_points
        .iter_mut()
        .zip(&periods.control_points)
        .zip(seen)
        .filter(|(_, seen)| **seen)
    {
        let (low, high) = (
            q.scale[0] / FIELD_SPACING_FACTOR,
            q.scale[0] * FIELD_SPACING_FACTOR,
        );
        if low > 0.0 && low.is_finite() && high.is_finite() {
            p.set_scale_across(p.scale[0].clamp(low, high));
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn the_photographs_scales_are_kept_within_the_strokes_spacing_of_seen_points() {
        let json = r#"{"version": 1, "order": 2, "radius": 1.0, "control_points": [
            {"position": [1, 0, 0], "texture": "marble", "scale": [0.04, 0.08, 0.04]},
            {"position": [0, 1, 0], "texture": "marble", "scale": [0.3, 0.3, 0.3]},
            {"position": [0, 0, 1], "texture": "marble", "scale": [2.0, 2.0, 2.0]},
            {"position": [1, 1, 0], "texture": "marble", "scale": [0.01, 0.01, 0.01]}]}"#;
        let mut field = ControlSet::from_json(json, Path::new("c.json")).unwrap();
        let mut periods = field.clone();
        for p in &mut periods.control_points {
            p.scale = [0.4; 3];
        }
        within_spacing(&mut field, &periods, &[true, true, true, false]);
        let scales: Vec<[f64; 3]> = field.control_points.iter().map(|p| p.scale).collect();
        // Too fine: raised to the floor, the ratio along the veins kept.
        let floor = 0.4 / FIELD_SPACING_FACTOR;
        assert!((scales[0][0] - floor).abs() < 1e-12 && (scales[0][1] - 2.0 * floor).abs() < 1e-12);
        // Within the factor: as measured.
        assert_eq!(scales[1], [0.3; 3]);
        // Too coarse: lowered to the ceiling.
        assert!((scales[2][0] - 0.4 * FIELD_SPACING_FACTOR).abs() < 1e-12);
        // Unseen: no spacing to hold it to.
        assert_eq!(scales[3], [0.01; 3]);
    }
}
