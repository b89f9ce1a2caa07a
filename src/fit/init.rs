//! A global start that needs no guess, for the vein textures whose veins are planes
//! (`sine`, `marble`, `stripes`: the level sets of x′, up to turbulence).
//!
//! - **Vein normal.** The stroke directions, carried back onto the surface, are tangent to
//!   the vein planes; the plane normal at a control point is the direction most nearly
//!   perpendicular to them: the eigenvector of the smallest eigenvalue of `Σ w t tᵀ`
//!   (w the point's weight at each sample). On a flat face every tangent is parallel and
//!   the normal may tilt about them unseen; a small term along the mean surface normal
//!   picks the untilted one. The sign closest to the start's is kept.
//! - **Period and phase.** Each stroke lies on one vein, at `m_s = N · P` along the normal;
//!   the period is the largest p (below two thirds of the span of the m_s) at which the
//!   strokes are coherent, `|Σ W_s e^{2πi m_s / p}|`, within 90 % of the best, and its
//!   argument places the crests. That gives the scale `s_x = p` and the offset along N.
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
/// Share of the point's weight a sample needs to count towards its start.
const MIN_WEIGHT: f64 = 0.05;

/// What the start changed at one control point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointStart {
    /// The vein-plane normal found, if any.
    pub normal: Option<DVec3>,
    /// The period found along it, mesh units.
    pub period: Option<f64>,
}

/// Sets the rotations (and, when asked, scales and offsets) of `set` from the strokes.
pub fn initialise(
    set: &mut ControlSet,
    observations: &Observations,
    crest: f64,
    rotation_too: bool,
    scale_too: bool,
    offset_too: bool,
) -> Vec<PointStart> {
    let n = observations.control_points;
    let mut out = Vec::with_capacity(n);
    for j in 0..n {
        let mut scatter = DMat3::ZERO;
        let mut normal_sum = DVec3::ZERO;
        let mut count = 0;
        for (i, s) in observations.directions.iter().enumerate() {
            let w = observations.direction_weights[i * n + j];
            if w < MIN_WEIGHT {
                continue;
            }
            let t = s.surface_vector(s.tangent).normalize_or_zero();
            if t == DVec3::ZERO || !t.is_finite() {
                continue;
            }
            scatter += DMat3::from_cols(t * t.x, t * t.y, t * t.z) * w;
            normal_sum += s.normal * w;
            count += 1;
        }
        let point = &mut set.control_points[j];
        let start_rotation = rotation(DVec3::from_array(point.rotation.map(f64::to_radians)));
        let start_normal = start_rotation * DVec3::X;
        if count < 3 {
            out.push(PointStart {
                normal: None,
                period: None,
            });
            continue;
        }
        let mean_normal = normal_sum.normalize_or_zero();
        let trace = scatter.x_axis.x + scatter.y_axis.y + scatter.z_axis.z;
        scatter += DMat3::from_cols(
            mean_normal * mean_normal.x,
            mean_normal * mean_normal.y,
            mean_normal * mean_normal.z,
        ) * (1e-3 * trace);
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
        if rotation_too {
            // R e_x = (cos rz cos ry, sin rz cos ry, −sin ry); the roll rx stays.
            let ry = (-normal.z).clamp(-1.0, 1.0).asin();
            let rz = normal.y.atan2(normal.x);
            point.rotation[1] = ry.to_degrees();
            point.rotation[2] = rz.to_degrees();
        }
        let period = period_along(observations, j, normal);
        if let Some((p, crest_position)) = period {
            if scale_too {
                point.scale[0] = p;
            }
            if offset_too {
                let s = point.scale[0];
                let t = DVec3::from_array(point.offset);
                // φ = N·(P − T)/s ≡ crest at N·P = crest_position: N·T = crest_position − crest·s.
                let along = crest_position - crest * s;
                point.offset = (t - normal * t.dot(normal) + normal * along).to_array();
            }
        }
        out.push(PointStart {
            normal: Some(normal),
            period: period.map(|p| p.0),
        });
    }
    out
}

/// The period of the strokes near control point `j` along `normal`, and the position of
/// one crest along it.
fn period_along(observations: &Observations, j: usize, normal: DVec3) -> Option<(f64, f64)> {
    let n = observations.control_points;
    let mut positions = Vec::new();
    for stroke in &observations.strokes {
        let range = stroke.levels.clone();
        if range.is_empty() {
            continue;
        }
        let weight: f64 = range
            .clone()
            .map(|i| observations.level_weights[i * n + j])
            .sum::<f64>()
            / range.len() as f64;
        if weight < MIN_WEIGHT {
            continue;
        }
        let m = range
            .map(|i| observations.levels[i].position.dot(normal))
            .sum::<f64>()
            / stroke.levels.len() as f64;
        positions.push((m, weight));
    }
    if positions.len() < MIN_STROKES_FOR_PERIOD {
        return None;
    }
    let (lo, hi) = positions
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (m, _)| {
            (lo.min(*m), hi.max(*m))
        });
    let span = hi - lo;
    if !(span > 0.0) {
        return None;
    }
    let total: f64 = positions.iter().map(|p| p.1).sum();
    let coherence = |p: f64| {
        let (mut re, mut im) = (0.0, 0.0);
        for (m, w) in &positions {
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
