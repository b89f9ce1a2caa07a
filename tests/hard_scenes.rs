//! The hard scenes of `data/scenes/`, small: a stele-like slab whose sine veins cut every
//! face obliquely, scales 2× apart between its points (with strokes and without), and a
//! turbulent drum whose veins wind between its points, fitted from the default start with
//! vein angles other than the scene's own. `scripts/hard_round_trips.py` runs them whole, on
//! five seeds.

use std::path::Path;
use std::process::Command;

use crate::common::simulate;
use tcf::tcf::ControlSet;

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// The vein-normal axis `R e_x` of rotation angles in degrees.
fn axis(rotation: [f64; 3]) -> glam::DVec3 {
    let r = rotation.map(f64::to_radians);
    tcf::tcf::texture_space::rotation(glam::DVec3::from_array(r)) * glam::DVec3::X
}

/// Copies the scene `data/scenes/NAME` into `dir`, its control points' rotations and scales
/// replaced by `points` (degrees, scale across the veins), antialiasing off (faster).
fn scene_with(dir: &Path, name: &str, points: &[([f64; 3], f64)]) {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/scenes")
        .join(name);
    for file in ["mesh.obj", "cameras.txt", "images.txt"] {
        std::fs::copy(scene.join(file), dir.join(file)).unwrap();
    }
    let mut controls: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene.join("controls.json")).unwrap())
            .unwrap();
    for (p, (rotation, scale)) in controls["control_points"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip(points)
    {
        p["rotation"] = serde_json::json!(rotation);
        p["scale"] = serde_json::json!([scale, scale, scale]);
    }
    std::fs::write(dir.join("controls.json"), controls.to_string()).unwrap();
    let mut project: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene.join("project.json")).unwrap())
            .unwrap();
    project["photos"]["antialiasing"] = serde_json::json!(1);
    std::fs::write(dir.join("project.json"), project.to_string()).unwrap();
}

/// Per control point, the angle between the truth's vein axis and the fitted one
/// (degrees, sorted) after asserting each scale across the veins within `scale_share` of the
/// truth's.
fn axis_errors(truth: &ControlSet, fitted: &ControlSet, scale_share: f64) -> Vec<f64> {
    let mut axes = Vec::new();
    for (t, f) in truth.control_points.iter().zip(&fitted.control_points) {
        let angle = axis(t.rotation)
            .dot(axis(f.rotation))
            .abs()
            .min(1.0)
            .acos()
            .to_degrees();
        axes.push(angle);
        let scale = f.scale[0] / t.scale[0] - 1.0;
        assert!(
            scale.abs() <= scale_share,
            "point {}: scale {scale}",
            axes.len() - 1
        );
    }
    axes.sort_by(f64::total_cmp);
    axes
}

/// `tcf fit DATA -o OUT` from the default start, which must succeed: its summary, the
/// dataset's truth and the fitted set.
fn fit(data: &Path, out: &Path) -> (serde_json::Value, ControlSet, ControlSet) {
    let o = Command::new(TCF)
        .arg("fit")
        .arg(data)
        .arg("-o")
        .arg(out)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let truth = ControlSet::read(&data.join("truth.json")).unwrap();
    let fitted = ControlSet::read(&out.join("controls.json")).unwrap();
    (summary, truth, fitted)
}

#[test]
fn a_stele_with_oblique_veins_and_scales_apart_fits_from_the_default_start() {
    let dir = tempfile::tempdir().unwrap();
    // Not the scene's own angles: other tilts out of every face, scales 2× apart.
    let points = [
        ([0.0, -30.0, 40.0], 0.3),
        ([5.0, 25.0, -50.0], 0.6),
        ([0.0, 50.0, 10.0], 0.3),
    ];
    scene_with(dir.path(), "slab-sine", &points);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (summary, truth, fitted) = fit(&data, &dir.path().join("fit"));
    let axes = axis_errors(&truth, &fitted, 0.03);
    assert!(axes[1] <= 1.0 && axes[2] <= 3.0, "{axes:?}");
    assert!(summary["observations"]["field_samples"].as_u64().unwrap() > 100);
    assert_eq!(
        summary["verdict"]["explained"], true,
        "{}",
        summary["verdict"]
    );
}

#[test]
fn a_stele_without_a_single_stroke_fits_from_its_photographs_alone() {
    // Other angles and scales again; every annotation removed, so the photographs' field
    // gives the axes and spacings, and the pixels the phases and the palette.
    let dir = tempfile::tempdir().unwrap();
    let points = [
        ([0.0, 40.0, -20.0], 0.4),
        ([0.0, -25.0, 35.0], 0.2),
        ([10.0, 30.0, 70.0], 0.4),
    ];
    scene_with(dir.path(), "slab-sine", &points);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let annotations = data.join("annotations");
    std::fs::remove_dir_all(&annotations).unwrap();
    std::fs::create_dir(&annotations).unwrap();
    let (summary, truth, fitted) = fit(&data, &dir.path().join("fit"));
    assert_eq!(summary["observations"]["strokes"], 0);
    let stages = summary["stages"].as_array().unwrap();
    assert!(
        stages.iter().any(|s| s["name"]
            .as_str()
            .unwrap()
            .starts_with("phases of the unseen points")),
        "{stages:?}"
    );
    let axes = axis_errors(&truth, &fitted, 0.05);
    for (t, f) in truth.control_points.iter().zip(&fitted.control_points) {
        // The palette in the truth's order: the veins (colour2) the darker.
        for (fitted, true_colour) in [(f.colour1, t.colour1), (f.colour2, t.colour2)] {
            for c in 0..3 {
                assert!(
                    (fitted[c] - true_colour[c]).abs() < 0.05,
                    "{:?} against {:?}",
                    fitted,
                    true_colour
                );
            }
        }
    }
    assert!(axes[1] <= 2.0 && axes[2] <= 5.0, "{axes:?}");
    assert_eq!(
        summary["verdict"]["explained"], true,
        "{}",
        summary["verdict"]
    );
}

#[test]
fn a_turbulent_drum_whose_veins_wind_between_its_points_fits_from_the_default_start() {
    // The winding drum (marble at τ 0.3, shading, noise, 10 % wrong strokes) photographed
    // at half resolution, with other angles: the veins turn 400° about the axis between
    // the first two points, and one point's scale is not the others'.
    let dir = tempfile::tempdir().unwrap();
    let points = [
        ([0.0, 30.0, -10.0], 0.4),
        ([0.0, 22.0, 390.0], 0.4),
        ([10.0, 40.0, -45.0], 0.3),
        ([0.0, 45.0, 20.0], 0.4),
    ];
    scene_with(dir.path(), "drum-winding", &points);
    std::fs::write(
        dir.path().join("cameras.txt"),
        "1 SIMPLE_RADIAL 320 240 310.0 160.0 120.0 -0.04\n",
    )
    .unwrap();
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (summary, truth, fitted) = fit(&data, &dir.path().join("fit"));
    let axes = axis_errors(&truth, &fitted, 0.05);
    assert!(axes[2] <= 2.0 && axes[3] <= 5.0, "{axes:?}");
    assert_eq!(
        summary["verdict"]["explained"], true,
        "{}",
        summary["verdict"]
    );
}
