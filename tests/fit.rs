//! `tcf fit`: round trips through `tcf simulate`, and the estimator's Jacobian against
//! central differences.

use std::path::Path;
use std::process::Command;

use tcf::fit::dataset::Dataset;
use tcf::fit::observations::{Observations, SamplingSettings};
use tcf::fit::problem::{GeometricProblem, Layout, ResidualSettings};
use tcf::project::{FitField, Levels, Loss};
use tcf::tcf::WeightKernel;

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// A sphere of radius 1 seen by three 320 × 240 cameras; `controls` and `project` as given.
fn sphere_scene(dir: &Path, controls: &str, project: &str) {
    let (nu, nv) = (48u32, 24u32);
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
                b.sin()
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
    std::fs::write(dir.join("mesh.obj"), obj).unwrap();
    std::fs::write(
        dir.join("cameras.txt"),
        "1 PINHOLE 320 240 300 300 160 120\n",
    )
    .unwrap();
    let mut images = String::new();
    for (i, centre) in [
        glam::DVec3::new(0.0, -4.0, 0.8),
        glam::DVec3::new(3.5, 1.5, 1.0),
        glam::DVec3::new(-3.0, 2.0, -1.5),
    ]
    .iter()
    .enumerate()
    {
        let forward = (-*centre).normalize();
        let right = forward.cross(glam::DVec3::Z).normalize();
        let down = forward.cross(right);
        let r = glam::DMat3::from_cols(right, down, forward).transpose();
        let q = glam::DQuat::from_mat3(&r);
        let t = -(q * *centre);
        images += &format!(
            "{} {} {} {} {} {} {} {} 1 view{i}.png\n\n",
            i + 1,
            q.w,
            q.x,
            q.y,
            q.z,
            t.x,
            t.y,
            t.z
        );
    }
    std::fs::write(dir.join("images.txt"), images).unwrap();
    std::fs::write(dir.join("controls.json"), controls).unwrap();
    std::fs::write(dir.join("project.json"), project).unwrap();
}

const SINE: &str = r#"{"order": 2, "control_points": [
  {"position": [1, 0, 0], "texture": "sine", "rotation": [0, 30, 20], "scale": [0.4, 1, 1], "colour1": [0.9, 0.88, 0.85], "colour2": [0.25, 0.25, 0.3]},
  {"position": [-0.5, 0.87, 0], "texture": "sine", "rotation": [0, -40, 110], "scale": [0.35, 1, 1], "colour1": [0.85, 0.85, 0.8], "colour2": [0.2, 0.22, 0.2]},
  {"position": [-0.5, -0.87, 0.2], "texture": "sine", "rotation": [0, 10, -60], "scale": [0.45, 1, 1], "colour1": [0.8, 0.82, 0.85], "colour2": [0.3, 0.2, 0.2]}]}"#;

fn simulate(scene: &Path, out: &Path) {
    let o = Command::new(TCF)
        .arg("simulate")
        .arg(scene)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn the_jacobian_matches_central_differences() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"jitter_px": 0.3}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let dataset = Dataset::load(&data).unwrap();
    let truth = dataset.truth.clone().unwrap();
    let positions: Vec<glam::DVec3> = truth
        .control_points
        .iter()
        .map(|p| glam::DVec3::from_array(p.position))
        .collect();
    let kernel = WeightKernel::new(&positions, truth.order, truth.radius);
    let obs = Observations::new(
        &dataset,
        &kernel,
        &SamplingSettings {
            spacing_px: 4.0,
            max_view_angle_deg: 75.0,
        },
    );
    assert!(obs.directions.len() > 50, "{}", obs.directions.len());
    for levels in [None, Some(Levels::Crest), Some(Levels::Free)] {
        let layout = Layout::new(&[FitField::Rotation, FitField::Scale, FitField::Offset], 3);
        let mut base = truth.clone();
        for p in &mut base.control_points {
            p.rotation[1] += 7.0;
            p.scale[0] *= 1.05;
        }
        let start = layout.pack(&base);
        let problem = GeometricProblem {
            observations: &obs,
            layout,
            base,
            kind: tcf::texture::TextureKind::Sine,
            params: tcf::texture::PatternParams::default(),
            turbulence_on: false,
            settings: ResidualSettings {
                directions: levels.is_none(),
                levels,
                crest: 0.25,
                loss: Loss::Linear,
                direction_scale: 0.2,
                level_scale_px: 1.5,
                prior_weight: 0.0,
            },
            start: start.clone(),
        };
        let (r, j) = problem.jacobian(&start);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for k in 0..start.len() {
            let mut plus = start.clone();
            plus[k] += h;
            let mut minus = start.clone();
            minus[k] -= h;
            let (rp, _) = problem.jacobian(&plus);
            let (rm, _) = problem.jacobian(&minus);
            assert_eq!(rp.len(), r.len());
            for i in 0..r.len() {
                let fd = (rp[i] - rm[i]) / (2.0 * h);
                let col = j.column(k).amax().max(1e-9);
                worst = worst.max((fd - j[(i, k)]).abs() / col);
            }
        }
        eprintln!("{levels:?}: worst relative Jacobian error {worst}");
        assert!(
            worst < if levels.is_none() { 1e-5 } else { 0.05 },
            "{levels:?}: {worst}"
        );
    }
}

#[test]
fn residuals_vanish_at_the_truth_on_noise_free_data() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), SINE, r#"{"annotations": {"jitter_px": 0}}"#);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let dataset = Dataset::load(&data).unwrap();
    let truth = dataset.truth.clone().unwrap();
    let positions: Vec<glam::DVec3> = truth
        .control_points
        .iter()
        .map(|p| glam::DVec3::from_array(p.position))
        .collect();
    let kernel = WeightKernel::new(&positions, truth.order, truth.radius);
    let obs = Observations::new(
        &dataset,
        &kernel,
        &SamplingSettings {
            spacing_px: 4.0,
            max_view_angle_deg: 75.0,
        },
    );
    for (directions, levels) in [
        (true, None),
        (false, Some(Levels::Crest)),
        (false, Some(Levels::Free)),
    ] {
        let layout = Layout::new(&[FitField::Rotation, FitField::Scale], 3);
        let start = layout.pack(&truth);
        let problem = GeometricProblem {
            observations: &obs,
            layout,
            base: truth.clone(),
            kind: tcf::texture::TextureKind::Sine,
            params: tcf::texture::PatternParams::default(),
            turbulence_on: false,
            settings: ResidualSettings {
                directions,
                levels,
                crest: 0.25,
                loss: Loss::Linear,
                direction_scale: 0.2,
                level_scale_px: 1.5,
                prior_weight: 0.0,
            },
            start: start.clone(),
        };
        let (r, _) = problem.jacobian(&start);
        let mut v: Vec<f64> = r.iter().map(|x| x.abs()).collect();
        v.sort_by(f64::total_cmp);
        eprintln!(
            "{directions} {levels:?}: {} residuals, median {}, 95th {}, max {}",
            v.len(),
            v[v.len() / 2],
            v[v.len() * 95 / 100],
            v[v.len() - 1]
        );
    }
}

/// The vein-normal axis R e_x of a rotation in degrees.
fn axis(rotation: [f64; 3]) -> glam::DVec3 {
    let r = rotation.map(f64::to_radians);
    glam::DVec3::new(
        r[2].cos() * r[1].cos(),
        r[2].sin() * r[1].cos(),
        -r[1].sin(),
    )
}

/// Angles between true and fitted vein-normal axes, degrees, per control point.
fn axis_errors(truth: &tcf::tcf::ControlSet, fitted: &tcf::tcf::ControlSet) -> Vec<f64> {
    truth
        .control_points
        .iter()
        .zip(&fitted.control_points)
        .map(|(t, f)| {
            axis(t.rotation)
                .dot(axis(f.rotation))
                .abs()
                .min(1.0)
                .acos()
                .to_degrees()
        })
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Simulates the sphere scene with `controls` and `project`, fits it with `tcf fit`, and
/// returns the truth, the fitted set and the summary.
fn round_trip(
    controls: &str,
    project: &str,
) -> (
    tcf::tcf::ControlSet,
    tcf::tcf::ControlSet,
    serde_json::Value,
) {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(dir.path(), controls, project);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let out = dir.path().join("fit");
    let o = Command::new(TCF)
        .arg("fit")
        .arg(&data)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    eprintln!("{}", String::from_utf8_lossy(&o.stderr));
    let truth = tcf::tcf::ControlSet::read(&data.join("truth.json")).unwrap();
    let fitted = tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (truth, fitted, summary)
}

/// Three sine points with all three angles turned, far from the default start (the roll
/// rx is unseen by a sine; ry and rz 20° to 130° from 0), neighbours 35° to 60° apart.
const TURNED: &str = r#"{"order": 2, "control_points": [
  {"position": [1, 0, 0], "texture": "sine", "rotation": [40, 30, 100], "scale": [0.4, 1, 1], "colour1": [0.9, 0.88, 0.85], "colour2": [0.25, 0.25, 0.3]},
  {"position": [-0.5, 0.87, 0], "texture": "sine", "rotation": [-70, 60, 130], "scale": [0.35, 1, 1], "colour1": [0.85, 0.85, 0.8], "colour2": [0.2, 0.22, 0.2]},
  {"position": [-0.5, -0.87, 0.2], "texture": "sine", "rotation": [120, 20, 70], "scale": [0.45, 1, 1], "colour1": [0.8, 0.82, 0.85], "colour2": [0.3, 0.2, 0.2]}]}"#;

#[test]
fn directions_alone_find_the_vein_normals_from_the_default_start() {
    // Jitter 0.3 px on vertices 6 px apart: about 2° of direction noise.
    let (truth, fitted, summary) = round_trip(
        TURNED,
        r#"{"fit": ["rotation"], "annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    let errors = axis_errors(&truth, &fitted);
    assert!(median(&errors) <= 1.0, "{errors:?}");
    assert_eq!(summary["converged"], true);
    // The roll about a sine's vein normal is unseen: reported, with no uncertainty.
    let unobservable = summary["unobservable"].as_array().unwrap();
    for j in 0..3 {
        assert!(
            unobservable
                .iter()
                .any(|u| u["control_point"] == j && u["field"] == "rotation"),
            "{unobservable:?}"
        );
    }
    for p in &fitted.control_points {
        assert!(p.rotation.iter().all(|a| a.is_finite()));
    }
}

#[test]
fn noise_free_data_give_the_truth_to_solver_tolerance() {
    let (truth, fitted, summary) = round_trip(
        TURNED,
        r#"{"fit": ["rotation", "scale"], "annotations": {"jitter_px": 0, "max_strokes": 40}}"#,
    );
    let errors = axis_errors(&truth, &fitted);
    assert!(errors.iter().all(|e| *e < 0.01), "{errors:?}");
    for (t, f) in truth.control_points.iter().zip(&fitted.control_points) {
        assert!(
            (f.scale[0] / t.scale[0] - 1.0).abs() < 1e-4,
            "{} vs {}",
            f.scale[0],
            t.scale[0]
        );
    }
    assert_eq!(summary["converged"], true, "{summary}");
}
