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
    let set = ControlSet::from_json(CONTROLS, Path::new("c")).unwrap();
    let tcf = Tcf::new(&set, PatternParams::default());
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
    let set = ControlSet::from_json(CONTROLS, Path::new("c")).unwrap();
    let tcf = Tcf::new(&set, PatternParams::default());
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
        for c in 0..3 {
            assert!(
                (i32::from(pixel[c]) - i32::from(expected[c])).abs() <= 1,
                "({x}, {y}): {pixel:?} vs {expected:?}"
            );
        }
    }
    assert!(hits > 100);
}

#[test]
fn broken_scenes_are_rejected_before_work() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), 1.0, r#"{"photos": {"antialiasing": 0}}"#);
    let out = Command::new(TCF)
        .arg("render")
        .arg(dir.path())
        .arg("-o")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("photos.antialiasing"));
    assert!(
        !dir.path().join("out").exists(),
        "nothing is written for a bad scene"
    );
    std::fs::remove_file(dir.path().join("mesh.obj")).unwrap();
    std::fs::write(dir.path().join("project.json"), "{}").unwrap();
    let out = Command::new(TCF)
        .arg("render")
        .arg(dir.path())
        .arg("-o")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected a mesh file"));
}
