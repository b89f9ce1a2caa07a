//! Synthetic datasets: photographs and annotations made from a known control set.

pub mod camera_effects;
pub mod crests;
pub mod random;
