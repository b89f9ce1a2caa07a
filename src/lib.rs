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
//! Conventions (SPEC §1): lengths in the mesh's units, angles in degrees in files and
//! radians inside, colours sRGB in files and linear inside, a right-handed world frame.

// `unsafe` appears only in `tcf::simd`, where run-time CPU dispatch needs it.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod cli;
pub mod colour;
pub mod error;
pub mod geometry;
pub mod io;
pub mod project;
pub mod render;
pub mod tcf;
pub mod texture;

pub use error::{Error, InputError, Result};
