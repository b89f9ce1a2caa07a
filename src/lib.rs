//! # tcf — the texture control function, measured
//!
//! The texture control function (TCF) of Papaioannou, Theoharis and Boehm, "A texture
//! controller" (The Visual Computer, 1998): control points placed on an object, each
//! saying how a procedural texture behaves there, smoothly interpolated everywhere else.
//!
//! The data flow, bottom to top:
//!
//! ```text
//! ControlSet (file: degrees, sRGB)            tcf::control_set
//!   └─ Tcf (radians, linear RGB, SoA)         tcf
//!        ├─ weights w_i(P), ∇w_i              tcf::weights
//!        ├─ attributes A(P) = Σ w_i A_i, ∇A   tcf
//!        ├─ texture space P′ = S⁻¹Rᵀ(P − T)   tcf::texture_space
//!        └─ pattern v(P′, τ), phase φ         texture, texture::noise
//!             └─ colour (1 − v)c1 + v c2      tcf, colour
//! ```
//!
//! Evaluating a control set at a point:
//!
//! ```
//! use std::path::Path;
//! use glam::DVec3;
//! use tcf::tcf::{ControlSet, Scratch, Tcf};
//! use tcf::texture::PatternParams;
//!
//! let set = ControlSet::from_json(
//!     r#"{"control_points": [{"position": [0, 0, 0], "texture": "sine"}]}"#,
//!     Path::new("inline"),
//! )?;
//! let tcf = Tcf::new(&set, PatternParams::default());
//! let mut scratch = Scratch::default(); // reuse it from point to point
//! // On a crest of the sine (x′ = ¼) the value is 1: the colour is colour2, white.
//! let e = tcf.evaluate(DVec3::new(0.25, 0.0, 0.0), &mut scratch);
//! assert!((e.value - 1.0).abs() < 1e-15);
//! assert!((e.colour[0] - 1.0).abs() < 1e-15);
//! # Ok::<(), tcf::InputError>(())
//! ```
//!
//! Conventions (SPEC §1): lengths in the mesh's units, angles in degrees in files and
//! radians inside, colours sRGB in files and linear inside, a right-handed world frame.

// `unsafe` appears only in `tcf::simd`, where run-time CPU dispatch needs it.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod cli;
pub mod colour;
pub mod dataset;
pub mod error;
pub mod export;
pub mod fit;
pub mod geometry;
pub mod io;
pub mod observe;
pub mod project;
pub mod random;
pub mod render;
pub mod simulate;
pub mod tcf;
pub mod texture;
pub mod verify;

pub use error::{Error, InputError, Result};
