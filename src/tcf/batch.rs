//! Evaluating the TCF at many points at once: [`LANES`] points at a time share one pass over
//! the control points, vectorised across the points ([`Tcf::attributes_lanes`]). Batches are
//! split into chunks spread over the rayon pool, each worker reusing one scratch, so
//! nothing is allocated per point. Each point's result depends only on that point (and
//! where it falls in its group of lanes, to rounding), never on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use super::{Attributes, Evaluation, GradientEvaluation, LANES, MAX_ATTRIBUTES, Scratch, Tcf};

/// Points per parallel task: enough to amortise the task, few enough to balance two
/// cores on a few thousand points.
pub const CHUNK: usize = 512;

impl Tcf {
    /// The interpolated attributes of every point of `points` into `out` (same length),
    /// in parallel.
    ///
    /// # Panics
    /// If `out.len() != points.len()`.
    pub fn attributes_batch(&self, points: &[DVec3], out: &mut [Attributes]) {
        assert_eq!(points.len(), out.len(), "one output per point");
        out.par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each_init(Scratch::default, |scratch, (out, points)| {
                for (out, points) in out.chunks_mut(LANES).zip(points.chunks(LANES)) {
                    self.attributes_lanes(points, scratch, out);
                }
            });
    }

    /// Evaluates every point of `points` into `out` (same length) on this thread, for
    /// callers that spread their own work (the renderer, row by row).
    ///
    /// # Panics
    /// If `out.len() != points.len()`.
    pub fn evaluate_many(&self, points: &[DVec3], out: &mut [Evaluation], scratch: &mut Scratch) {
        assert_eq!(points.len(), out.len(), "one output per point");
        let mut attributes = [Attributes {
            values: [0.0; MAX_ATTRIBUTES],
        }; LANES];
        for (out, points) in out.chunks_mut(LANES).zip(points.chunks(LANES)) {
            let lanes = &mut attributes[..points.len()];
            self.attributes_lanes(points, scratch, lanes);
            for ((o, a), p) in out.iter_mut().zip(lanes.iter()).zip(points) {
                *o = self.finish(*p, a);
            }
        }
    }

    /// Evaluates every point of `points` into `out` (same length) in parallel.
    ///
    /// # Panics
    /// If `out.len() != points.len()`.
    pub fn evaluate_batch(&self, points: &[DVec3], out: &mut [Evaluation]) {
        assert_eq!(points.len(), out.len(), "one output per point");
        out.par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each_init(Scratch::default, |scratch, (out, points)| {
                self.evaluate_many(points, out, scratch)
            });
    }

    /// As [`Self::evaluate_batch`], with phase and gradients.
    ///
    /// # Panics
    /// If `out.len() != points.len()`.
    pub fn evaluate_batch_with_gradient(&self, points: &[DVec3], out: &mut [GradientEvaluation]) {
        assert_eq!(points.len(), out.len(), "one output per point");
        out.par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each_init(Scratch::default, |scratch, (out, points)| {
                for (o, p) in out.iter_mut().zip(points) {
                    *o = self.evaluate_with_gradient(*p, scratch);
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tcf::{ControlPoint, ControlSet};
    use crate::texture::{PatternParams, TextureKind};

    fn set(n: usize, order: f64, mixed: bool) -> Tcf {
        let kinds = [TextureKind::Sine, TextureKind::Wood, TextureKind::Checker];
        let control_points = (0..n)
            .map(|i| {
                let t = i as f64;
                ControlPoint {
                    position: [(t * 1.3).sin() * 3.0, (t * 0.7).cos() * 2.0, t * 0.2],
                    texture: if mixed {
                        kinds[i % 3]
                    } else {
                        TextureKind::Sine
                    },
                    colour1: [0.9, 0.1 * (t % 7.0), 0.3],
                    colour2: [0.2, 0.5, 0.05 * t],
                    turbulence: 0.1 * t,
                    scale: [1.0 + 0.1 * t, 0.5, 2.0],
                    rotation: [10.0 * t, -20.0 * t, 400.0 - t],
                    offset: [0.0, 0.1 * t, 0.0],
                    uncertainty: None,
                }
            })
            .collect();
        let set = ControlSet {
            version: 1,
            order,
            radius: 1.5,
            control_points,
            fit: None,
        };
        Tcf::new(&set, PatternParams::default())
    }

    #[test]
    fn lanes_give_the_attributes_of_one_point_at_a_time() {
        for (n, order, mixed) in [
            (1, 2.0, false),
            (3, 2.5, true),
            (5, 1.3, false),
            (37, 0.7, true),
            (40, 3.75, false),
            (8, 40.0, false),
            (37, 0.5, true),
            (37, 2.0, false),
            (200, 3.0, false),
        ] {
            let tcf = set(n, order, mixed);
            let mut points: Vec<DVec3> = (0..21)
                .map(|i| {
                    let t = i as f64;
                    DVec3::new((t * 0.37).sin() * 4.0, t * 0.2 - 2.0, (t * 0.11).cos())
                })
                .collect();
            // On a control point, far from all of them (the lanes' near regime is not exact
            // there), and both in one group of lanes.
            points[2] = DVec3::new(0.0, 2.0, 0.0);
            points[5] = DVec3::new(4e7, -3e8, 1e9);
            points[6] = DVec3::splat(1e12);
            points[7] = DVec3::new(1e155, 0.0, -1e300);
            let mut out = vec![tcf.attributes(DVec3::ZERO, &mut Scratch::default()); points.len()];
            tcf.attributes_batch(&points, &mut out);
            let mut scratch = Scratch::default();
            for (p, batch) in points.iter().zip(&out) {
                let single = tcf.attributes(*p, &mut scratch);
                assert!(batch.values.iter().all(|v| v.is_finite()), "{p}");
                for (a, b) in batch.values.iter().zip(&single.values) {
                    assert!(
                        (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                        "n {n}, k {order}, at {p}: {a} against {b}"
                    );
                }
            }
        }
    }
}
