//! A global start that needs no guess, for the vein textures whose veins are planes
//! (`sine`, `marble`, `stripes`: the level sets of x′, up to turbulence).
//!
//! - **Vein normal.** The stroke directions, carried back onto the surface, are tangent to
//!   the vein planes; the plane normal at a control point is the direction most nearly
//!   perpendicular to them: the eigenvector of the smallest eigenvalue of `Σ w t tᵀ`
//!   (w the point's weight at each sample). On a flat face every tangent is parallel and
//!   the normal may tilt about them unseen; a term along the mean surface normal picks the
//!   plane across the surface. The sign closest to the start's is kept.
//! - **Period and phase**, once the rotations are fitted: each stroke lies on one vein; its
//!   distance along the local normal is the set's own phase times the scale; the period of
//!   those distances gives the scale `s_x = p`, and their phase the offset along N.
//!
//! The rotation is set from N with the roll about N (unseen by a plain sine) kept at the
//! start's value. A control point with too few observations keeps its start.

use glam::{DMat3, DVec3};
use nalgebra::Matrix3;

use crate::tcf::ControlSet;
use crate::tcf::texture_space::rotation;

use super::observations::Observations;

/// Strokes a control point needs for a period estimate.
const MIN_STROKES_FOR_PERIOD: usize = 4;
/// Share of the point's weight a sample needs to count towards its period.
const MIN_WEIGHT: f64 = 0.05;
/// Share of the tangents' scatter added along the mean surface normal: where the tangents
/// leave the tilt of the vein plane about them unseen (a flat face), it picks the plane
/// across the surface; where they see it, they outweigh it.
const NORMAL_TILT_PENALTY: f64 = 0.05;
/// Weight a sample needs (and it must be the largest) to count towards a point's normal.
const NORMAL_MIN_WEIGHT: f64 = 0.5;

/// Sets the rotations of `set` from the strokes' vein normals (the roll about each normal
/// kept); returns the normal found per control point (`None`: too few observations).
pub fn initialise_normals(set: &mut ControlSet, observations: &Observations) -> Vec<Option<DVec3>> {
    let n = observations.control_points;
    let mut out = Vec::with_capacity(n);
    for j in 0..n {
        let mut scatter = DMat3::ZERO;
        let mut normal_sum = DVec3::ZERO;
        let mut count = 0;
        for (i, s) in observations.directions.iter().enumerate() {
            // Samples nearest this point, weighted sharply: where several normals blend,
            // the tangents belong to no single vein plane.
            let weights = &observations.direction_weights[i * n..(i + 1) * n];
            let w = weights[j];
            if w < NORMAL_MIN_WEIGHT || weights.iter().any(|&v| v > w) {
                continue;
            }
            let w = w.powi(4);
            let t = s.surface_vector(s.tangent).normalize_or_zero();
            if t == DVec3::ZERO || !t.is_finite() {
                continue;
            }
            scatter += DMat3::from_cols(t * t.x, t * t.y, t * t.z) * w;
            normal_sum += s.normal * w;
            count += 1;
        }
        let point = &mut set.control_points[j];
        let start_normal =
            rotation(DVec3::from_array(point.rotation.map(f64::to_radians))) * DVec3::X;
        if count < 3 {
            out.push(None);
            continue;
        }
        let mean_normal = normal_sum.normalize_or_zero();
        let trace = scatter.x_axis.x + scatter.y_axis.y + scatter.z_axis.z;
        scatter += DMat3::from_cols(
            mean_normal * mean_normal.x,
            mean_normal * mean_normal.y,
            mean_normal * mean_normal.z,
        ) * (NORMAL_TILT_PENALTY * trace);
        let m = Matrix3::from_fn(|r, c| scatter.col(c)[r]);
        let eigen = m.symmetric_eigen();
        let smallest = (0..3)
            .min_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]))
            .unwrap_or(0);
        let v = eigen.eigenvectors.column(smallest);
        let mut normal = DVec3::new(v[0], v[1], v[2]).normalize();
        if normal.dot(start_normal) < 0.0 {
            normal = -normal;
        }
        // R e_x = (cos rz cos ry, sin rz cos ry, −sin ry); the roll rx stays.
        point.rotation[1] = (-normal.z).clamp(-1.0, 1.0).asin().to_degrees();
        point.rotation[2] = normal.y.atan2(normal.x).to_degrees();
        out.push(Some(normal));
    }
    out
}

/// Sets the scale along each vein normal (and, with `offset_too`, the offset along it) from
/// the spacing of the strokes, measured in the set's own phase: at each stroke vertex,
/// `ψ = φ · s_x` (the distance along the local normal, whatever the scale). The period is
/// the largest p below two thirds of the strokes' span at which they are coherent,
/// `|Σ W e^{2πi ψ / p}|` within 90 % of the best, and its argument places the crests.
/// Returns the period found per control point.
pub fn initialise_periods(
    set: &mut ControlSet,
    observations: &Observations,
    params: crate::texture::PatternParams,
    crest: f64,
    offset_too: bool,
) -> Vec<Option<f64>> {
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
            for (w, v) in weights
                .iter_mut()
                .zip(&observations.level_weights[i * n..(i + 1) * n])
            {
                *w += v;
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
            let (p, crest_position) = period(&positions)?;
            let point = &mut set.control_points[j];
            point.scale[0] = p;
            if offset_too {
                // φ = N·(P − T)/s: moving T by δ along N shifts ψ by −δ; put a crest at
                // ψ = crest_position, i.e. ψ − δ ≡ crest · p.
                let normal =
                    rotation(DVec3::from_array(point.rotation.map(f64::to_radians))) * DVec3::X;
                let delta = crest_position - crest * p;
                let t = DVec3::from_array(point.offset) + normal * delta;
                point.offset = t.to_array();
            }
            Some(p)
        })
        .collect()
}

/// The period of weighted positions, and the position of one crest.
fn period(positions: &[(f64, f64)]) -> Option<(f64, f64)> {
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
    let (p, _, phase) = *grid.iter().rev().find(|g| g.1 >= 0.9 * best)?;
    // Crests at m − lo ≡ phase · p / 2π (mod p).
    Some((p, lo + phase / std::f64::consts::TAU * p))
}
