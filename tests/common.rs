//! Helpers shared by the integration tests.

use glam::DVec3;
use tcf::tcf::{ControlPoint, ControlSet, Tcf};
use tcf::texture::{PatternParams, TextureKind};

/// A control point with SPEC's defaults at `position`.
pub fn point(position: [f64; 3], texture: TextureKind) -> ControlPoint {
    ControlPoint {
        position,
        texture,
        colour1: [0.0; 3],
        colour2: [1.0; 3],
        turbulence: 0.0,
        scale: [1.0; 3],
        rotation: [0.0; 3],
        offset: [0.0; 3],
        uncertainty: None,
    }
}

/// A validated set of `points` with order `k` and radius `radius`.
pub fn set(points: Vec<ControlPoint>, k: f64, radius: f64) -> ControlSet {
    let set = ControlSet {
        version: 1,
        order: k,
        radius,
        control_points: points,
        fit: None,
    };
    set.validate(std::path::Path::new("test"))
        .expect("test sets are valid");
    set
}

/// Compiles with the default pattern settings.
pub fn compile(set: &ControlSet) -> Tcf {
    Tcf::new(set, PatternParams::default())
}

/// Central-difference gradient of `f` at `p` with step `h`.
pub fn central_gradient(f: impl Fn(DVec3) -> f64, p: DVec3, h: f64) -> DVec3 {
    DVec3::new(
        (f(p + DVec3::X * h) - f(p - DVec3::X * h)) / (2.0 * h),
        (f(p + DVec3::Y * h) - f(p - DVec3::Y * h)) / (2.0 * h),
        (f(p + DVec3::Z * h) - f(p - DVec3::Z * h)) / (2.0 * h),
    )
}

/// The shared data folder beside the project, if present.
#[allow(dead_code)]
pub fn shared_data() -> Option<std::path::PathBuf> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real");
    dir.is_dir().then_some(dir)
}
