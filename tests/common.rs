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

/// A sphere of radius 1 seen by three 320 × 240 cameras; `controls` and `project` as given.
pub fn sphere_scene(dir: &std::path::Path, controls: &str, project: &str) {
    sphere_scene_with_facets(dir, controls, project, 48);
}

/// [`sphere_scene`] with `around` facets around the equator (and half as many from pole to
/// pole).
pub fn sphere_scene_with_facets(dir: &std::path::Path, controls: &str, project: &str, around: u32) {
    let views = [
        DVec3::new(0.0, -4.0, 0.8),
        DVec3::new(3.5, 1.5, 1.0),
        DVec3::new(-3.0, 2.0, -1.5),
    ];
    sphere_scene_seen_from(
        dir,
        controls,
        project,
        around,
        "1 PINHOLE 320 240 300 300 160 120",
        &views,
    );
}

/// A sphere of radius 1 with `around` facets around the equator, seen through the one
/// camera of `camera` (a `cameras.txt` line) from each of `views`, looking at its centre;
/// `controls` and `project` as given.
pub fn sphere_scene_seen_from(
    dir: &std::path::Path,
    controls: &str,
    project: &str,
    around: u32,
    camera: &str,
    views: &[DVec3],
) {
    let obj = uv_sphere_obj(around, around / 2, 0.0);
    std::fs::write(dir.join("mesh.obj"), obj).unwrap();
    std::fs::write(dir.join("cameras.txt"), format!("{camera}\n")).unwrap();
    let images: String = views
        .iter()
        .enumerate()
        .map(|(i, centre)| {
            image_line(
                i + 1,
                look_at(*centre, DVec3::ZERO),
                &format!("view{i}.png"),
            )
        })
        .collect();
    std::fs::write(dir.join("images.txt"), images).unwrap();
    std::fs::write(dir.join("controls.json"), controls).unwrap();
    std::fs::write(dir.join("project.json"), project).unwrap();
}

/// The two `images.txt` lines of image `id` at COLMAP pose `(q, t)`, camera 1, photograph
/// `name`, with no 2D points.
pub fn image_line(id: usize, (q, t): (glam::DQuat, DVec3), name: &str) -> String {
    format!(
        "{id} {} {} {} {} {} {} {} 1 {name}\n\n",
        q.w, q.x, q.y, q.z, t.x, t.y, t.z
    )
}

pub const SINE: &str = r#"{"order": 2, "control_points": [
  {"position": [1, 0, 0], "texture": "sine", "rotation": [0, 30, 20], "scale": [0.4, 1, 1], "colour1": [0.9, 0.88, 0.85], "colour2": [0.25, 0.25, 0.3]},
  {"position": [-0.5, 0.87, 0], "texture": "sine", "rotation": [0, -40, 110], "scale": [0.35, 1, 1], "colour1": [0.85, 0.85, 0.8], "colour2": [0.2, 0.22, 0.2]},
  {"position": [-0.5, -0.87, 0.2], "texture": "sine", "rotation": [0, 10, -60], "scale": [0.45, 1, 1], "colour1": [0.8, 0.82, 0.85], "colour2": [0.3, 0.2, 0.2]}]}"#;

pub fn simulate(scene: &std::path::Path, out: &std::path::Path) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_tcf"))
        .arg("simulate")
        .arg(scene)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Three sine points with all three angles turned, far from the default start (the roll
/// rx is unseen by a sine; ry and rz 20° to 130° from 0), neighbours 35° to 60° apart.
pub const TURNED: &str = r#"{"order": 2, "control_points": [
  {"position": [1, 0, 0], "texture": "sine", "rotation": [40, 30, 100], "scale": [0.4, 1, 1], "colour1": [0.9, 0.88, 0.85], "colour2": [0.25, 0.25, 0.3]},
  {"position": [-0.5, 0.87, 0], "texture": "sine", "rotation": [-70, 60, 130], "scale": [0.35, 1, 1], "colour1": [0.85, 0.85, 0.8], "colour2": [0.2, 0.22, 0.2]},
  {"position": [-0.5, -0.87, 0.2], "texture": "sine", "rotation": [120, 20, 70], "scale": [0.45, 1, 1], "colour1": [0.8, 0.82, 0.85], "colour2": [0.3, 0.2, 0.2]}]}"#;
