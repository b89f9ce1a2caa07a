//! Hard cases of the fit, end to end through `tcf simulate` and `tcf fit`: worlds a
//! million times larger and smaller, a photograph whose strokes are all wrong, control
//! points on top of each other, and a camera inside the mesh. Every output stays finite.

use std::path::Path;
use std::process::Command;

use crate::common::{TURNED, look_at, simulate, sphere_scene};
use tcf::tcf::ControlSet;

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// Fits `data` into `out` and returns the fitted set and the summary.
fn fit(data: &Path, out: &Path) -> (ControlSet, serde_json::Value) {
    let o = Command::new(TCF)
        .arg("fit")
        .arg(data)
        .arg("-o")
        .arg(out)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    (
        ControlSet::read(&out.join("controls.json")).unwrap(),
        serde_json::from_str(&text).unwrap(),
    )
}

/// Adds camera `id` (photograph `view{id − 1}.png`) at `centre` looking at `target` to
/// the scene in `dir`.
fn add_camera_looking(dir: &Path, id: u32, centre: glam::DVec3, target: glam::DVec3) {
    let mut images = std::fs::read_to_string(dir.join("images.txt")).unwrap();
    images += &crate::common::image_line(
        id as usize,
        look_at(centre, target),
        &format!("view{}.png", id - 1),
    );
    std::fs::write(dir.join("images.txt"), images).unwrap();
}

/// [`add_camera_looking`] at the sphere's centre.
fn add_camera(dir: &Path, id: u32, centre: glam::DVec3) {
    add_camera_looking(dir, id, centre, glam::DVec3::ZERO);
}

/// Every number of the set is finite (uncertainties may be `null`, never NaN).
fn assert_finite(set: &ControlSet) {
    for p in &set.control_points {
        let values = p
            .rotation
            .iter()
            .chain(&p.scale)
            .chain(&p.offset)
            .chain(&p.colour1)
            .chain(&p.colour2);
        assert!(values.clone().all(|v| v.is_finite()), "{p:?}");
        assert!(p.scale.iter().all(|s| *s > 0.0));
    }
}

/// The median vein-axis error against the truth, degrees.
fn median_axis_error(truth: &ControlSet, fitted: &ControlSet) -> f64 {
    tcf::verify::truth::compare(&truth.control_points, &fitted.control_points)
        .unwrap()
        .median_axis_deg
        .unwrap()
}

/// Multiplies every coordinate of the scene in `dir` by `factor`: mesh vertices, camera
/// translations, control positions, scales and the radius.
fn scale_scene(dir: &Path, factor: f64) {
    let obj = std::fs::read_to_string(dir.join("mesh.obj")).unwrap();
    let scaled: String = obj
        .lines()
        .map(|l| match l.strip_prefix("v ") {
            Some(rest) => {
                let v: Vec<String> = rest
                    .split_whitespace()
                    .map(|x| format!("{:e}", x.parse::<f64>().unwrap() * factor))
                    .collect();
                format!("v {}\n", v.join(" "))
            }
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::write(dir.join("mesh.obj"), scaled).unwrap();
    let images = std::fs::read_to_string(dir.join("images.txt")).unwrap();
    let scaled: String = images
        .lines()
        .map(|l| {
            let mut f: Vec<String> = l.split_whitespace().map(String::from).collect();
            if f.len() == 10 {
                for t in &mut f[5..8] {
                    *t = format!("{:e}", t.parse::<f64>().unwrap() * factor);
                }
            }
            format!("{}\n", f.join(" "))
        })
        .collect();
    std::fs::write(dir.join("images.txt"), scaled).unwrap();
    let mut set = ControlSet::read(&dir.join("controls.json")).unwrap();
    set.radius *= factor;
    for p in &mut set.control_points {
        p.position = p.position.map(|v| v * factor);
        p.scale = p.scale.map(|v| v * factor);
    }
    std::fs::write(dir.join("controls.json"), set.to_json()).unwrap();
}

#[test]
fn worlds_a_million_times_larger_or_smaller_fit_the_same() {
    let project = r#"{"annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#;
    let mut results = Vec::new();
    for factor in [1.0, 1e6, 1e-6] {
        let dir = tempfile::tempdir().unwrap();
        sphere_scene(dir.path(), TURNED, project);
        scale_scene(dir.path(), factor);
        let data = dir.path().join("data");
        simulate(dir.path(), &data);
        let (fitted, summary) = fit(&data, &dir.path().join("fit"));
        assert_finite(&fitted);
        assert_eq!(summary["converged"], true, "×{factor}");
        let truth = ControlSet::read(&data.join("truth.json")).unwrap();
        let scale: Vec<f64> = truth
            .control_points
            .iter()
            .zip(&fitted.control_points)
            .map(|(t, f)| f.scale[0] / t.scale[0] - 1.0)
            .collect();
        results.push((factor, median_axis_error(&truth, &fitted), scale));
    }
    let (_, axis, scale) = &results[0];
    assert!(*axis <= 1.0, "{results:?}");
    for (factor, a, s) in &results[1..] {
        // The same photographs and strokes to rounding: the same fit to its tolerance.
        assert!((a - axis).abs() < 0.01, "×{factor}: {a}° against {axis}°");
        for (x, y) in s.iter().zip(scale) {
            assert!((x - y).abs() < 1e-4, "×{factor}: {s:?} against {scale:?}");
        }
    }
}

#[test]
fn a_photograph_whose_strokes_are_all_wrong_is_named_and_outweighed() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"annotations": {"jitter_px": 0.3, "max_strokes": 40}}"#,
    );
    for (id, centre) in [
        (4, [0.5, 4.0, 1.5]),
        (5, [-4.0, -1.0, 0.5]),
        (6, [2.0, -2.5, -2.5]),
    ] {
        add_camera(dir.path(), id, glam::DVec3::from_array(centre));
    }
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    // Every stroke of one photograph (of six) replaced by a straight one.
    let count = |i: usize| {
        let text = std::fs::read_to_string(data.join(format!("annotations/view{i}.json"))).unwrap();
        serde_json::from_str::<serde_json::Value>(&text).unwrap()["shapes"]
            .as_array()
            .unwrap()
            .len()
    };
    let wrong = (0..6)
        .filter(|&i| count(i) >= 3)
        .min_by_key(|&i| count(i))
        .unwrap();
    let path = data.join(format!("annotations/view{wrong}.json"));
    let mut labelme: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let shapes = labelme["shapes"].as_array_mut().unwrap();
    assert!(shapes.len() >= 3, "{}", shapes.len());
    for (k, shape) in shapes.iter_mut().enumerate() {
        let points = shape["points"].as_array().unwrap();
        let first = [
            points[0][0].as_f64().unwrap(),
            points[0][1].as_f64().unwrap(),
        ];
        let angle = 0.7 + 1.3 * k as f64;
        let straight: Vec<[f64; 2]> = (0..8)
            .map(|i| {
                let d = 6.0 * f64::from(i);
                [
                    (first[0] + d * angle.cos()).clamp(1.0, 318.0),
                    (first[1] + d * angle.sin()).clamp(1.0, 238.0),
                ]
            })
            .collect();
        shape["points"] = serde_json::json!(straight);
    }
    let strokes = shapes.len();
    std::fs::write(&path, serde_json::to_string_pretty(&labelme).unwrap()).unwrap();
    let (fitted, summary) = fit(&data, &dir.path().join("fit"));
    assert_finite(&fitted);
    let truth = ControlSet::read(&data.join("truth.json")).unwrap();
    assert!(median_axis_error(&truth, &fitted) <= 1.0);
    let photos = summary["photos"].as_array().unwrap();
    let unexplained = |i: usize| photos[i]["unexplained_strokes"].as_array().unwrap().len();
    assert!(
        unexplained(wrong) * 10 >= strokes * 6,
        "{} of {strokes}",
        unexplained(wrong)
    );
    for other in (0..6).filter(|&i| i != wrong) {
        assert!(unexplained(other) <= 1, "{photos:?}");
    }
}

#[test]
fn control_points_on_top_of_each_other_stay_finite_and_together() {
    let dir = tempfile::tempdir().unwrap();
    // Two of the four points coincide (and so weigh the same everywhere).
    let mut set = ControlSet::from_json(TURNED, Path::new("TURNED")).unwrap();
    set.control_points.insert(0, set.control_points[0].clone());
    let controls = set.to_json();
    sphere_scene(
        dir.path(),
        &controls,
        r#"{"annotations": {"max_strokes": 40}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (fitted, summary) = fit(&data, &dir.path().join("fit"));
    assert_finite(&fitted);
    let truth = ControlSet::read(&data.join("truth.json")).unwrap();
    assert!(median_axis_error(&truth, &fitted) <= 1.0, "{summary}");
    // Only their mean is seen: the data cannot tell them apart, and they stay together.
    let (a, b) = (&fitted.control_points[0], &fitted.control_points[1]);
    let axes = tcf::verify::truth::compare(std::slice::from_ref(a), std::slice::from_ref(b))
        .unwrap()
        .points[0]
        .axis_deg
        .unwrap();
    assert!(axes < 1e-6, "{axes}°");
    for p in &fitted.control_points {
        let u = p.uncertainty.as_ref().unwrap();
        for s in u
            .rotation
            .unwrap()
            .iter()
            .chain(&u.scale.unwrap())
            .flatten()
        {
            assert!(s.is_finite() && *s >= 0.0);
        }
    }
}

#[test]
fn a_camera_inside_the_mesh_sees_the_inside_and_the_fit_stays_sound() {
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"annotations": {"max_strokes": 40}}"#,
    );
    // A fourth camera at the centre of the sphere, looking out along +x.
    add_camera_looking(dir.path(), 4, glam::DVec3::ZERO, glam::DVec3::X);
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let inside: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data.join("annotations/view3.json")).unwrap(),
    )
    .unwrap();
    assert!(!inside["shapes"].as_array().unwrap().is_empty());
    let (fitted, summary) = fit(&data, &dir.path().join("fit"));
    assert_finite(&fitted);
    let truth = ControlSet::read(&data.join("truth.json")).unwrap();
    assert!(median_axis_error(&truth, &fitted) <= 1.0, "{summary}");
    let photos = summary["photos"].as_array().unwrap();
    assert!(photos[3]["direction_deg"]["count"].as_u64().unwrap() > 20);
}

#[test]
fn samples_seen_too_obliquely_are_dropped_counted_and_the_rest_fit() {
    let dir = tempfile::tempdir().unwrap();
    // Samples more than 55° from the normal count as grazing here (75° by default), so
    // many of the strokes near the silhouette are dropped.
    sphere_scene(
        dir.path(),
        TURNED,
        r#"{"annotations": {"jitter_px": 0.3, "max_strokes": 40}, "solver": {"max_view_angle_deg": 55}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (fitted, summary) = fit(&data, &dir.path().join("fit"));
    assert_finite(&fitted);
    let observations = &summary["observations"];
    let grazing = observations["dropped"]["grazing"].as_u64().unwrap();
    let used = observations["direction_samples"].as_u64().unwrap();
    assert!(grazing > 20 && used > 50, "{observations}");
    let truth = ControlSet::read(&data.join("truth.json")).unwrap();
    assert!(median_axis_error(&truth, &fitted) <= 2.0, "{summary}");
}

/// `n` sine control points on the test sphere (a Fibonacci lattice), rotations varying
/// smoothly, in controls.json form with radius `radius`.
fn lattice_controls(n: u32, radius: f64) -> String {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let points: Vec<String> = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (f64::from(i) + 0.5) / f64::from(n);
            let r = (1.0 - z * z).sqrt();
            let a = golden * f64::from(i);
            format!(
                r#"{{"position": [{}, {}, {z}], "texture": "sine", "rotation": [0, {}, {}], "scale": [0.4, 1, 1]}}"#,
                r * a.cos(),
                r * a.sin(),
                20.0 * z,
                30.0 + 10.0 * r
            )
        })
        .collect();
    format!(
        r#"{{"order": 2, "radius": {radius}, "control_points": [{}]}}"#,
        points.join(",")
    )
}

#[test]
fn two_thousand_control_points_fit_sparse_and_say_which_nothing_sees() {
    // Far more points than the strokes can tell apart; the weights are cut to the 8
    // nearest, so the normal matrix is formed block-sparse and factorised sparsely.
    let n = 2000;
    let controls = lattice_controls(n, 0.1);
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        &controls,
        r#"{"fit": ["rotation", "scale", "colour1", "colour2"], "annotations": {"max_strokes": 20},
            "solver": {"nearest": 8, "max_iterations": 5}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (fitted, summary) = fit(&data, &dir.path().join("fit"));
    assert_finite(&fitted);
    assert_eq!(fitted.control_points.len(), n as usize);
    assert_eq!(summary["uncertainty"], "covariance");
    assert_eq!(summary["observations"]["nearest"], 8);
    // Most points lie where no stroke is: reported, and held at their start.
    let unobservable = summary["unobservable"].as_array().unwrap();
    assert!(unobservable.len() > n as usize, "{}", unobservable.len());
    let start = ControlSet::read(&data.join("controls.json")).unwrap();
    let held = unobservable
        .iter()
        .filter(|u| u["field"] == "rotation" && u["component"] == 1)
        .filter(|u| {
            let j = u["control_point"].as_u64().unwrap() as usize;
            fitted.control_points[j].rotation[1] == start.control_points[j].rotation[1]
        })
        .count();
    assert!(held > 0);
}

#[test]
fn a_sparse_fit_held_together_by_its_prior_reports_its_covariance() {
    // 600 points, rotations only (1 800 parameters: the sparse path), neighbours tied by
    // the smoothness prior, so the normal matrix of the seen parameters is regular and its
    // sparse factor gives the covariance. The sine's roll about its vein normal is seen by
    // nothing but the prior, which ties every roll to the others: one direction in all,
    // found by its variance's inflation and reported, not given a standard deviation.
    let n = 600;
    let dir = tempfile::tempdir().unwrap();
    sphere_scene(
        dir.path(),
        &lattice_controls(n, 0.05),
        r#"{"fit": ["rotation"], "annotations": {"max_strokes": 40},
            "solver": {"nearest": 8, "max_iterations": 3, "global_start": false,
                       "smoothness_weight": 1, "photometric_weight": 0}}"#,
    );
    let data = dir.path().join("data");
    simulate(dir.path(), &data);
    let (fitted, summary) = fit(&data, &dir.path().join("fit"));
    assert_finite(&fitted);
    assert_eq!(
        summary["uncertainty"], "covariance",
        "{}",
        summary["uncertainty"]
    );
    let unobservable = summary["unobservable"].as_array().unwrap();
    let rolls = unobservable
        .iter()
        .filter(|u| u["field"] == "rotation" && u["component"] == 0)
        .count();
    assert_eq!(rolls, n as usize, "{}", unobservable.len());
    for p in &fitted.control_points {
        let sigma = p.uncertainty.as_ref().unwrap().rotation.unwrap();
        assert!(sigma[0].is_none());
        let ry = sigma[1].unwrap();
        assert!(ry > 0.0 && ry < 90.0, "{ry}");
    }
}

#[test]
fn a_start_in_a_wrong_minimum_of_the_directions_is_left_for_the_robust_axes() {
    // The bundled turbulent drum photographed at half resolution (320 × 240): on this draw
    // the scatter of the stroke tangents starts two of the four points 50°–80° off and
    // the directions' solve from there ends in a minimum 45° from the truth. The robust
    // axes (each point's best of 1 000 axes under the Cauchy loss, then a lattice searched
    // point by point) start it where the solve reaches the truth's minimum, at under half
    // the cost.
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    std::fs::create_dir(&scene).unwrap();
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenes/drum-marble");
    for entry in std::fs::read_dir(&bundled).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), scene.join(entry.file_name())).unwrap();
    }
    std::fs::write(
        scene.join("cameras.txt"),
        "1 SIMPLE_RADIAL 320 240 310.0 160.0 120.0 -0.04\n",
    )
    .unwrap();
    let data = dir.path().join("data");
    let o = Command::new(TCF)
        .args(["simulate", "--seed", "3", "-o"])
        .arg(&data)
        .arg(&scene)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (fitted, summary) = fit(&data, &dir.path().join("fit"));
    assert_finite(&fitted);
    let stages: Vec<&str> = summary["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert!(
        stages.contains(&"directions (0 octaves) (not kept)")
            && stages.contains(&"directions (0 octaves) from the robust axes and a lattice"),
        "{stages:?}"
    );
    let truth = ControlSet::read(&data.join("truth.json")).unwrap();
    let error = median_axis_error(&truth, &fitted);
    assert!(error < 6.0, "median axis error {error}°");
}
