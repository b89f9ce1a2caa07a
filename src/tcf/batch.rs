//! Evaluating the TCF at many points at once: the points are split into chunks spread
//! over the rayon pool, each worker reusing one scratch, so nothing is allocated per
//! point. Each point's result depends only on that point, never on the thread count.

use glam::DVec3;
use rayon::prelude::*;

use super::{Evaluation, GradientEvaluation, Scratch, Tcf};

/// Points per parallel task: enough to amortise the task, few enough to balance two
/// cores on a few thousand points.
pub const CHUNK: usize = 512;

impl Tcf {
    /// Evaluates every point of `points` into `out` (same length) in parallel.
    ///
    /// # Panics
    /// If `out.len() != points.len()`.
    pub fn evaluate_batch(&self, points: &[DVec3], out: &mut [Evaluation]) {
        assert_eq!(points.len(), out.len(), "one output per point");
        out.par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each_init(Scratch::default, |scratch, (out, points)| {
                for (o, p) in out.iter_mut().zip(points) {
                    *o = self.evaluate(*p, scratch);
                }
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
