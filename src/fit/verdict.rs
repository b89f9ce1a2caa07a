//! Whether a fitted set explains its data (`summary.json` → `verdict`, SPEC §6): the
//! solver's convergence says only that a stage stopped where its steps no longer lowered
//! its cost, which it does in a wrong minimum as readily as in the right one. The verdict
//! asks of the result what a correct fit of the same data would leave:
//!
//! - **strokes**: a correct fit leaves unexplained only the strokes drawn wrong (across
//!   two veins, along a crack), a few in a hundred; more than
//!   [`MAX_UNEXPLAINED_SHARE`] of them is a wrong geometry;
//! - **vertices**: a correct fit leaves the vertices about as far from their vein as the
//!   person placed them, the annotation noise `solver.level_scale_px`; a median beyond
//!   [`VERTEX_LIMIT_SCALES`] of it is a wrong spacing or placement;
//! - **colours**: a correct fit's texture accounts for most of the photographs' colour
//!   variation on the object (the noise and what the model lacks stay); one whose veins do
//!   not lie on the photographs' leaves the palette at the pixels' mean, explaining little
//!   of it: below [`MIN_COLOUR_VARIANCE_EXPLAINED`] the palette does not follow them; and
//!   the same around every control point (over the pixels where it weighs most, where
//!   they vary enough to judge), for one wrong point among right ones explains the whole
//!   well enough: on the marble slab fitted without the photographs' field, 66 % over the
//!   object, 78 % and 89 % around two points, 14 % around the third, 9° off.
//!
//! It names the photographs and control points whose strokes disagree, so a user knows
//! where to look (a wrong pose, a wrong `NAME`, strokes on another stone).

use serde::{Deserialize, Serialize};

use super::observations::Observations;
use super::summary::{PhotoResiduals, Spread};

/// Share of the strokes a fit may leave unexplained and still explain its data.
pub const MAX_UNEXPLAINED_SHARE: f64 = 0.25;

/// The vertices' median distance from their vein a fit may leave, in units of the
/// annotation noise `solver.level_scale_px`.
pub const VERTEX_LIMIT_SCALES: f64 = 2.0;

/// Share of the colour variance on the object the fitted texture must explain.
pub const MIN_COLOUR_VARIANCE_EXPLAINED: f64 = 0.5;

/// Share of a photograph's or a control point's strokes unexplained above which it is
/// named as disagreeing.
const NAMED_UNEXPLAINED_SHARE: f64 = 0.5;

/// Control points whose colours fail each get a sentence of their own up to this many;
/// beyond it one sentence counts them and lists this many.
const NAMED_REGIONS_APART: usize = 5;

/// Strokes a control point needs (strokes it weighs on most) to be named.
const NAMED_MIN_STROKES: usize = 2;

/// How well the fitted palette and texture reproduce the photographs' pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourExplained {
    /// RMS of the colour residuals `observed − f · colour(P)`, linear units, over the
    /// pixels and channels compared.
    pub rms: f64,
    /// Share of the observed colours' variance (about their mean, per channel) the
    /// fitted texture explains: `1 − Σ r² / Σ (o − ō)²`; 1 is perfect, 0 no better than
    /// one grey.
    pub variance_explained: f64,
    /// Pixels compared.
    pub pixels: usize,
    /// The same per control point, over the pixels where it weighs most.
    #[serde(default)]
    pub regions: Vec<RegionColour>,
}

/// [`ColourExplained`] over the pixels where one control point weighs most, with those of
/// its nearest neighbours where it has fewer than [`MIN_REGION_PIXELS`] of its own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RegionColour {
    /// The control point.
    pub control_point: usize,
    /// Pixels compared.
    pub pixels: usize,
    /// Control points whose pixels these are: the point itself and, where it has fewer
    /// than [`MIN_REGION_PIXELS`], its nearest neighbours until there are as many.
    #[serde(default = "one")]
    pub points: usize,
    /// Share of these pixels' colour variance (about their own mean) the texture explains.
    pub variance_explained: f64,
    /// Their colour variance per pixel over the whole object's: a region with little to
    /// explain (plain stone, or noise alone) is not judged by its share.
    pub relative_variance: f64,
}

impl RegionColour {
    /// Whether the region is judged by its share explained: enough pixels, and enough
    /// colour variation that the share is not the noise's.
    pub fn judged(&self) -> bool {
        self.enough_pixels() && self.relative_variance >= MIN_REGION_VARIANCE
    }

    /// Whether the region has the [`MIN_REGION_PIXELS`] any judgement of it needs.
    fn enough_pixels(&self) -> bool {
        self.pixels >= MIN_REGION_PIXELS
    }

    /// The residual colour variance per pixel over the whole object's colour variance per
    /// pixel: `(1 − variance_explained) · relative_variance`.
    pub fn residual_share(&self) -> f64 {
        (1.0 - self.variance_explained) * self.relative_variance
    }

    /// Whether the fitted texture does not explain the region's photographs: judged and
    /// explaining less than [`MIN_COLOUR_VARIANCE_EXPLAINED`] of its variation, or with
    /// enough pixels and a residual above [`MAX_REGION_RESIDUAL`] of the whole object's
    /// variation, however little the region itself varies.
    pub fn fails(&self) -> bool {
        self.fails_its_share() || self.fails_the_whole()
    }

    /// Judged, and explaining less than [`MIN_COLOUR_VARIANCE_EXPLAINED`] of the region's
    /// own variation (or its share not a number).
    fn fails_its_share(&self) -> bool {
        self.judged()
            && (self.variance_explained.is_nan()
                || self.variance_explained < MIN_COLOUR_VARIANCE_EXPLAINED)
    }

    /// Enough pixels, and a residual above [`MAX_REGION_RESIDUAL`] of the whole object's
    /// variation per pixel.
    fn fails_the_whole(&self) -> bool {
        self.enough_pixels() && self.residual_share() > MAX_REGION_RESIDUAL
    }
}

/// A region of one control point, in summaries written before regions were pooled.
fn one() -> usize {
    1
}

/// Pixels a control point's region needs to be judged on its own; a point with fewer is
/// judged with its nearest neighbours' pixels added.
pub const MIN_REGION_PIXELS: usize = 200;

/// Colour variance per pixel, as a share of the whole object's, a region needs to be
/// judged by its own share explained.
pub const MIN_REGION_VARIANCE: f64 = 0.25;

/// Residual colour variance per pixel a region with enough pixels may leave, as a share of
/// the whole object's colour variance per pixel, however little the region varies itself.
/// A correct fit leaves the noise and what the model lacks, about 1 − the whole's share
/// explained on average; a plain region whose fitted veins are wrong can leave as much as
/// the whole object varies. On
/// `scripts/fit_scaling.py`'s 1 000-point sphere, 11 of the 32 points more than 20° off
/// lay in regions varying 5–17 % as much as the whole, too little to be judged by their
/// share; 9 of them left residuals of 54–118 % of the whole's variation, and no point
/// within 1° of the truth more than 41 %.
pub const MAX_REGION_RESIDUAL: f64 = 0.5;

/// `summary.json` → `verdict`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// Whether the fitted set explains the strokes and the photographs.
    pub explained: bool,
    /// One sentence per test that failed, and one saying what setting would help where
    /// [`Verdict::suggest_smoothness`] finds one.
    pub reasons: Vec<String>,
    /// Strokes with samples on the object.
    pub strokes: usize,
    /// Of them, those the set does not explain.
    pub unexplained_strokes: usize,
    /// The limit on their share ([`MAX_UNEXPLAINED_SHARE`]).
    pub max_unexplained_share: f64,
    /// Median distance of every stroke vertex from its vein, pixels (`null`: none).
    pub vertex_distance_px: Option<f64>,
    /// The limit on it, pixels: [`VERTEX_LIMIT_SCALES`] × `solver.level_scale_px`.
    pub vertex_limit_px: f64,
    /// The photographs' colours against the fitted texture, as written (`null`: colours
    /// not fitted and no pixel stage).
    pub colour: Option<ColourExplained>,
    /// The limit on the colour variance explained ([`MIN_COLOUR_VARIANCE_EXPLAINED`]).
    pub min_colour_variance_explained: f64,
    /// Photographs whose strokes disagree with the set: more than half unexplained, or
    /// their vertices' median distance beyond the limit.
    pub photos: Vec<String>,
    /// Control points most of whose strokes (those it weighs on most) are unexplained, or
    /// around which the fitted texture does not explain the photographs' colours.
    pub control_points: Vec<usize>,
}

/// The verdict on a set of `points` control points from its residuals: `photos` per
/// photograph, `levels` every level sample's distance from its vein (pixels), `colour` the
/// pixels' fit where the colours were fitted, whether the photographs' own field fitted
/// the geometry too (`from_photographs`), and the annotation noise `level_scale_px`.
pub fn judge(
    points: usize,
    observations: &Observations,
    photos: &[PhotoResiduals],
    levels: &[Option<f64>],
    colour: Option<ColourExplained>,
    from_photographs: bool,
    level_scale_px: f64,
) -> Verdict {
    let unexplained_in = |photo: usize, index: usize| {
        photos
            .get(photo)
            .is_some_and(|p| p.unexplained_strokes.contains(&index))
    };
    let strokes = observations.annotated_strokes();
    let unexplained = observations
        .strokes
        .iter()
        .filter(|s| unexplained_in(s.photo, s.index))
        .map(|s| 1 + s.merged.len())
        .sum::<usize>();
    let vertex_limit_px = VERTEX_LIMIT_SCALES * level_scale_px;
    let distances: Vec<f64> = levels.iter().flatten().copied().collect();
    let vertex_distance_px = Spread::of(&distances).median;
    let mut reasons = Vec::new();
    if strokes == 0 && !from_photographs {
        reasons.push(
            "no vein stroke lies on the object and the photographs' field was not measured: \
             nothing determines the veins' geometry"
                .into(),
        );
    }
    let share = unexplained as f64 / strokes.max(1) as f64;
    if share > MAX_UNEXPLAINED_SHARE {
        reasons.push(format!(
            "{unexplained} of {strokes} strokes ({:.0} %) are not explained by the fitted \
             veins (a correct fit leaves only wrongly drawn strokes, at most {:.0} %)",
            100.0 * share,
            100.0 * MAX_UNEXPLAINED_SHARE
        ));
    }
    if let Some(d) = vertex_distance_px
        && d > vertex_limit_px
    {
        reasons.push(format!(
            "the stroke vertices lie {d:.2} px from their vein (median), beyond {vertex_limit_px:.2} px, \
             {VERTEX_LIMIT_SCALES} times the annotation noise solver.level_scale_px"
        ));
    }
    let mut named_points = disagreeing_points(points, observations, &unexplained_in);
    if let Some(c) = &colour {
        if c.variance_explained.is_nan() || c.variance_explained < MIN_COLOUR_VARIANCE_EXPLAINED {
            reasons.push(format!(
                "the fitted texture explains {:.0} % of the photographs' colour variance on the \
                 object (at least {:.0} % expected): its veins do not lie on the photographs' veins",
                100.0 * c.variance_explained,
                100.0 * MIN_COLOUR_VARIANCE_EXPLAINED
            ));
        } else {
            // Explained on the whole, yet not around some point: one wrong point among
            // right ones (a wrong tilt on one face of a slab).
            let failed: Vec<&RegionColour> = c.regions.iter().filter(|r| r.fails()).collect();
            if failed.len() <= NAMED_REGIONS_APART {
                for r in &failed {
                    let around = match r.points {
                        0 | 1 => format!("control point {}", r.control_point),
                        2 => format!("control point {} and its nearest", r.control_point),
                        n => format!(
                            "control point {} and its {} nearest",
                            r.control_point,
                            n - 1
                        ),
                    };
                    reasons.push(if r.fails_its_share() {
                        format!(
                            "around {around} the fitted texture explains {:.0} % of the \
                             photographs' colour variance (at least {:.0} % expected; {:.0} % \
                             over the whole object): its veins there do not lie on the \
                             photographs' veins",
                            100.0 * r.variance_explained,
                            100.0 * MIN_COLOUR_VARIANCE_EXPLAINED,
                            100.0 * c.variance_explained
                        )
                    } else {
                        format!(
                            "around {around} the photographs vary {:.0} % as much as over the \
                             whole object, and the fitted texture leaves a residual of {:.0} % \
                             of the whole object's colour variance (at most {:.0} % expected): \
                             its veins there do not lie on the photographs' veins",
                            100.0 * r.relative_variance,
                            100.0 * r.residual_share(),
                            100.0 * MAX_REGION_RESIDUAL
                        )
                    });
                }
            } else {
                let listed: Vec<String> = failed
                    .iter()
                    .take(NAMED_REGIONS_APART)
                    .map(|r| r.control_point.to_string())
                    .collect();
                reasons.push(format!(
                    "around {} of {} control points ({}, …; all in verdict.control_points) the \
                     fitted texture explains less than {:.0} % of the photographs' colour \
                     variance, or leaves a residual above {:.0} % of the whole object's ({:.0} % \
                     explained over the whole object): their veins do not lie on the \
                     photographs' veins",
                    failed.len(),
                    c.regions.len(),
                    listed.join(", "),
                    100.0 * MIN_COLOUR_VARIANCE_EXPLAINED,
                    100.0 * MAX_REGION_RESIDUAL,
                    100.0 * c.variance_explained
                ));
            }
            named_points.extend(failed.iter().map(|r| r.control_point));
            named_points.sort_unstable();
            named_points.dedup();
        }
    }
    let named_photos = photos
        .iter()
        .filter(|p| {
            let drawn = observations
                .strokes
                .iter()
                .filter(|s| photos.get(s.photo).is_some_and(|q| q.name == p.name))
                .map(|s| 1 + s.merged.len())
                .sum::<usize>();
            let mostly_unexplained = drawn > 0
                && p.unexplained_strokes.len() as f64 > NAMED_UNEXPLAINED_SHARE * drawn as f64;
            mostly_unexplained || p.level_px.median.is_some_and(|m| m > vertex_limit_px)
        })
        .map(|p| p.name.clone())
        .collect();
    Verdict {
        explained: reasons.is_empty(),
        reasons,
        strokes,
        unexplained_strokes: unexplained,
        max_unexplained_share: MAX_UNEXPLAINED_SHARE,
        vertex_distance_px,
        vertex_limit_px,
        colour,
        min_colour_variance_explained: MIN_COLOUR_VARIANCE_EXPLAINED,
        photos: named_photos,
        control_points: named_points,
    }
}

/// Control points from which a set fitted without a smoothness prior is told, where the
/// verdict names some of them, that a prior would hold them. On the scaling study's 300
/// points (`scripts/fit_scaling.py`'s dataset, 550 strokes) `smoothness_weight` 0 ended at
/// 0.10° with 6 points more than 20° off and 9 named; 1 at 0.04°, none off, explained.
pub const MANY_POINTS: usize = 100;

impl Verdict {
    /// Where the set does not explain its data, has at least [`MANY_POINTS`] control
    /// points, names some and was fitted with `smoothness_weight` 0, a further reason
    /// saying what would hold them.
    pub fn suggest_smoothness(&mut self, points: usize, smoothness_weight: f64) {
        if !self.explained
            && points >= MANY_POINTS
            && smoothness_weight == 0.0
            && !self.control_points.is_empty()
        {
            self.reasons.push(format!(
                "{} of the {points} control points are named and solver.smoothness_weight is \
                 0: nothing holds a point that few strokes see to its neighbours; a \
                 smoothness weight (1, say) does, and the directions are then also run stiff \
                 first",
                self.control_points.len()
            ));
        }
    }
}

/// The control points most of whose strokes are unexplained: each stroke counts for the
/// point with the largest summed weight over its samples.
fn disagreeing_points(
    points: usize,
    observations: &Observations,
    unexplained_in: &dyn Fn(usize, usize) -> bool,
) -> Vec<usize> {
    let mut drawn = vec![0usize; points];
    let mut unexplained = vec![0usize; points];
    for s in &observations.strokes {
        let mut weight = vec![0.0; points];
        for i in s.directions.clone() {
            let (js, w, _) = observations.direction_weights.row(i);
            for (&j, w) in js.iter().zip(w) {
                if let Some(sum) = weight.get_mut(j as usize) {
                    *sum += w;
                }
            }
        }
        let Some((dominant, _)) = weight
            .iter()
            .enumerate()
            .filter(|(_, w)| **w > 0.0)
            .max_by(|a, b| a.1.total_cmp(b.1))
        else {
            continue;
        };
        let count = 1 + s.merged.len();
        drawn[dominant] += count;
        if unexplained_in(s.photo, s.index) {
            unexplained[dominant] += count;
        }
    }
    (0..points)
        .filter(|&j| {
            drawn[j] >= NAMED_MIN_STROKES
                && unexplained[j] as f64 > NAMED_UNEXPLAINED_SHARE * drawn[j] as f64
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::weights::Weighting;

    fn region(control_point: usize, variance_explained: f64) -> RegionColour {
        RegionColour {
            control_point,
            pixels: 6_000,
            points: 1,
            variance_explained,
            relative_variance: 1.0,
        }
    }

    /// The verdict on colours alone (no strokes; the photographs' field measured).
    fn on_colours(variance_explained: f64, regions: Vec<RegionColour>) -> Verdict {
        let weighting = Weighting::new(&[glam::DVec3::ZERO], 2.0, 1.0, 0);
        let observations = Observations::of_directions(Vec::new(), &weighting, 4.0);
        let colour = ColourExplained {
            rms: 0.05,
            variance_explained,
            pixels: 18_000,
            regions,
        };
        judge(3, &observations, &[], &[], Some(colour), true, 1.5)
    }

    #[test]
    fn many_points_named_without_a_smoothness_prior_are_told_of_one() {
        let failing: Vec<RegionColour> = (0..6).map(|j| region(j, 0.2)).collect();
        let mut v = on_colours(0.9, failing.clone());
        let before = v.reasons.len();
        v.suggest_smoothness(300, 0.0);
        assert_eq!(v.reasons.len(), before + 1);
        assert!(!v.explained);
        assert!(
            v.reasons[before].contains("solver.smoothness_weight"),
            "{:?}",
            v.reasons
        );
        // Not with a prior, nor for a few points, nor where no point is named, nor where
        // the set explains its data.
        let mut explained_naming_one = on_colours(0.9, vec![region(0, 0.9)]);
        explained_naming_one.control_points = vec![0];
        for (points, weight, mut v) in [
            (300, 1.0, on_colours(0.9, failing.clone())),
            (MANY_POINTS - 1, 0.0, on_colours(0.9, failing)),
            (300, 0.0, on_colours(0.9, vec![region(0, 0.9)])),
            (300, 0.0, explained_naming_one),
        ] {
            let before = (v.explained, v.reasons.clone());
            v.suggest_smoothness(points, weight);
            assert_eq!((v.explained, v.reasons), before);
        }
    }

    #[test]
    fn one_region_the_texture_does_not_explain_is_named() {
        // The marble slab fitted without the photographs' field, one point 9° off.
        let v = on_colours(
            0.659,
            vec![region(0, 0.78), region(1, 0.14), region(2, 0.89)],
        );
        assert!(!v.explained);
        assert_eq!(v.control_points, [1]);
        assert_eq!(v.reasons.len(), 1);
        assert!(v.reasons[0].contains("around control point 1") && v.reasons[0].contains("14 %"));
        // Every region explained, as a correct fit leaves them.
        let v = on_colours(
            0.954,
            vec![region(0, 0.97), region(1, 0.94), region(2, 0.95)],
        );
        assert!(v.explained, "{:?}", v.reasons);
    }

    #[test]
    fn many_regions_the_texture_does_not_explain_are_counted_in_one_sentence() {
        // One point in ten wrong among 1 000, each judged with its nearest.
        let regions: Vec<RegionColour> = (0..1000)
            .map(|j| RegionColour {
                pixels: 224,
                points: 2,
                ..region(j, if j % 10 == 3 { 0.2 } else { 0.9 })
            })
            .collect();
        let v = on_colours(0.8, regions);
        assert!(!v.explained);
        assert_eq!(v.control_points.len(), 100);
        assert_eq!(v.control_points[..2], [3, 13]);
        assert_eq!(v.reasons.len(), 1, "{:?}", v.reasons);
        assert!(
            v.reasons[0].contains("around 100 of 1000 control points (3, 13, 23, 33, 43, …"),
            "{}",
            v.reasons[0]
        );
        // Up to five, a sentence each, naming the neighbours judged with them.
        let regions: Vec<RegionColour> = (0..20)
            .map(|j| RegionColour {
                points: 3,
                ..region(j, if j < 5 { 0.2 } else { 0.9 })
            })
            .collect();
        let v = on_colours(0.8, regions);
        assert_eq!(v.reasons.len(), 5, "{:?}", v.reasons);
        assert!(v.reasons[0].contains("around control point 0 and its 2 nearest"));
    }

    #[test]
    fn a_plain_region_whose_residual_is_as_large_as_the_whole_varies_is_named() {
        // Around point 1 the photographs vary a tenth as much as the whole object, and the
        // fitted texture leaves a residual as large as the whole's variation.
        let plain = |variance_explained: f64| RegionColour {
            relative_variance: 0.1,
            ..region(1, variance_explained)
        };
        let v = on_colours(0.9, vec![region(0, 0.95), plain(-9.0), region(2, 0.9)]);
        assert!(!v.explained);
        assert_eq!(v.control_points, [1]);
        assert_eq!(v.reasons.len(), 1, "{:?}", v.reasons);
        assert!(
            v.reasons[0].contains("around control point 1 the photographs vary 10 %")
                && v.reasons[0].contains("residual of 100 %"),
            "{}",
            v.reasons[0]
        );
        // Half the whole's variation is allowed, and a residual of a few pixels is not
        // judged at all.
        let v = on_colours(0.9, vec![region(0, 0.95), plain(-4.0), region(2, 0.9)]);
        assert!(v.explained, "{:?}", v.reasons);
        let few = RegionColour {
            pixels: MIN_REGION_PIXELS - 1,
            ..plain(-20.0)
        };
        assert!(!few.fails() && plain(-4.01).fails() && !plain(f64::NAN).fails());
    }

    #[test]
    fn regions_too_small_or_too_plain_to_judge_are_not_judged() {
        let plain = RegionColour {
            relative_variance: 0.1,
            ..region(1, 0.14)
        };
        let small = RegionColour {
            pixels: 50,
            ..region(2, -0.5)
        };
        let v = on_colours(0.9, vec![region(0, 0.95), plain, small]);
        assert!(v.explained, "{:?}", v.reasons);
        assert!(!plain.judged() && !small.judged() && region(0, 0.1).judged());
        // The whole's own limit comes first, and alone.
        let v = on_colours(0.3, vec![region(0, 0.1), region(1, 0.2), region(2, 0.9)]);
        assert_eq!(v.reasons.len(), 1);
        assert!(v.reasons[0].contains("30 %"), "{:?}", v.reasons);
    }
}
