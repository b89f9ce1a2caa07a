//! Evaluating the TCF at many points at once: the points are split into chunks spread
//! over the rayon pool, each worker reusing one scratch, so nothing is allocated per
//! point. Each point's result depends only on that point, never on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use super::{Attributes, Evaluation, GradientEvaluation, Scratch, Tcf};

/// Points per parallel task: enough to amortise the task, few enough to balance two
/// cores on a few thousand points.
pub const CHUNK: usize = 512;

/// Control points from which four points share one pass over the attribute table
/// (`Tcf::attributes4`): below it the per-point bookkeeping costs more than the memory
/// traffic saved (measured with `cargo bench --bench tcf_eval`).
pub const FOUR_POINT_MIN: usize = 128;

impl Tcf {
    /// Calls `each(point, attributes)` for every point, in order, with the interpolated
    /// attributes, taking four points at a time where the set is large enough for the
    /// shared pass over the table to pay (see [`FOUR_POINT_MIN`]).
    fn for_each_attributes(
        &self,
        points: &[DVec3],
        scratch: &mut [Scratch; 4],
        mut each: impl FnMut(usize, &Attributes),
    ) {
        let grouped = if self.len() >= FOUR_POINT_MIN {
            points.len() / 4 * 4
        } else {
            0
        };
        for (g, p) in points[..grouped].chunks_exact(4).enumerate() {
            let attributes = self.attributes4([p[0], p[1], p[2], p[3]], scratch);
            for (j, a) in attributes.iter().enumerate() {
                each(4 * g + j, a);
            }
        }
        for (i, p) in points.iter().enumerate().skip(grouped) {
            each(i, &self.attributes(*p, &mut scratch[0]));
        }
    }

    /// The interpolated attributes of every point of `points` into `out` (same length),
    /// in parallel.
    ///
    /// # Panics
    /// If `out.len() != points.len()`.
    pub fn attributes_batch(&self, points: &[DVec3], out: &mut [Attributes]) {
        assert_eq!(points.len(), out.len(), "one output per point");
        out.par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each_init(<[Scratch; 4]>::default, |scratch, (out, points)| {
                self.for_each_attributes(points, scratch, |i, a| out[i] = *a);
            });
    }

    /// Evaluates every point of `points` into `out` (same length) in parallel.
    ///
    /// # Panics
    /// If `out.len() != points.len()`.
    pub fn evaluate_batch(&self, points: &[DVec3], out: &mut [Evaluation]) {
        assert_eq!(points.len(), out.len(), "one output per point");
        out.par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each_init(<[Scratch; 4]>::default, |scratch, (out, points)| {
                self.for_each_attributes(points, scratch, |i, a| {
                    out[i] = self.finish(points[i], a)
                });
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
