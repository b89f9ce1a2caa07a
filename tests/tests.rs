//! Integration tests, built as one binary.

mod cli;
mod common;
mod corpus;
mod datasets;
mod fit;
mod hard_cases;
mod hard_fits;
mod hard_scenes;
mod observe;
mod properties;
mod ray_casting;
mod real_colmap;
mod real_labelme;
mod real_meshes;
mod reference;
mod render;
mod simulate;
mod verdict;
mod verify;
