//! Control points for a dataset without `controls.json`: placed over the annotated
//! surface by farthest-point sampling, with SPEC's defaults.

use glam::DVec3;

use crate::tcf::control_set::CONTROL_SET_VERSION;
use crate::tcf::{ControlPoint, ControlSet};
use crate::texture::TextureKind;

/// Control points placed by farthest-point sampling over the annotated surface, with
/// SPEC's defaults and a radius of the mean nearest-neighbour spacing.
pub fn place_control_points(observations_positions: &[DVec3], count: usize) -> ControlSet {
    let mut chosen: Vec<DVec3> = Vec::new();
    if let Some(first) = observations_positions.first() {
        let centroid = observations_positions
            .iter()
            .fold(DVec3::ZERO, |a, p| a + *p)
            / observations_positions.len() as f64;
        let start = observations_positions
            .iter()
            .min_by(|a, b| a.distance(centroid).total_cmp(&b.distance(centroid)))
            .copied()
            .unwrap_or(*first);
        chosen.push(start);
        let mut nearest: Vec<f64> = observations_positions
            .iter()
            .map(|p| p.distance(start))
            .collect();
        while chosen.len() < count {
            let (i, d) = nearest.iter().enumerate().fold((0, -1.0), |best, (i, d)| {
                if *d > best.1 { (i, *d) } else { best }
            });
            if d <= 0.0 {
                break;
            }
            let p = observations_positions[i];
            chosen.push(p);
            for (n, q) in nearest.iter_mut().zip(observations_positions) {
                *n = n.min(q.distance(p));
            }
        }
    }
    let spacing = if chosen.len() > 1 {
        chosen
            .iter()
            .map(|p| {
                chosen
                    .iter()
                    .filter(|q| *q != p)
                    .map(|q| q.distance(*p))
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / chosen.len() as f64
    } else {
        1.0
    };
    ControlSet {
        version: CONTROL_SET_VERSION,
        order: 2.0,
        radius: if spacing.is_finite() && spacing > 0.0 {
            spacing
        } else {
            1.0
        },
        control_points: chosen
            .into_iter()
            .map(|p| ControlPoint {
                position: p.to_array(),
                texture: TextureKind::default(),
                colour1: [0.0; 3],
                colour2: [1.0; 3],
                turbulence: 0.0,
                scale: [1.0; 3],
                rotation: [0.0; 3],
                offset: [0.0; 3],
                uncertainty: None,
            })
            .collect(),
        fit: None,
    }
}
