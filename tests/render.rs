//! `tcf render` against closed form: a plane seen from above, whose hits are known, so
//! every pixel must be the TCF colour at its hit (with Lambert shading where asked), and
//! pixels that miss it the background.

use std::path::Path;
use std::process::Command;

use glam::{DVec2, DVec3};
use tcf::colour::linear_to_srgb8;
use tcf::geometry::camera::{Intrinsics, Pose, PosedCamera};
use tcf::tcf::{ControlSet, Scratch, Tcf};
use tcf::texture::PatternParams;

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

const CONTROLS: &str = r#"{"order": 2, "control_points": [
  {"position": [-1, 0, 0], "texture": "sine", "rotation": [0, 0, 30], "scale": [0.7, 1, 1], "colour1": [0.1, 0.2, 0.3], "colour2": [0.9, 0.8, 0.6]},
  {"position": [1, 0.5, 0], "texture": "sine", "rotation": [0, 0, -40], "colour1": [0.3, 0.1, 0.1], "colour2": [1, 1, 0.9]}]}"#;

/// A square of half-size `half` in the plane z = 0, seen by a 64 × 48 pinhole camera 5
/// above it looking straight down (R = rotation by 180° about x).
fn write_scene(dir: &Path, half: f64, project: &str) {
    let h = half;
    std::fs::write(
        dir.join("mesh.obj"),
        format!(
            "v {} {} 0\nv {h} {} 0\nv {h} {h} 0\nv {} {h} 0\nf 1 2 3 4\n",
            -h, -h, -h, -h
        ),
    )
    .unwrap();
    std::fs::write(dir.join("cameras.txt"), "1 PINHOLE 64 48 40 42 32 24\n").unwrap();
    std::fs::write(dir.join("images.txt"), "1 0 1 0 0 0 0 5 1 top.jpg\n\n").unwrap();
    std::fs::write(dir.join("controls.json"), CONTROLS).unwrap();
    std::fs::write(dir.join("project.json"), project).unwrap();
}

fn camera() -> PosedCamera {
    PosedCamera {
        intrinsics: Intrinsics::from_colmap(
            tcf::geometry::camera::CameraModel::Pinhole,
            64,
            48,
            &[40.0, 42.0, 32.0, 24.0],
        ),
        pose: Pose {
            rotation: glam::DQuat::from_xyzw(1.0, 0.0, 0.0, 0.0),
            translation: DVec3::new(0.0, 0.0, 5.0),
        },
    }
}

/// Runs `tcf render DIR -o DIR/<out> ARGS…` (with `env` set), returning its output.
fn run_render(dir: &Path, out: &str, args: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    Command::new(TCF)
        .envs(env.iter().copied())
        .arg("render")
        .arg(dir)
        .arg("-o")
        .arg(dir.join(out))
        .args(args)
        .output()
        .unwrap()
}

/// The TCF of a control set's JSON, with the default pattern settings.
fn tcf_of(controls: &str) -> Tcf {
    Tcf::new(
        &ControlSet::from_json(controls, Path::new("c")).unwrap(),
        PatternParams::default(),
    )
}

/// Asserts each channel of a pixel within `tolerance` code values of `expected`.
fn assert_pixel(pixel: &image::Rgb<u8>, expected: &[u8; 3], tolerance: i32, place: &str) {
    for c in 0..3 {
        assert!(
            (i32::from(pixel[c]) - i32::from(expected[c])).abs() <= tolerance,
            "{place}: {pixel:?} vs {expected:?}"
        );
    }
}

fn render(dir: &Path) -> image::RgbImage {
    let out = dir.join("out");
    let status = Command::new(TCF)
        .arg("render")
        .arg(dir)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    // The .jpg name is written as .png.
    image::open(out.join("top.png")).unwrap().to_rgb8()
}

/// The plane point seen through a pixel centre, in closed form.
fn plane_hit(x: u32, y: u32) -> DVec3 {
    let (origin, direction) = camera()
        .ray(DVec2::new(f64::from(x) + 0.5, f64::from(y) + 0.5))
        .unwrap();
    origin + direction * (-origin.z / direction.z)
}

#[test]
fn a_plane_renders_the_tcf_at_every_hit() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), 50.0, "{}");
    let img = render(dir.path());
    assert_eq!(img.dimensions(), (64, 48));
    let tcf = tcf_of(CONTROLS);
    let mut s = Scratch::default();
    for (x, y, pixel) in img.enumerate_pixels() {
        let colour = tcf.evaluate(plane_hit(x, y), &mut s).colour;
        for c in 0..3 {
            let expected = i32::from(linear_to_srgb8(colour[c]));
            assert!(
                (i32::from(pixel[c]) - expected).abs() <= 1,
                "pixel ({x}, {y}) channel {c}: {} vs {expected}",
                pixel[c]
            );
        }
    }
}

#[test]
fn lambert_shading_and_background() {
    let dir = tempfile::tempdir().unwrap();
    // A small square (half-size 1): the image corners see the background.
    let project = r##"{"photos": {"shading": {"model": "lambert", "ambient": 0.2, "diffuse": 0.8, "direction": [0, 0.6, 0.8]}, "background": "#336699", "shadows": true}}"##;
    write_scene(dir.path(), 1.0, project);
    let img = render(dir.path());
    let tcf = tcf_of(CONTROLS);
    let mut s = Scratch::default();
    let mut hits = 0;
    for (x, y, pixel) in img.enumerate_pixels() {
        let p = plane_hit(x, y);
        let expected: [u8; 3] = if p.x.abs() < 0.99 && p.y.abs() < 0.99 {
            hits += 1;
            // n = +z towards the camera: factor 0.2 + 0.8 · 0.8; nothing casts a shadow.
            tcf.evaluate(p, &mut s)
                .colour
                .map(|c| linear_to_srgb8(c * 0.84))
        } else if p.x.abs() > 1.01 || p.y.abs() > 1.01 {
            [0x33, 0x66, 0x99]
        } else {
            continue; // the square's edge crosses this pixel
        };
        assert_pixel(pixel, &expected, 1, &format!("({x}, {y})"));
    }
    assert!(hits > 100);
}

#[test]
fn broken_scenes_are_rejected_before_work() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), 1.0, r#"{"photos": {"antialiasing": 0}}"#);
    let out = run_render(dir.path(), "out", &[], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("photos.antialiasing"));
    assert!(
        !dir.path().join("out").exists(),
        "nothing is written for a bad scene"
    );
    std::fs::remove_file(dir.path().join("mesh.obj")).unwrap();
    std::fs::write(dir.path().join("project.json"), "{}").unwrap();
    let out = run_render(dir.path(), "out", &[], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected a mesh file"));
}

#[test]
fn shadows_darken_exactly_the_occluded_part() {
    // A square occluder (half-size 0.5) floats at z = 1 over the plane; the light comes
    // from (0.6, 0, 0.8), so the plane point P is in shadow where |P.x + 0.75| < 0.5 and
    // |P.y| < 0.5.
    let dir = tempfile::tempdir().unwrap();
    let project = r#"{"photos": {"shading": {"ambient": 0.3, "diffuse": 0.7, "direction": [0.6, 0, 0.8]}, "shadows": true}}"#;
    write_scene(dir.path(), 50.0, project);
    std::fs::write(
        dir.path().join("mesh.obj"),
        "v -50 -50 0\nv 50 -50 0\nv 50 50 0\nv -50 50 0\nv -0.5 -0.5 1\nv 0.5 -0.5 1\nv 0.5 0.5 1\nv -0.5 0.5 1\nf 1 2 3 4\nf 5 6 7 8\n",
    )
    .unwrap();
    let img = render(dir.path());
    let tcf = tcf_of(CONTROLS);
    let mut s = Scratch::default();
    let (mut shadowed, mut lit) = (0, 0);
    for (x, y, pixel) in img.enumerate_pixels() {
        let p = plane_hit(x, y);
        // Where the camera sees the plane unobstructed (|0.8 P.x| > 0.55 or |0.8 P.y| > 0.55).
        if (0.8 * p.x).abs() < 0.55 && (0.8 * p.y).abs() < 0.55 {
            continue;
        }
        let factor = if (p.x + 0.75).abs() < 0.45 && p.y.abs() < 0.45 {
            shadowed += 1;
            0.3
        } else if (p.x + 0.75).abs() > 0.55 || p.y.abs() > 0.55 {
            lit += 1;
            0.3 + 0.7 * 0.8
        } else {
            continue;
        };
        let expected = tcf
            .evaluate(p, &mut s)
            .colour
            .map(|c| linear_to_srgb8(c * factor));
        assert_pixel(pixel, &expected, 1, &format!("({x}, {y}) at {p}"));
    }
    assert!(shadowed > 20 && lit > 500, "{shadowed} shadowed, {lit} lit");
}

#[test]
fn antialiasing_averages_stratified_samples_and_threads_do_not_matter() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), 50.0, r#"{"photos": {"antialiasing": 4}}"#);
    let img = render(dir.path());
    let tcf = tcf_of(CONTROLS);
    let mut s = Scratch::default();
    for (x, y, pixel) in img.enumerate_pixels() {
        let mut mean = [0.0; 3];
        for (dx, dy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
            let (o, d) = camera()
                .ray(DVec2::new(f64::from(x) + dx, f64::from(y) + dy))
                .unwrap();
            let c = tcf.evaluate(o + d * (-o.z / d.z), &mut s).colour;
            (0..3).for_each(|k| mean[k] += c[k] / 4.0);
        }
        for c in 0..3 {
            assert!(
                (i32::from(pixel[c]) - i32::from(linear_to_srgb8(mean[c]))).abs() <= 1,
                "({x}, {y})"
            );
        }
    }
    // One thread or two: the same bytes.
    let one = run_render(dir.path(), "one", &[], &[("RAYON_NUM_THREADS", "1")]);
    assert!(one.status.success());
    let two = std::fs::read(dir.path().join("out/top.png")).unwrap();
    assert_eq!(std::fs::read(dir.path().join("one/top.png")).unwrap(), two);
}

#[test]
fn auxiliary_images_show_mask_depth_normals_and_phase() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), 1.0, "{}");
    let out = dir.path().join("out");
    let status = run_render(
        dir.path(),
        "out",
        &["--aux", "mask,depth,normals,phase"],
        &[],
    );
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let mask = image::open(out.join("top.mask.png")).unwrap().to_luma8();
    let depth = image::open(out.join("top.depth.png")).unwrap().to_luma16();
    let normals = image::open(out.join("top.normals.png")).unwrap().to_rgb8();
    let phase = image::open(out.join("top.phase.png")).unwrap().to_luma16();
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("top.aux.json")).unwrap()).unwrap();
    // The plane is 5 below the camera everywhere: a constant depth.
    assert!((sidecar["depth"]["range"]["min"].as_f64().unwrap() - 5.0).abs() < 1e-9);
    let tcf = tcf_of(CONTROLS);
    let mut s = Scratch::default();
    let mut hits = 0;
    for (x, y, m) in mask.enumerate_pixels() {
        let p = plane_hit(x, y);
        let inside = p.x.abs() < 0.99 && p.y.abs() < 0.99;
        let outside = p.x.abs() > 1.01 || p.y.abs() > 1.01;
        if inside {
            hits += 1;
            assert_eq!(m[0], 255);
            assert_ne!(depth.get_pixel(x, y)[0], 0);
            assert_eq!(normals.get_pixel(x, y).0, [128, 128, 255]);
            let phi = tcf.evaluate_with_gradient(p, &mut s).phase.unwrap();
            let expected = ((phi - phi.floor()) * 65535.0).round();
            let got = f64::from(phase.get_pixel(x, y)[0]);
            // frac wraps at 0 ≡ 1.
            let diff = (got - expected).abs();
            assert!(
                diff <= 2.0 || diff >= 65533.0,
                "({x}, {y}): {got} vs {expected}"
            );
        } else if outside {
            assert_eq!(
                (m[0], depth.get_pixel(x, y)[0], phase.get_pixel(x, y)[0]),
                (0, 0, 0)
            );
        }
    }
    assert!(hits > 100);
}

#[test]
fn bump_mapping_tilts_the_shading_normal_by_the_value_gradient() {
    // One sine point: v = (1 + sin 2πx)/2 on the plane, ∇v = (π cos 2πx, 0, 0). With the
    // light along +z (ambient 0, diffuse 1) the bent normal normalise(n − h∇v) gives the
    // factor 1/√(1 + (hπ cos 2πx)²).
    let dir = tempfile::tempdir().unwrap();
    write_scene(
        dir.path(),
        50.0,
        r#"{"photos": {"shading": {"ambient": 0, "diffuse": 1, "direction": [0, 0, 1]}, "bump": 0.2}}"#,
    );
    let sine = r#"{"control_points": [{"position": [0, 0, 0], "texture": "sine", "colour1": [0.2, 0.2, 0.2], "colour2": [0.9, 0.9, 0.9]}]}"#;
    std::fs::write(dir.path().join("controls.json"), sine).unwrap();
    let img = render(dir.path());
    let tcf = tcf_of(sine);
    let mut s = Scratch::default();
    let mut tilted = 0;
    for (x, y, pixel) in img.enumerate_pixels() {
        let p = plane_hit(x, y);
        let slope = 0.2 * std::f64::consts::PI * (std::f64::consts::TAU * p.x).cos();
        let factor = 1.0 / (1.0 + slope * slope).sqrt();
        if factor < 0.9 {
            tilted += 1;
        }
        let expected = tcf
            .evaluate(p, &mut s)
            .colour
            .map(|c| linear_to_srgb8(c * factor));
        assert_pixel(pixel, &expected, 1, &format!("({x}, {y})"));
    }
    assert!(tilted > 100, "{tilted}");
}

#[test]
fn a_sphere_renders_the_tcf_at_its_closed_form_hits() {
    // A finely tessellated unit sphere at the origin seen by the camera 5 above it: away
    // from the silhouette, every pixel is the TCF colour at the analytic ray–sphere hit
    // (the tessellation moves the surface by at most ~2e-4, under one code value here).
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), 1.0, "{}");
    let (rings, segments) = (128u32, 256u32);
    let mut obj = String::new();
    for i in 0..=rings {
        let theta = std::f64::consts::PI * f64::from(i) / f64::from(rings);
        for j in 0..segments {
            let phi = std::f64::consts::TAU * f64::from(j) / f64::from(segments);
            obj += &format!(
                "v {} {} {}\n",
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos()
            );
        }
    }
    let index = |i: u32, j: u32| i * segments + j % segments + 1;
    for i in 0..rings {
        for j in 0..segments {
            obj += &format!(
                "f {} {} {} {}\n",
                index(i, j),
                index(i + 1, j),
                index(i + 1, j + 1),
                index(i, j + 1)
            );
        }
    }
    std::fs::write(dir.path().join("mesh.obj"), obj).unwrap();
    let img = render(dir.path());
    let tcf = tcf_of(CONTROLS);
    let mut s = Scratch::default();
    let mut checked = 0;
    for (x, y, pixel) in img.enumerate_pixels() {
        let (o, d) = camera()
            .ray(DVec2::new(f64::from(x) + 0.5, f64::from(y) + 0.5))
            .unwrap();
        // |o + t d| = 1: t² + 2(o·d)t + |o|² − 1 = 0 (d is unit).
        let b = o.dot(d);
        let disc = b * b - (o.length_squared() - 1.0);
        if disc < 0.05 {
            continue; // a miss, or too close to the silhouette
        }
        let p = o + d * (-b - disc.sqrt());
        let expected = tcf.evaluate(p, &mut s).colour.map(linear_to_srgb8);
        assert_pixel(pixel, &expected, 2, &format!("({x}, {y}) at {p}"));
        checked += 1;
    }
    assert!(checked > 50, "{checked}");
}

#[test]
fn a_render_s_own_centre_rays_give_its_coverage() {
    // A square smaller than the view, so the image has both object and background; every
    // sampling, odd (the centre ray among the render's) and even (cast apart).
    let mesh = tcf::io::obj::parse(
        b"v -0.9 -0.7 0\nv 1.1 -0.7 0\nv 1.1 0.8 0\nv -0.9 0.8 0\nf 1 2 3 4\n",
        Path::new("square.obj"),
    )
    .unwrap();
    let bvh = tcf::geometry::bvh::Bvh::new(&mesh);
    let tcf = tcf_of(CONTROLS);
    let camera = camera();
    for samples in [1, 4, 9, 16] {
        let photos: tcf::project::Photos =
            serde_json::from_str(&format!(r#"{{"antialiasing": {samples}}}"#)).unwrap();
        let effects = tcf::render::Effects::from_photos(&photos);
        let renderer = tcf::render::Renderer::new(&mesh, &bvh, &tcf, &effects);
        let (image, hits) = renderer.render_with_coverage(&camera, || {});
        assert_eq!(hits, renderer.coverage(&camera), "{samples} samples");
        assert_eq!(image, renderer.render(&camera, || {}));
        let object = hits.iter().filter(|h| **h).count();
        assert!(object > 100 && object < 64 * 48 - 100, "{object}");
    }
}
