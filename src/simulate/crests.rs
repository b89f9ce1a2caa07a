//! Vein crests in an image: the curves where the phase seen at each pixel reaches a crest
//! level, `φ ≡ c (mod 1)` (SPEC §4: `c = ¼` for sine and marble), traced as polylines in
//! pixel coordinates (pixel centres at half-integers, +y down).
//!
//! The field traced is `g = (φ − c) − round(φ − c)`, the signed phase distance to the
//! nearest crest: it is linear in φ, so linear interpolation between pixel centres finds
//! the crossing exactly where φ is locally linear, and it jumps by 1 half way between
//! crests, where no crossing is taken. Squares with a pixel of unknown phase (background,
//! or a texture without one) are skipped, so strokes stop at silhouettes.

use std::collections::HashMap;

use glam::DVec2;

/// Largest difference of `g` between two neighbouring pixels that is taken as continuous;
/// above it the pair straddles the jump between crests.
const MAX_STEP: f64 = 0.25;

/// A point on an edge of the pixel grid: (first pixel index, horizontal?) identifies it.
type EdgeKey = (usize, bool);

/// Traces the crest curves of a `width × height` phase image (`None`: unknown) at level
/// `crest`, as polylines of at least two points in pixel coordinates.
pub fn trace(phase: &[Option<f64>], width: usize, height: usize, crest: f64) -> Vec<Vec<DVec2>> {
    let g = |i: usize| phase[i].map(|p| (p - crest) - (p - crest).round());
    let centre = |i: usize| DVec2::new((i % width) as f64 + 0.5, (i / width) as f64 + 0.5);
    // The crossing on the edge between pixels a and b, if g changes sign continuously there.
    let crossing = |a: usize, b: usize| -> Option<DVec2> {
        let (ga, gb) = (g(a)?, g(b)?);
        if (ga - gb).abs() > MAX_STEP || (ga < 0.0) == (gb < 0.0) {
            return None;
        }
        let t = ga / (ga - gb);
        Some(centre(a).lerp(centre(b), t))
    };
    // Segments of marching squares, each joining two edge crossings of one square.
    let mut points: HashMap<EdgeKey, DVec2> = HashMap::new();
    let mut neighbours: HashMap<EdgeKey, Vec<EdgeKey>> = HashMap::new();
    for y in 0..height.saturating_sub(1) {
        for x in 0..width.saturating_sub(1) {
            let i = y * width + x;
            let corners = [i, i + 1, i + width, i + width + 1];
            if corners.iter().any(|&c| g(c).is_none()) {
                continue;
            }
            // Edges: top (i, i+1), bottom (i+w, i+w+1), left (i, i+w), right (i+1, i+w+1).
            let edges = [
                ((i, true), i, i + 1),
                ((i + width, true), i + width, i + width + 1),
                ((i, false), i, i + width),
                ((i + 1, false), i + 1, i + width + 1),
            ];
            let found: Vec<EdgeKey> = edges
                .iter()
                .filter_map(|&(key, a, b)| {
                    let p = crossing(a, b)?;
                    points.insert(key, p);
                    Some(key)
                })
                .collect();
            // Two crossings make a segment; four (a saddle) pair by the square's centre value.
            let pairs: Vec<(EdgeKey, EdgeKey)> = match found.as_slice() {
                [a, b] => vec![(*a, *b)],
                [top, bottom, left, right] => {
                    let mean = corners.iter().filter_map(|&c| g(c)).sum::<f64>() / 4.0;
                    let top_left_positive = g(i).is_some_and(|v| v >= 0.0);
                    if (mean >= 0.0) == top_left_positive {
                        vec![(*top, *right), (*bottom, *left)]
                    } else {
                        vec![(*top, *left), (*bottom, *right)]
                    }
                }
                _ => Vec::new(),
            };
            for (a, b) in pairs {
                neighbours.entry(a).or_default().push(b);
                neighbours.entry(b).or_default().push(a);
            }
        }
    }
    chain(&points, &neighbours)
}

/// Joins segments sharing edge points into polylines, starting from ends (then closed loops).
fn chain(
    points: &HashMap<EdgeKey, DVec2>,
    neighbours: &HashMap<EdgeKey, Vec<EdgeKey>>,
) -> Vec<Vec<DVec2>> {
    let mut keys: Vec<EdgeKey> = neighbours.keys().copied().collect();
    // Ends first, in a fixed order, so the output does not depend on hashing.
    keys.sort_by_key(|k| (neighbours[k].len() != 1, *k));
    let mut used: std::collections::HashSet<(EdgeKey, EdgeKey)> = std::collections::HashSet::new();
    let mut lines = Vec::new();
    for start in keys {
        for &first in &neighbours[&start] {
            if used.contains(&(start, first)) {
                continue;
            }
            let mut line = vec![points[&start]];
            let (mut previous, mut current) = (start, first);
            loop {
                used.insert((previous, current));
                used.insert((current, previous));
                line.push(points[&current]);
                let next = neighbours[&current]
                    .iter()
                    .copied()
                    .find(|n| !used.contains(&(current, *n)));
                match next {
                    Some(n) => {
                        previous = current;
                        current = n;
                    }
                    None => break,
                }
            }
            if line.len() >= 2 {
                lines.push(line);
            }
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_veins_are_found_exactly() {
        // φ = x_centre / 10: crests φ ≡ ¼ at x = 2.5, 12.5, 22.5, 32.5 (pixel coordinates).
        let (w, h) = (40, 12);
        let phase: Vec<Option<f64>> = (0..w * h)
            .map(|i| Some(((i % w) as f64 + 0.5) / 10.0))
            .collect();
        let lines = trace(&phase, w, h, 0.25);
        assert_eq!(lines.len(), 4, "{lines:?}");
        for line in &lines {
            let x = line[0].x;
            assert!(
                [2.5, 12.5, 22.5, 32.5].iter().any(|c| (x - c).abs() < 1e-9),
                "{x}"
            );
            assert!(line.iter().all(|p| (p.x - x).abs() < 1e-9));
            // The line spans the image between the first and last pixel centres.
            let (lo, hi) = line
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p.y), hi.max(p.y))
                });
            assert!(
                (lo - 0.5).abs() < 1e-9 && (hi - (h as f64 - 0.5)).abs() < 1e-9,
                "{lo} {hi}"
            );
        }
    }

    #[test]
    fn rings_close_and_unknown_pixels_cut_strokes() {
        // φ = r / 5 around the centre: crests are circles r = 5(n + ¼).
        let (w, h) = (64, 64);
        let phase: Vec<Option<f64>> = (0..w * h)
            .map(|i| {
                let p = DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5) - DVec2::splat(32.0);
                Some(p.length() / 5.0)
            })
            .collect();
        let lines = trace(&phase, w, h, 0.25);
        let ring = lines
            .iter()
            .find(|l| (l[0].distance(DVec2::splat(32.0)) - 6.25).abs() < 0.2)
            .expect("the r = 6.25 ring");
        assert!(
            ring.first().unwrap().distance(*ring.last().unwrap()) < 1e-9,
            "closed"
        );
        assert!(
            ring.iter()
                .all(|p| (p.distance(DVec2::splat(32.0)) - 6.25).abs() < 0.05)
        );
        // Unknown pixels (a background column) split the strokes that cross them.
        let mut cut = phase.clone();
        (0..h).for_each(|y| cut[y * w + 32] = None);
        let cut_lines = trace(&cut, w, h, 0.25);
        assert!(cut_lines.len() > lines.len());
        assert!(
            cut_lines
                .iter()
                .flatten()
                .all(|p| (p.x - 32.5).abs() >= 0.5)
        );
    }
}
