//! Strokes that trace the same vein. A team of annotators, or one person going over a
//! photograph twice, draws some veins more than once. Each tracing is the same vein seen
//! again with fresh hand noise: counted separately, a vein would weigh as often as it was
//! drawn (against the pixels and the other veins), and its samples, and so the fit's time,
//! would grow as much. Merged, a vein counts once, along the mean of its tracings.
//!
//! Two strokes of one photograph trace the same vein when the vertices of each lie within
//! `solver.same_vein_px` of the other's polyline in RMS, and none farther than
//! [`MAX_DISTANCE_TOLERANCES`] times that (pixels): the RMS bears the hand's noise on every
//! vertex (two tracings with 1.5 px of it differ by 1.5 √2 ≈ 2.1 px in RMS, a single
//! vertex by more), the bound keeps apart strokes that fork. A stroke joins the first vein
//! whose first stroke it traces so (greedy, in file order: deterministic); a stroke along
//! only part of another is kept apart. The merged polyline has the first stroke's vertices,
//! each averaged with the points at the same share of arc length along the others (each
//! turned to run the first's way).

use glam::DVec2;

/// No vertex of a stroke tracing the same vein as another lies farther from it than this
/// many times `solver.same_vein_px`.
pub const MAX_DISTANCE_TOLERANCES: f64 = 3.0;

/// One vein as traced in one photograph.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracing {
    /// The strokes that trace it, indices in the photograph's file, in order: the first
    /// is the one the others joined.
    pub strokes: Vec<usize>,
    /// The mean of the tracings, pixels (the first stroke's own vertices when alone).
    pub points: Vec<DVec2>,
}

/// The veins `strokes` (one photograph's, pixels) trace, in the order of their first
/// strokes; `tolerance_px` ≤ 0 (or not finite) merges nothing.
pub fn tracings(strokes: &[Vec<DVec2>], tolerance_px: f64) -> Vec<Tracing> {
    let merge = tolerance_px.is_finite() && tolerance_px > 0.0;
    let far = MAX_DISTANCE_TOLERANCES * tolerance_px;
    let boxes: Vec<(DVec2, DVec2)> = strokes.iter().map(|s| bounds(s)).collect();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (k, stroke) in strokes.iter().enumerate() {
        let joined = merge
            .then(|| {
                groups.iter().position(|group| {
                    let first = group[0];
                    within_bounds(boxes[k], boxes[first], far)
                        && within(stroke, &strokes[first], tolerance_px)
                        && within(&strokes[first], stroke, tolerance_px)
                })
            })
            .flatten();
        match joined {
            Some(g) => groups[g].push(k),
            None => groups.push(vec![k]),
        }
    }
    groups
        .into_iter()
        .map(|group| Tracing {
            points: mean_tracing(strokes, &group),
            strokes: group,
        })
        .collect()
}

/// The smallest and largest corner of the box around `points`.
fn bounds(points: &[DVec2]) -> (DVec2, DVec2) {
    points.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

/// Whether each box lies within the other grown by `tolerance` (needed for every vertex of
/// each stroke to lie within it of the other).
fn within_bounds(a: (DVec2, DVec2), b: (DVec2, DVec2), tolerance: f64) -> bool {
    let t = DVec2::splat(tolerance);
    let inside = |(lo, hi): (DVec2, DVec2), (olo, ohi): (DVec2, DVec2)| {
        lo.cmpge(olo - t).all() && hi.cmple(ohi + t).all()
    };
    inside(a, b) && inside(b, a)
}

/// Whether the vertices of `points` lie within `tolerance` of the polyline `line` in RMS,
/// none farther than [`MAX_DISTANCE_TOLERANCES`] times it.
fn within(points: &[DVec2], line: &[DVec2], tolerance: f64) -> bool {
    let far = MAX_DISTANCE_TOLERANCES * tolerance;
    let mut squares = 0.0;
    for p in points {
        let d = distance_to_polyline(*p, line);
        if d > far {
            return false;
        }
        squares += d * d;
    }
    squares <= tolerance * tolerance * points.len() as f64
}

/// Distance from `p` to the polyline `line` (to its one point when it has one).
fn distance_to_polyline(p: DVec2, line: &[DVec2]) -> f64 {
    if line.len() == 1 {
        return p.distance(line[0]);
    }
    line.windows(2)
        .map(|chord| {
            let (a, b) = (chord[0], chord[1]);
            let ab = b - a;
            let length2 = ab.length_squared();
            let t = if length2 > 0.0 {
                ((p - a).dot(ab) / length2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            p.distance(a + ab * t)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Arc length at each vertex of `points`, as a share of the whole (the vertex's share of
/// the count where the polyline has no length).
fn arc_shares(points: &[DVec2]) -> Vec<f64> {
    let mut lengths = Vec::with_capacity(points.len());
    let mut travelled = 0.0;
    for (k, p) in points.iter().enumerate() {
        if k > 0 {
            travelled += points[k - 1].distance(*p);
        }
        lengths.push(travelled);
    }
    let last = points.len().saturating_sub(1).max(1) as f64;
    if travelled > 0.0 {
        lengths.iter().map(|l| l / travelled).collect()
    } else {
        (0..points.len()).map(|k| k as f64 / last).collect()
    }
}

/// The point at share `t` ∈ [0, 1] of the arc length along `points` (shares `shares`).
fn at_share(points: &[DVec2], shares: &[f64], t: f64) -> DVec2 {
    let after = shares
        .partition_point(|&s| s < t)
        .clamp(1, points.len() - 1);
    let (s0, s1) = (shares[after - 1], shares[after]);
    let u = if s1 > s0 {
        ((t - s0) / (s1 - s0)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    points[after - 1].lerp(points[after], u)
}

/// The mean of the strokes `group` (indices into `strokes`): the first's vertices, each
/// averaged with the points at its share of arc length along the others, each turned to
/// run the first's way.
fn mean_tracing(strokes: &[Vec<DVec2>], group: &[usize]) -> Vec<DVec2> {
    let first = &strokes[group[0]];
    if group.len() == 1 || first.len() < 2 {
        return first.clone();
    }
    let shares = arc_shares(first);
    let mut sums = first.clone();
    for &k in &group[1..] {
        let stroke = &strokes[k];
        let (start, end) = (first[0], first[first.len() - 1]);
        let (s, e) = (stroke[0], stroke[stroke.len() - 1]);
        let turned = start.distance(e) + end.distance(s) < start.distance(s) + end.distance(e);
        let oriented: Vec<DVec2> = if turned {
            stroke.iter().rev().copied().collect()
        } else {
            stroke.clone()
        };
        let other = arc_shares(&oriented);
        for (sum, t) in sums.iter_mut().zip(&shares) {
            *sum += at_share(&oriented, &other, *t);
        }
    }
    let n = group.len() as f64;
    sums.into_iter().map(|s| s / n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(from: DVec2, to: DVec2, vertices: usize) -> Vec<DVec2> {
        (0..vertices)
            .map(|k| from.lerp(to, k as f64 / (vertices - 1) as f64))
            .collect()
    }

    #[test]
    fn tracings_of_one_vein_merge_into_their_mean() {
        let vein = line(DVec2::new(10.0, 10.0), DVec2::new(110.0, 30.0), 11);
        let up: Vec<DVec2> = vein.iter().map(|p| *p + DVec2::new(0.0, 1.0)).collect();
        // Drawn the other way, a pixel below, with its own vertices.
        let down: Vec<DVec2> = line(DVec2::new(110.0, 29.0), DVec2::new(10.0, 9.0), 7);
        let other_vein = line(DVec2::new(10.0, 40.0), DVec2::new(110.0, 60.0), 11);
        let strokes = vec![up, other_vein.clone(), down];
        let veins = tracings(&strokes, 3.0);
        assert_eq!(veins.len(), 2);
        assert_eq!(veins[0].strokes, [0, 2]);
        assert_eq!(veins[1].strokes, [1]);
        assert_eq!(veins[1].points, other_vein);
        assert_eq!(veins[0].points.len(), 11);
        for (mean, truth) in veins[0].points.iter().zip(&vein) {
            assert!(mean.distance(*truth) < 1e-9, "{mean} against {truth}");
        }
    }

    #[test]
    fn strokes_apart_along_part_of_a_vein_or_forking_stay_apart() {
        let vein = line(DVec2::ZERO, DVec2::new(100.0, 0.0), 21);
        let beside: Vec<DVec2> = vein.iter().map(|p| *p + DVec2::new(0.0, 3.5)).collect();
        let half = line(DVec2::ZERO, DVec2::new(50.0, 0.0), 11);
        // Along the vein, then turning off at its end to 12 px from it: within the
        // tolerance in RMS (2.6 px), its last vertex beyond three times it.
        let mut fork = vein.clone();
        fork[20].y = 12.0;
        let strokes = vec![vein.clone(), beside, half, fork];
        let veins = tracings(&strokes, 3.5);
        assert_eq!(veins.len(), 3, "{veins:?}");
        assert_eq!(veins[0].strokes, [0, 1]);
        assert_eq!(tracings(&strokes, 3.0).len(), 4);
        // Hand noise on every vertex: one vertex in five 4 px off, the others on the vein.
        let mut noisy = vein.clone();
        for p in noisy.iter_mut().step_by(5) {
            p.y += 4.0;
        }
        assert_eq!(tracings(&[vein.clone(), noisy], 3.0).len(), 1);
        // No tolerance: nothing merges, even identical strokes.
        assert_eq!(tracings(&[vein.clone(), vein.clone()], 0.0).len(), 2);
        assert_eq!(tracings(&[vein.clone(), vein], f64::NAN).len(), 2);
    }

    #[test]
    fn strokes_of_no_length_merge_without_dividing_by_it() {
        let dot = vec![DVec2::new(5.0, 5.0); 3];
        let near = vec![DVec2::new(5.0, 6.0); 2];
        let veins = tracings(&[dot, near], 2.0);
        assert_eq!(veins.len(), 1);
        for p in &veins[0].points {
            assert!(
                (p.y - 5.5).abs() < 1e-12 && (p.x - 5.0).abs() < 1e-12,
                "{p}"
            );
        }
    }
}
