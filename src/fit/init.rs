//! A global start that needs no guess, for the vein textures whose veins are planes
//! (`sine`, `marble`, `stripes`: the level sets of x′, up to turbulence).
//!
//! - **Vein normal.** Each stroke, carried back onto the surface, lies in one vein plane,
//!   so the plane normal at a control point is the direction its strokes vary least
//!   along: the eigenvector of the smallest eigenvalue of a scatter matrix, from the
//!   samples and strokes nearest the point: the scatter of the local stroke tangents
//!   (`Σ w t tᵀ`), or that plus the strokes' vertex covariances, which average
//!   turbulence's wiggles out. Every tangent is also perpendicular to the surface normal,
//!   so on a flat face the scatter cannot tell the vein plane from the surface; each
//!   scatter gives a second candidate tilted away from the surface. The fit's half-turn
//!   search picks among the candidates by cost. The sign closest to the start's is kept.
//! - **Period and phase**, once the rotations are fitted: each stroke lies on one vein; its
//!   distance along the local normal is the set's own phase times the scale; the period of
//!   those distances gives the scale `s_x = p`, and their phase the offset along N.
//!
//! The rotation is set from N with the roll about N (unseen by a plain sine) kept at the
//! start's value. A control point with too few observations keeps its start.

use glam::{DMat3, DVec2, DVec3};
use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::project::Loss;

use crate::tcf::texture_space::rotation;
use crate::tcf::{ControlPoint, ControlSet};

use super::observations::Observations;

/// Strokes a control point needs for a period estimate.
const MIN_STROKES_FOR_PERIOD: usize = 4;
/// Share of the point's weight a sample needs to count towards its period.
const MIN_WEIGHT: f64 = 0.05;
/// Share of the tangents' scatter added along the mean surface normal for the candidates
/// tilted away from the surface.
const NORMAL_TILT_PENALTY: f64 = 0.05;
/// Weight a stroke needs at its middle (and it must be the largest) to count towards a
/// point's normal.
const NORMAL_MIN_WEIGHT: f64 = 0.5;

/// The direction a scatter of in-plane vectors varies least along: the vein normal. With
/// `tilted_away`, a term along the mean surface normal `surface` is added first: every
/// tangent is also perpendicular to the surface normal, so on a flat face the scatter
/// alone cannot tell the vein plane from the surface, and this picks the plane across it.
fn least_direction(scatter: DMat3, surface: DVec3, tilted_away: bool) -> DVec3 {
    let mut scatter = scatter;
    if tilted_away {
        let t = trace(&scatter);
        scatter += outer(surface, NORMAL_TILT_PENALTY * t);
    }
    let e = Matrix3::from_fn(|r, c| scatter.col(c)[r]).symmetric_eigen();
    let smallest = (0..3)
        .min_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]))
        .unwrap_or(0);
    let v = e.eigenvectors.column(smallest);
    DVec3::new(v[0], v[1], v[2]).normalize()
}

/// The point a sample is nearest to (by weight, coincident points as one: `leader[j]` is
/// the first point at j's position), if it weighs at least [`NORMAL_MIN_WEIGHT`] there,
/// and w⁴.
fn dominant(row: super::weights::Row, leader: &[usize]) -> Option<(usize, f64)> {
    let (points, weights, _) = row;
    let mut groups: Vec<(usize, f64)> = Vec::with_capacity(points.len());
    for (&j, w) in points.iter().zip(weights) {
        let l = leader[j as usize];
        match groups.iter_mut().find(|g| g.0 == l) {
            Some(g) => g.1 += w,
            None => groups.push((l, *w)),
        }
    }
    let (j, w) = groups.into_iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    (w >= NORMAL_MIN_WEIGHT).then(|| (j, w.powi(4)))
}

/// Vein-normal axes tried per control point by [`robust_normals`]: a lattice over the
/// hemisphere, every axis within 4.3° of one.
const ROBUST_AXES: usize = 1000;

/// `count` unit axes spread evenly over the hemisphere `x ≥ 0` (a Fibonacci lattice).
pub fn hemisphere_axes(count: usize) -> Vec<DVec3> {
    (0..count)
        .map(|g| {
            let z = 1.0 - (g as f64 + 0.5) / count as f64 * 2.0;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let a = g as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let axis = DVec3::new(r * a.cos(), r * a.sin(), z);
            if axis.x < 0.0 { -axis } else { axis }
        })
        .collect()
}

/// Per control point, the vein-normal axis N that best explains the stroke directions
/// near it on its own, by the fit's robust loss: of `ROBUST_AXES` axes, the one with the
/// least `Σ w⁴ ρ(|u(N) − u_s|² / scale²)` over the direction samples the point dominates,
/// `u` the doubled-angle unit vector of the image direction of `n × N` and of the stroke.
/// The scatter's eigenvector is the least-squares answer to the same question, which a
/// tenth of wrong strokes or the wiggles of turbulence can turn far. `None` where fewer
/// than three samples are near. Signed like the start's axis.
pub fn robust_normals(
    set: &ControlSet,
    observations: &Observations,
    leader: &[usize],
    loss: Loss,
    scale: f64,
) -> Vec<Option<DVec3>> {
    let n = observations.control_points;
    // Per point: the samples' image rows `n × pixel row` (the image direction of n × N is
    // (a_x·N, a_y·N)), the stroke's doubled direction, w⁴.
    let mut near: Vec<Vec<([DVec3; 2], DVec2, f64)>> = vec![Vec::new(); n];
    for (i, s) in observations.directions.iter().enumerate() {
        let Some((j, w)) = dominant(observations.direction_weights.row(i), leader) else {
            continue;
        };
        let rows = [
            s.pixel_rows[0].cross(s.normal),
            s.pixel_rows[1].cross(s.normal),
        ];
        let t = s.tangent;
        near[j].push((rows, DVec2::new(t.x * t.x - t.y * t.y, 2.0 * t.x * t.y), w));
    }
    let axes = hemisphere_axes(ROBUST_AXES);
    let scale2 = scale * scale;
    near.par_iter()
        .enumerate()
        .map(|(j, samples)| {
            if samples.len() < 3 {
                return None;
            }
            let cost = |axis: DVec3| -> f64 {
                samples
                    .iter()
                    .map(|(rows, target, w)| {
                        let m = DVec2::new(rows[0].dot(axis), rows[1].dot(axis));
                        let q = m.length_squared();
                        // An axis that puts the veins in the surface here explains nothing:
                        // as wrong as a stroke can be (doubled angles differ by at most 2).
                        let r2 = if q > 1e-300 {
                            let u = DVec2::new(m.x * m.x - m.y * m.y, 2.0 * m.x * m.y) / q;
                            (u - *target).length_squared()
                        } else {
                            4.0
                        };
                        w * loss.rho(r2 / scale2).0
                    })
                    .sum()
            };
            let best = axes
                .iter()
                .map(|&a| (cost(a), a))
                .min_by(|a, b| a.0.total_cmp(&b.0))?
                .1;
            let start = rotation(DVec3::from_array(
                set.control_points[j].rotation.map(f64::to_radians),
            )) * DVec3::X;
            Some(if best.dot(start) < 0.0 { -best } else { best })
        })
        .collect()
}

/// The scatter matrix `Σ w v vᵀ`.
fn outer(v: DVec3, w: f64) -> DMat3 {
    DMat3::from_cols(v * (v.x * w), v * (v.y * w), v * (v.z * w))
}

fn trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

/// Candidate vein normals of every control point, signed like the start's: from the local
/// stroke tangents, and from the whole strokes with the tangents (empty where too few
/// strokes are near). The rotation of each point is set from its first candidate, the
/// roll about the normal kept.
pub fn initialise_normals(
    set: &mut ControlSet,
    observations: &Observations,
    leader: &[usize],
) -> Vec<Vec<DVec3>> {
    let n = observations.control_points;
    let nearest = |row| dominant(row, leader);
    let mut tangents = vec![DMat3::ZERO; n];
    let mut strokes = vec![DMat3::ZERO; n];
    let mut surfaces = vec![DVec3::ZERO; n];
    let mut tangent_counts = vec![0usize; n];
    let mut stroke_counts = vec![0usize; n];
    for (i, s) in observations.directions.iter().enumerate() {
        let Some((j, w)) = nearest(observations.direction_weights.row(i)) else {
            continue;
        };
        let t = s.surface_vector(s.tangent).normalize_or_zero();
        if t == DVec3::ZERO || !t.is_finite() {
            continue;
        }
        tangents[j] += outer(t, w);
        surfaces[j] += s.normal * w;
        tangent_counts[j] += 1;
    }
    for stroke in &observations.strokes {
        let range = stroke.levels.clone();
        if range.len() < 3 {
            continue;
        }
        let middle = range.start + range.len() / 2;
        let Some((j, w)) = nearest(observations.level_weights.row(middle)) else {
            continue;
        };
        let vertices: Vec<DVec3> = range.map(|i| observations.levels[i].position).collect();
        let centroid = vertices.iter().fold(DVec3::ZERO, |a, p| a + *p) / vertices.len() as f64;
        let covariance = vertices
            .iter()
            .fold(DMat3::ZERO, |m, v| m + outer(*v - centroid, 1.0));
        let t = trace(&covariance);
        if t > 0.0 && t.is_finite() {
            // Each stroke counts by its weight, whatever its length.
            strokes[j] += covariance * (w / t);
            stroke_counts[j] += 1;
        }
    }
    let mut out = Vec::with_capacity(n);
    for j in 0..n {
        let (tangents, strokes, surface) = (tangents[j], strokes[j], surfaces[j]);
        let (tangent_count, stroke_count) = (tangent_counts[j], stroke_counts[j]);
        let point = &mut set.control_points[j];
        let start = rotation(DVec3::from_array(point.rotation.map(f64::to_radians))) * DVec3::X;
        let surface = surface.normalize_or_zero();
        let mut candidates: Vec<DVec3> = Vec::new();
        if tangent_count >= 3 {
            let mut scatters = vec![tangents];
            if stroke_count >= 2 {
                scatters
                    .push(strokes * (1.0 / trace(&strokes)) + tangents * (1.0 / trace(&tangents)));
            }
            for scatter in scatters {
                for tilted_away in [true, false] {
                    let c = least_direction(scatter, surface, tilted_away);
                    // Distinct candidates only (within 1°, either sign).
                    if candidates
                        .iter()
                        .all(|d| d.dot(c).abs() < 1f64.to_radians().cos())
                    {
                        candidates.push(c);
                    }
                }
            }
        }
        for c in &mut candidates {
            if c.dot(start) < 0.0 {
                *c = -*c;
            }
        }
        if let Some(normal) = candidates.first() {
            let (ry, rz) = normal_angles(*normal);
            point.rotation[1] = ry.to_degrees();
            point.rotation[2] = rz.to_degrees();
        }
        out.push(candidates);
    }
    // Coincident points start as their leader.
    for j in 0..n {
        if leader[j] != j {
            set.control_points[j].rotation = set.control_points[leader[j]].rotation;
            out[j] = out[leader[j]].clone();
        }
    }
    out
}

/// `(ry, rz)` in radians with `R e_x = normal`: `R e_x = (cos rz cos ry, sin rz cos ry,
/// −sin ry)`, whatever rx.
pub fn normal_angles(normal: DVec3) -> (f64, f64) {
    (
        (-normal.z).clamp(-1.0, 1.0).asin(),
        normal.y.atan2(normal.x),
    )
}

/// Sets the scale along each vein normal, the others in proportion (and, with
/// `offset_too`, the offset along the normal) from
/// the spacing of the strokes, measured in the set's own phase: at each stroke vertex,
/// `ψ = φ · s_x` (the distance along the local normal, whatever the scale). The period is
/// the largest p below two thirds of the strokes' span at which they are coherent,
/// `|Σ W e^{2πi ψ / p}|` within 90 % of the best, and its argument places the crests.
/// Returns what the strokes show per control point (`None` where too few see it).
pub fn initialise_periods(
    set: &mut ControlSet,
    observations: &Observations,
    params: crate::texture::PatternParams,
    crest: f64,
    offset_too: bool,
) -> Vec<Option<StrokePeriods>> {
    let tcf = crate::tcf::Tcf::new(set, params);
    let mut scratch = crate::tcf::Scratch::default();
    // ψ and the weights of every stroke (mean over its vertices).
    let n = observations.control_points;
    let mut strokes: Vec<(f64, Vec<f64>)> = Vec::new();
    for stroke in &observations.strokes {
        let range = stroke.levels.clone();
        if range.is_empty() {
            continue;
        }
        let mut psi = 0.0;
        let mut weights = vec![0.0; n];
        let mut count = 0;
        for i in range {
            let p = observations.levels[i].position;
            let (attributes, _) = tcf.attributes_with_gradient(p, &mut scratch);
            let Some(phi) = tcf.evaluate_with_gradient(p, &mut scratch).phase else {
                continue;
            };
            psi += phi * attributes.frame().scale.x;
            let (points, w, _) = observations.level_weights.row(i);
            for (&j, v) in points.iter().zip(w) {
                weights[j as usize] += v;
            }
            count += 1;
        }
        if count > 0 {
            strokes.push((
                psi / count as f64,
                weights.iter().map(|w| w / count as f64).collect(),
            ));
        }
    }
    (0..n)
        .map(|j| {
            let positions: Vec<(f64, f64)> = strokes
                .iter()
                .filter(|(_, w)| w[j] >= MIN_WEIGHT)
                .map(|(psi, w)| (*psi, w[j]))
                .collect();
            let periods = period(&positions)?;
            periods
                .coherent
                .apply(&mut set.control_points[j], crest, offset_too);
            Some(periods)
        })
        .collect()
}

/// A period of the strokes along a vein normal and where it puts a crest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrokePeriod {
    /// The period, in the normal's length units (the scale across the veins).
    pub period: f64,
    /// ψ of one crest.
    pub crest_position: f64,
}

impl StrokePeriod {
    /// `point`'s scale across the veins set to the period, the scales along the veins in
    /// proportion (the noise of a turbulent texture keeps the shape it had), and with
    /// `offset_too` its offset moved along the normal to put a crest (phase `crest`) at
    /// the crest position.
    pub fn apply(&self, point: &mut ControlPoint, crest: f64, offset_too: bool) {
        point.set_scale_across(self.period);
        if offset_too {
            // φ = N·(P − T)/s: moving T by δ along N shifts ψ by −δ; put a crest at
            // ψ = crest_position, i.e. ψ − δ ≡ crest · p.
            let normal =
                rotation(DVec3::from_array(point.rotation.map(f64::to_radians))) * DVec3::X;
            let delta = self.crest_position - crest * self.period;
            let t = DVec3::from_array(point.offset) + normal * delta;
            point.offset = t.to_array();
        }
    }
}

/// What the strokes show of a control point's period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrokePeriods {
    /// The largest period at which they are coherent within 90 % of the best.
    pub coherent: StrokePeriod,
    /// Close to twice that, a period at which they are still coherent within
    /// [`LONGER_COHERENCE`] of the best, if any: the strokes alone cannot rule it out
    /// (every other crest of the shorter period carries one), the photographs can.
    pub longer: Option<StrokePeriod>,
}

/// A longer period is an alternative at this share of the best coherence.
const LONGER_COHERENCE: f64 = 0.6;

/// A longer period is an alternative within this factor of twice the coherent one.
const LONGER_RATIO: (f64, f64) = (1.7, 2.4);

/// The periods of weighted positions (ψ, weight).
fn period(positions: &[(f64, f64)]) -> Option<StrokePeriods> {
    if positions.len() < MIN_STROKES_FOR_PERIOD {
        return None;
    }
    let (lo, hi) = positions
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (m, _)| {
            (lo.min(*m), hi.max(*m))
        });
    let span = hi - lo;
    if span.is_nan() || span <= 0.0 {
        return None;
    }
    let total: f64 = positions.iter().map(|p| p.1).sum();
    let coherence = |p: f64| {
        let (mut re, mut im) = (0.0, 0.0);
        for (m, w) in positions {
            let a = std::f64::consts::TAU * (m - lo) / p;
            re += w * a.cos();
            im += w * a.sin();
        }
        ((re * re + im * im).sqrt() / total, im.atan2(re))
    };
    let (p_max, p_min) = (span / 1.5, span / 60.0);
    let steps = 600;
    let grid: Vec<(f64, f64, f64)> = (0..=steps)
        .map(|k| {
            let p = p_min * (p_max / p_min).powf(k as f64 / steps as f64);
            let (r, phase) = coherence(p);
            (p, r, phase)
        })
        .collect();
    let best = grid.iter().map(|g| g.1).fold(0.0, f64::max);
    // Crests at m − lo ≡ phase · p / 2π (mod p).
    let at = |&(period, _, phase): &(f64, f64, f64)| StrokePeriod {
        period,
        crest_position: lo + phase / std::f64::consts::TAU * period,
    };
    let coherent = at(grid.iter().rev().find(|g| g.1 >= 0.9 * best)?);
    // The most coherent local maximum near twice it.
    let longer = grid
        .windows(3)
        .filter(|w| w[1].1 >= w[0].1 && w[1].1 >= w[2].1)
        .map(|w| w[1])
        .filter(|g| {
            let ratio = g.0 / coherent.period;
            (LONGER_RATIO.0..=LONGER_RATIO.1).contains(&ratio) && g.1 >= LONGER_COHERENCE * best
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|g| at(&g));
    Some(StrokePeriods { coherent, longer })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fixed jitter of the strokes' positions along the normal, in the normal's units.
    const JITTER: [f64; 10] = [
        0.02, -0.015, 0.03, -0.025, 0.01, -0.03, 0.02, 0.0, -0.01, 0.025,
    ];

    fn lattice(period: f64) -> Vec<(f64, f64)> {
        (0..8)
            .map(|k| (period * k as f64 + JITTER[k], 1.0))
            .collect()
    }

    #[test]
    fn strokes_on_every_vein_give_the_period_and_no_longer_one() {
        let periods = period(&lattice(0.4)).unwrap();
        assert!(
            (periods.coherent.period / 0.4 - 1.0).abs() < 0.05,
            "{periods:?}"
        );
        assert_eq!(periods.longer, None);
    }

    #[test]
    fn strokes_between_the_veins_halve_the_period_and_leave_the_true_one_as_the_longer() {
        // Two strokes half a period off the veins (neighbours' strokes pooled out of
        // phase): every stroke lies on a crest of half the period.
        let mut positions = lattice(0.4);
        positions.extend((0..2).map(|k| (0.4 * k as f64 + 0.2 + JITTER[8 + k], 1.0)));
        let periods = period(&positions).unwrap();
        assert!(
            (periods.coherent.period / 0.2 - 1.0).abs() < 0.05,
            "{periods:?}"
        );
        let longer = periods.longer.expect("the true period as the longer");
        assert!((longer.period / 0.4 - 1.0).abs() < 0.05, "{periods:?}");
        // Its crest is one of the veins'.
        let phase = (longer.crest_position / longer.period).rem_euclid(1.0);
        assert!(phase.min(1.0 - phase) < 0.1, "{phase}");
    }
}
