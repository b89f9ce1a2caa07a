//! The estimator (`tcf fit`): control-point attributes fitted to annotated photographs by
//! nonlinear least squares on the TCF's own output.

pub mod dataset;
pub mod lm;
pub mod local;
pub mod observations;
pub mod problem;
