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

/// OBJ text of a UV sphere of radius 1 centred at (0, 0, `centre_z`), `nu` × `nv` quads
/// split into triangles; its vertices are numbered from 1.
#[allow(dead_code)]
pub fn uv_sphere_obj(nu: u32, nv: u32, centre_z: f64) -> String {
    let mut obj = String::new();
    for j in 0..=nv {
        for i in 0..nu {
            let (a, b) = (
                std::f64::consts::TAU * f64::from(i) / f64::from(nu),
                std::f64::consts::PI * (f64::from(j) / f64::from(nv) - 0.5),
            );
            obj += &format!(
                "v {} {} {}\n",
                b.cos() * a.cos(),
                b.cos() * a.sin(),
                centre_z + b.sin()
            );
        }
    }
    for j in 0..nv {
        for i in 0..nu {
            let v = |i: u32, j: u32| j * nu + i % nu + 1;
            obj += &format!(
                "f {} {} {}\nf {} {} {}\n",
                v(i, j),
                v(i + 1, j),
                v(i + 1, j + 1),
                v(i, j),
                v(i + 1, j + 1),
                v(i, j + 1)
            );
        }
    }
    obj
}

/// The COLMAP world-to-camera pose (`R_cw` as a quaternion, `t_cw`) of a camera at
/// `centre` looking at `target`, world z up.
#[allow(dead_code)]
pub fn look_at(centre: DVec3, target: DVec3) -> (glam::DQuat, DVec3) {
    let forward = (target - centre).normalize();
    let right = forward.cross(DVec3::Z).normalize();
    let down = forward.cross(right);
    let r = glam::DMat3::from_cols(right, down, forward).transpose();
    let q = glam::DQuat::from_mat3(&r);
    (q, -(q * centre))
}
