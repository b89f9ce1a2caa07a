//! `tcf simulate`: strokes on vein crests in the directions the TCF predicts, never on the
//! background or across occlusions; photographs that are the render plus exactly the
//! effects asked for; the same seed giving the same bytes.

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::{DVec2, DVec3};
use tcf::geometry::camera::PosedCamera;
use tcf::io::image::read_photograph;
use tcf::io::labelme;
use tcf::observe::back_project;
use tcf::render::Scene;
use tcf::tcf::Scratch;

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// Two sine control points turning the veins by 50° across the scene.
const CONTROLS: &str = r#"{"order": 2, "control_points": [
  {"position": [-1.5, 0, 0], "texture": "sine", "rotation": [0, 0, 20], "scale": [0.45, 1, 1], "colour1": [0.9, 0.88, 0.85], "colour2": [0.25, 0.25, 0.3]},
  {"position": [1.5, 0, 1], "texture": "sine", "rotation": [10, 30, 70], "scale": [0.35, 1, 1], "colour1": [0.85, 0.85, 0.8], "colour2": [0.2, 0.22, 0.2]}]}"#;

/// Triangles of the sphere in `occluded_scene`'s mesh (they come first).
const SPHERE_TRIANGLES: u32 = 2 * 64 * 32;

/// A UV sphere of radius 1 at (0, 0, 1.3) above the square |x|, |y| ≤ 3 in z = 0, seen
/// obliquely by two 200 × 150 cameras: the sphere hides part of the plane.
fn occluded_scene(dir: &Path, project: &str, image_extension: &str) {
    let (nu, nv) = (64, 32);
    let mut obj = crate::common::uv_sphere_obj(nu, nv, 1.3);
    let base = (nv + 1) * nu;
    obj += "v -3 -3 0\nv 3 -3 0\nv 3 3 0\nv -3 3 0\n";
    obj += &format!("f {} {} {} {}\n", base + 1, base + 2, base + 3, base + 4);
    std::fs::write(dir.join("mesh.obj"), obj).unwrap();
    std::fs::write(
        dir.join("cameras.txt"),
        "1 SIMPLE_RADIAL 200 150 180 100 75 -0.05\n",
    )
    .unwrap();
    // Cameras at (0, -5, 4) and (4, 2, 4.5), looking at (0, 0, 0.6) (COLMAP poses).
    let poses = [
        look_at(DVec3::new(0.0, -5.0, 4.0)),
        look_at(DVec3::new(4.0, 2.0, 4.5)),
    ];
    let images: String = poses
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            crate::common::image_line(i + 1, *pose, &format!("view{i}.{image_extension}"))
        })
        .collect();
    std::fs::write(dir.join("images.txt"), images).unwrap();
    std::fs::write(dir.join("controls.json"), CONTROLS).unwrap();
    std::fs::write(dir.join("project.json"), project).unwrap();
}

/// The world-to-camera pose of a camera at `centre` looking at (0, 0, 0.6), z up.
fn look_at(centre: DVec3) -> (glam::DQuat, DVec3) {
    crate::common::look_at(centre, DVec3::new(0.0, 0.0, 0.6))
}

fn simulate(scene: &Path, out: &Path, extra: &[&str]) {
    let output = Command::new(TCF)
        .arg("simulate")
        .arg(scene)
        .arg("-o")
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}

/// The analytic vein direction seen at a pixel: n × ∇φ at its surface point, projected
/// into the image through the camera's Jacobian; with the surface point.
fn vein_direction(scene: &Scene, camera: &PosedCamera, pixel: DVec2) -> Option<(DVec2, u32)> {
    let surface = back_project(camera, &scene.bvh, &scene.mesh, pixel)?;
    let e = scene
        .tcf
        .evaluate_with_gradient(surface.position, &mut Scratch::default());
    let along = surface.geometric_normal.cross(e.phase_gradient);
    let (_, [jx, jy]) = camera
        .intrinsics
        .project_with_jacobian(camera.pose.camera_from_world(surface.position))?;
    let r = camera.pose.camera_from_world_rotation();
    let d = DVec2::new(
        (r.transpose() * jx).dot(along),
        (r.transpose() * jy).dot(along),
    );
    Some((d.normalize(), surface.hit.triangle))
}

/// The undirected angle between two image directions, degrees.
fn angle(a: DVec2, b: DVec2) -> f64 {
    (a.normalize().dot(b.normalize()).abs().min(1.0))
        .acos()
        .to_degrees()
}

struct Stroke {
    points: Vec<DVec2>,
    outlier: bool,
}

/// Every photograph's camera and strokes of a dataset.
fn strokes(dataset: &Path) -> Vec<(PosedCamera, Vec<Stroke>)> {
    let model = tcf::io::colmap::read(dataset).unwrap();
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dataset.join("simulation.json")).unwrap())
            .unwrap();
    model
        .images
        .iter()
        .zip(record["photos"].as_array().unwrap())
        .map(|(image, photo)| {
            let file = dataset.join(photo["annotations"].as_str().unwrap());
            let kinds = photo["strokes"].as_array().unwrap();
            let read = labelme::read(&file, "vein").unwrap();
            assert_eq!(read.strokes.len(), kinds.len());
            let strokes = read
                .strokes
                .into_iter()
                .zip(kinds)
                .map(|(points, kind)| Stroke {
                    points,
                    outlier: kind == "outlier",
                })
                .collect();
            (model.posed_camera(image).unwrap(), strokes)
        })
        .collect()
}

/// Angles between each stroke's local direction (central chords at interior vertices) and
/// the analytic vein direction, degrees; split into (veins, outliers).
fn direction_errors(scene: &Scene, dataset: &Path) -> (Vec<f64>, Vec<f64>) {
    let (mut veins, mut outliers) = (Vec::new(), Vec::new());
    for (camera, strokes) in strokes(dataset) {
        for stroke in strokes {
            let p = &stroke.points;
            for k in 1..p.len().saturating_sub(1) {
                let chord = p[k + 1] - p[k - 1];
                // The mesh is faceted, so the analytic direction turns at every edge the
                // chord crosses: average it along the chord (as doubled-angle vectors).
                let doubled: Option<DVec2> = (0..=8)
                    .map(|i| {
                        let (d, _) = vein_direction(
                            scene,
                            &camera,
                            p[k - 1].lerp(p[k + 1], i as f64 / 8.0),
                        )?;
                        Some(DVec2::new(d.x * d.x - d.y * d.y, 2.0 * d.x * d.y))
                    })
                    .sum();
                let Some(doubled) = doubled else {
                    continue;
                };
                let half = doubled.to_angle() / 2.0;
                let error = angle(chord, DVec2::from_angle(half));
                if stroke.outlier {
                    outliers.push(error);
                } else {
                    veins.push(error);
                }
            }
        }
    }
    (veins, outliers)
}

fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(files(&path));
        } else {
            out.push(path);
        }
    }
    out.sort();
    out
}

#[test]
fn strokes_follow_the_analytic_vein_direction() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(
        dir.path(),
        r#"{"annotations": {"jitter_px": 0, "max_strokes": 40}}"#,
        "png",
    );
    let scene = Scene::load(dir.path(), None).unwrap();
    let out = dir.path().join("exact");
    simulate(dir.path(), &out, &[]);
    let (errors, outliers) = direction_errors(&scene, &out);
    assert!(outliers.is_empty());
    assert!(errors.len() > 200, "{} vertices", errors.len());
    let (median, p95) = (percentile(&errors, 0.5), percentile(&errors, 0.95));
    assert!(median < 0.05 && p95 < 0.5, "median {median}°, 95th {p95}°");

    // With jitter σ, a chord over 2 spacings s turns by about √2 σ / 2s radians (RMS).
    let jittered = dir.path().join("jittered");
    std::fs::write(
        dir.path().join("project.json"),
        r#"{"annotations": {"jitter_px": 0.6, "max_strokes": 40, "vertex_spacing_px": 6}}"#,
    )
    .unwrap();
    simulate(dir.path(), &jittered, &[]);
    let (errors, _) = direction_errors(&scene, &jittered);
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let expected = (2f64.sqrt() * 0.6 / 12.0).to_degrees();
    assert!(
        rms > 0.6 * expected && rms < 1.4 * expected,
        "RMS {rms}° against {expected}°"
    );
}

#[test]
fn no_stroke_lies_on_background_occluded_or_grazing_pixels() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(
        dir.path(),
        r#"{"annotations": {"jitter_px": 0, "max_strokes": 60, "margin_px": 3}}"#,
        "png",
    );
    let scene = Scene::load(dir.path(), None).unwrap();
    let out = dir.path().join("data");
    simulate(dir.path(), &out, &[]);
    let (mut on_sphere, mut on_plane) = (0, 0);
    for (camera, strokes) in strokes(&out) {
        for stroke in strokes {
            for &p in &stroke.points {
                // The vertex and four pixels 2.5 px around it all see the same object, at
                // a view that is not grazing.
                let (_, triangle) = vein_direction(&scene, &camera, p).expect("on the object");
                let sphere = triangle < SPHERE_TRIANGLES;
                if sphere {
                    on_sphere += 1;
                } else {
                    on_plane += 1;
                }
                for offset in [DVec2::X, -DVec2::X, DVec2::Y, -DVec2::Y] {
                    let q = p + offset * 2.5;
                    let hit = back_project(&camera, &scene.bvh, &scene.mesh, q)
                        .unwrap_or_else(|| panic!("{q} near a stroke vertex sees nothing"));
                    assert_eq!(
                        hit.hit.triangle < SPHERE_TRIANGLES,
                        sphere,
                        "{p} is within 2.5 px of an occlusion edge"
                    );
                }
                let surface = back_project(&camera, &scene.bvh, &scene.mesh, p).unwrap();
                let (_, view) = camera.ray(p).unwrap();
                assert!(
                    surface.shading_normal.dot(view).abs() > 0.25,
                    "grazing at {p}"
                );
            }
        }
    }
    assert!(
        on_sphere > 20 && on_plane > 20,
        "{on_sphere} on the sphere, {on_plane} on the plane"
    );
}

#[test]
fn human_error_makes_outliers_drops_and_cuts_as_asked() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(
        dir.path(),
        r#"{"annotations": {"jitter_px": 0, "max_strokes": 12, "outlier_fraction": 0.5}}"#,
        "png",
    );
    let scene = Scene::load(dir.path(), None).unwrap();
    let out = dir.path().join("data");
    simulate(dir.path(), &out, &[]);
    let photos = strokes(&out);
    for (_, strokes) in &photos {
        assert!(strokes.len() <= 12);
        let outliers = strokes.iter().filter(|s| s.outlier).count();
        assert!(
            outliers.abs_diff(strokes.len() / 2) <= 1,
            "{outliers} of {}",
            strokes.len()
        );
    }
    let (veins, outliers) = direction_errors(&scene, &out);
    assert!(percentile(&veins, 0.95) < 0.5);
    assert!(
        percentile(&outliers, 0.1) > 20.0,
        "outliers run {}° off",
        percentile(&outliers, 0.1)
    );

    // Dropping and cutting: fewer strokes, cut ones shorter, as the record says.
    std::fs::write(
        dir.path().join("project.json"),
        r#"{"annotations": {"jitter_px": 0, "max_strokes": 12, "drop_fraction": 0.5, "cut_fraction": 1}}"#,
    )
    .unwrap();
    let thinned = dir.path().join("thinned");
    simulate(dir.path(), &thinned, &[]);
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(thinned.join("simulation.json")).unwrap())
            .unwrap();
    let (full, fewer): (usize, usize) = (
        photos.iter().map(|(_, s)| s.len()).sum(),
        strokes(&thinned).iter().map(|(_, s)| s.len()).sum(),
    );
    assert!(fewer < full && fewer > 0, "{fewer} of {full}");
    for photo in record["photos"].as_array().unwrap() {
        assert_eq!(
            photo["cut"].as_array().unwrap().len(),
            photo["strokes"].as_array().unwrap().len()
        );
    }
}

#[test]
fn with_every_effect_off_a_photograph_is_the_render() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(dir.path(), "{}", "png");
    let photos = dir.path().join("data");
    simulate(dir.path(), &photos, &[]);
    let renders = dir.path().join("renders");
    let status = Command::new(TCF)
        .arg("render")
        .arg(dir.path())
        .arg("-o")
        .arg(&renders)
        .status()
        .unwrap();
    assert!(status.success());
    for name in ["view0.png", "view1.png"] {
        let photo = read_photograph(&photos.join("images").join(name)).unwrap();
        let render = read_photograph(&renders.join(name)).unwrap();
        assert_eq!(photo, render, "{name}");
    }
}

/// A scene where every pixel sees one flat grey (sRGB 0.5) plane.
fn grey_scene(dir: &Path, photos: &str) {
    std::fs::write(
        dir.join("mesh.obj"),
        "v -50 -50 0\nv 50 -50 0\nv 50 50 0\nv -50 50 0\nf 1 2 3 4\n",
    )
    .unwrap();
    std::fs::write(dir.join("cameras.txt"), "1 PINHOLE 120 90 100 100 60 45\n").unwrap();
    std::fs::write(dir.join("images.txt"), "1 0 1 0 0 0 0 5 1 grey.png\n\n").unwrap();
    std::fs::write(
        dir.join("controls.json"),
        r#"{"control_points": [{"position": [0, 0, 0], "texture": "sine", "scale": [0.3, 1, 1], "colour1": [0.5, 0.5, 0.5], "colour2": [0.5, 0.5, 0.5]}]}"#,
    )
    .unwrap();
    std::fs::write(
        dir.join("project.json"),
        format!(r#"{{"photos": {photos}}}"#),
    )
    .unwrap();
}

/// Mean and standard deviation of the linear values of every channel of a photograph.
fn linear_statistics(path: &Path) -> (f64, f64) {
    let photo = read_photograph(path).unwrap();
    let values: Vec<f64> = photo
        .srgb8
        .iter()
        .map(|&v| tcf::colour::srgb8_to_linear(v))
        .collect();
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64;
    (mean, var.sqrt())
}

#[test]
fn noise_has_the_set_spread_in_linear_light_and_the_seed_fixes_it() {
    let dir = tempfile::tempdir().unwrap();
    grey_scene(dir.path(), r#"{"noise_sigma": 0.02}"#);
    let a = dir.path().join("a");
    simulate(dir.path(), &a, &["--seed", "7"]);
    let (mean, sigma) = linear_statistics(&a.join("images/grey.png"));
    let grey = tcf::colour::srgb_to_linear(0.5);
    // 8-bit quantisation near linear 0.21 adds about 0.001 in quadrature.
    assert!((mean - grey).abs() < 0.001, "mean {mean} against {grey}");
    assert!((sigma - 0.02).abs() < 0.001, "σ {sigma}");

    // The same seed: the same bytes, every file. Another seed: other noise.
    let b = dir.path().join("b");
    simulate(dir.path(), &b, &["--seed", "7"]);
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), fb.len());
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(x.strip_prefix(&a).unwrap(), y.strip_prefix(&b).unwrap());
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{x:?}"
        );
    }
    let c = dir.path().join("c");
    simulate(dir.path(), &c, &["--seed", "8"]);
    let (pa, pc) = (
        read_photograph(&a.join("images/grey.png")).unwrap(),
        read_photograph(&c.join("images/grey.png")).unwrap(),
    );
    let differing = pa
        .srgb8
        .iter()
        .zip(&pc.srgb8)
        .filter(|(x, y)| x != y)
        .count();
    assert!(differing > pa.srgb8.len() / 2, "{differing} samples differ");
}

#[test]
fn blur_keeps_the_mean_and_smooths() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(dir.path(), r#"{"photos": {"blur_px": 1.5}}"#, "png");
    let blurred = dir.path().join("blurred");
    simulate(dir.path(), &blurred, &[]);
    std::fs::write(dir.path().join("project.json"), "{}").unwrap();
    let sharp = dir.path().join("sharp");
    simulate(dir.path(), &sharp, &[]);
    let (mb, sb) = linear_statistics(&blurred.join("images/view0.png"));
    let (ms, ss) = linear_statistics(&sharp.join("images/view0.png"));
    assert!((mb - ms).abs() < 0.002, "mean {mb} against {ms}");
    assert!(sb < ss, "σ {sb} against {ss}");
    // Strokes are drawn on the scene, not the photograph: blur leaves them as they are.
    for name in ["view0.json", "view1.json"] {
        assert_eq!(
            std::fs::read(blurred.join("annotations").join(name)).unwrap(),
            std::fs::read(sharp.join("annotations").join(name)).unwrap()
        );
    }
}

#[test]
fn the_dataset_has_the_spec_layout() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(dir.path(), r#"{"fit": ["rotation", "scale"]}"#, "jpg");
    let out = dir.path().join("data");
    simulate(dir.path(), &out, &[]);
    for file in [
        "mesh.obj",
        "cameras.txt",
        "images.txt",
        "truth.json",
        "controls.json",
        "project.json",
        "simulation.json",
        "images/view0.jpg",
        "annotations/view0.json",
        "annotations/view1.json",
    ] {
        assert!(out.join(file).is_file(), "{file}");
    }
    // The dataset reads back: the truth is the scene's set, the start keeps colours (not
    // fitted) and resets rotations and scales.
    let truth = tcf::tcf::ControlSet::read(&out.join("truth.json")).unwrap();
    let scene = Scene::load(dir.path(), None).unwrap();
    assert_eq!(truth, scene.controls);
    let start = tcf::tcf::ControlSet::read(&out.join("controls.json")).unwrap();
    for (s, t) in start.control_points.iter().zip(&truth.control_points) {
        assert_eq!(
            (s.position, s.colour1, s.colour2),
            (t.position, t.colour1, t.colour2)
        );
        assert_eq!((s.rotation, s.scale), ([0.0; 3], [1.0; 3]));
    }
    let dataset = Scene::load(&out, Some(&out.join("truth.json"))).unwrap();
    assert_eq!(dataset.model, scene.model);
    assert_eq!(dataset.project, scene.project);
    let photo = read_photograph(&out.join("images/view1.jpg")).unwrap();
    assert_eq!((photo.width, photo.height), (200, 150));
    let annotations = labelme::read(&out.join("annotations/view1.json"), "vein").unwrap();
    assert_eq!(
        annotations.image_path.as_deref(),
        Some("../images/view1.jpg")
    );
    assert_eq!(
        (annotations.width, annotations.height),
        (Some(200), Some(150))
    );
}

#[test]
fn bad_requests_exit_2_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(dir.path(), "{}", "tif");
    let out = dir.path().join("data");
    let run = |out: &Path| {
        Command::new(TCF)
            .arg("simulate")
            .arg(dir.path())
            .arg("-o")
            .arg(out)
            .output()
            .unwrap()
    };
    let result = run(&out);
    assert_eq!(result.status.code(), Some(2));
    let message = String::from_utf8_lossy(&result.stderr);
    assert!(
        message.contains("view0.tif") && message.contains(".png, .jpg"),
        "{message}"
    );
    assert!(!out.exists());
    // The scene folder itself is not an output.
    occluded_scene(dir.path(), "{}", "png");
    let result = run(dir.path());
    assert_eq!(result.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&result.stderr).contains("other than the input folder"));
}

#[test]
fn the_bundled_example_is_a_whole_dataset() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/examples/drum-marble");
    let scene = Scene::load(&dir, Some(&dir.join("truth.json"))).unwrap();
    let start = tcf::tcf::ControlSet::read(&dir.join("controls.json")).unwrap();
    assert_eq!(
        start.control_points.len(),
        scene.controls.control_points.len()
    );
    let photos = strokes(&dir);
    assert_eq!(photos.len(), 6);
    let mut bytes = 0;
    for (image, (camera, strokes)) in scene.model.images.iter().zip(&photos) {
        let path = dir.join("images").join(&image.name);
        bytes += std::fs::metadata(&path).unwrap().len();
        let photo = read_photograph(&path).unwrap();
        assert_eq!(
            (photo.width, photo.height),
            (camera.intrinsics.width, camera.intrinsics.height)
        );
        assert!(
            strokes.len() >= 5,
            "{}: {} strokes",
            image.name,
            strokes.len()
        );
    }
    assert!(bytes < 4_000_000, "{bytes} bytes of photographs");
}

#[test]
fn a_simulation_killed_midway_leaves_only_whole_files() {
    let dir = tempfile::tempdir().unwrap();
    occluded_scene(dir.path(), r#"{"photos": {"antialiasing": 16}}"#, "png");
    let out = dir.path().join("data");
    for delay_ms in [150, 400] {
        let mut child = Command::new(TCF)
            .arg("simulate")
            .arg(dir.path())
            .arg("-o")
            .arg(&out)
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        child.kill().unwrap(); // SIGKILL: no handler runs
        child.wait().unwrap();
        // Whatever was written is whole: every image decodes, every JSON parses.
        if !out.exists() {
            continue;
        }
        for path in files(&out) {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if name.ends_with(".partial") {
                continue; // a temporary never renamed into place
            }
            match path.extension().and_then(|e| e.to_str()) {
                Some("png") => {
                    image::open(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
                }
                Some("json") => {
                    let text = std::fs::read_to_string(&path).unwrap();
                    serde_json::from_str::<serde_json::Value>(&text)
                        .unwrap_or_else(|e| panic!("{name}: {e}"));
                }
                _ => {}
            }
        }
    }
}
