//! Evaluating the TCF at many points at once: chunks of points spread over the rayon
//! pool, one scratch per chunk, nothing allocated per point. The results do not depend on
//! the number of threads (each point is evaluated on its own).

use glam::DVec3;
use rayon::prelude::*;

use super::{Evaluation, GradientEvaluation, Scratch, Tcf};

/// Points per parallel task: large enough to amortise the task and the scratch, small
/// enough to balance two cores on a few thousand points.
pub const CHUNK: usize = 1024;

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
