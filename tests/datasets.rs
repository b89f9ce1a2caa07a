//! Datasets as photogrammetry tools lay them out (SPEC §5): COLMAP's binary model alone,
//! object masks as images, photographs the model does not pose, labelme files of no
//! photograph, and no strokes at all; each used, named or refused as the README says.

use std::path::Path;
use std::process::{Command, Output};

use crate::common::{SINE, simulate, sphere_scene};

const TCF: &str = env!("CARGO_BIN_EXE_tcf");

/// `tcf fit DATA -o OUT` (quiet unless `loud`).
fn fit(data: &Path, out: &Path, loud: bool) -> Output {
    let mut command = Command::new(TCF);
    command.arg("fit").arg(data).arg("-o").arg(out);
    if !loud {
        command.arg("--quiet");
    }
    command.output().unwrap()
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// A simulated sphere dataset with few strokes, fitted fast.
fn dataset(dir: &Path) -> std::path::PathBuf {
    sphere_scene(
        dir,
        SINE,
        r#"{"fit": ["rotation", "scale"], "annotations": {"max_strokes": 8}}"#,
    );
    let data = dir.join("data");
    simulate(dir, &data);
    data
}

#[test]
fn a_binary_model_alone_fits_as_its_text() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let text = fit(&data, &dir.path().join("text"), false);
    assert!(
        text.status.success(),
        "{}",
        String::from_utf8_lossy(&text.stderr)
    );
    // What COLMAP's mapper leaves: sparse/0/{cameras,images}.bin and nothing else.
    let model = tcf::io::colmap::read(&data).unwrap();
    let (cameras, images) = tcf::io::colmap::binary::encode(&model);
    let sparse = data.join("sparse/0");
    std::fs::create_dir_all(&sparse).unwrap();
    std::fs::write(sparse.join("cameras.bin"), &cameras).unwrap();
    std::fs::write(sparse.join("images.bin"), &images).unwrap();
    // Beside the text that agrees, the text is read; then alone.
    let both = fit(&data, &dir.path().join("both"), false);
    assert!(
        both.status.success(),
        "{}",
        String::from_utf8_lossy(&both.stderr)
    );
    std::fs::remove_file(data.join("cameras.txt")).unwrap();
    std::fs::remove_file(data.join("images.txt")).unwrap();
    let binary = fit(&data, &dir.path().join("binary"), false);
    assert!(
        binary.status.success(),
        "{}",
        String::from_utf8_lossy(&binary.stderr)
    );
    let controls = |name: &str| std::fs::read(dir.path().join(name).join("controls.json")).unwrap();
    assert_eq!(controls("binary"), controls("text"));
    assert_eq!(controls("both"), controls("text"));
    // Cut short: refused with the byte, nothing written.
    std::fs::write(sparse.join("images.bin"), &images[..images.len() - 3]).unwrap();
    let out = dir.path().join("cut");
    let cut = fit(&data, &out, false);
    let stderr = String::from_utf8_lossy(&cut.stderr);
    assert_eq!(cut.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("sparse/0/images.bin: byte "), "{stderr}");
    assert!(stderr.contains("found the end of the file"), "{stderr}");
    assert!(!out.exists());
}

/// Writes `masks/<stem>.png` for every photograph of `data`: object where `object(x, y)`.
fn write_masks(data: &Path, width: u32, height: u32, object: impl Fn(&str, u32, u32) -> bool) {
    std::fs::create_dir_all(data.join("masks")).unwrap();
    for stem in ["view0", "view1", "view2"] {
        let samples: Vec<u8> = (0..height)
            .flat_map(|y| (0..width).map(move |x| (x, y)))
            .flat_map(|(x, y)| [if object(stem, x, y) { 255 } else { 0 }; 3])
            .collect();
        let path = data.join("masks").join(format!("{stem}.png"));
        tcf::io::image::write_rgb8_png(&path, width, height, &samples).unwrap();
    }
}

#[test]
fn mask_images_keep_out_what_they_leave_out() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let whole = fit(&data, &dir.path().join("whole"), false);
    assert!(whole.status.success());
    let whole = summary(&dir.path().join("whole"));
    assert_eq!(whole["observations"]["dropped"]["outside_mask"], 0);
    // view1's mask empty (every stroke of it named), the others the left half.
    write_masks(&data, 320, 240, |stem, x, _| stem != "view1" && x < 160);
    let out = dir.path().join("masked");
    let masked = fit(&data, &out, true);
    let stderr = String::from_utf8_lossy(&masked.stderr);
    assert!(masked.status.success(), "{stderr}");
    let s = summary(&out);
    let dropped = s["observations"]["dropped"]["outside_mask"]
        .as_u64()
        .unwrap();
    assert!(dropped > 0, "{}", s["observations"]);
    let named = s["left_out"]["strokes_outside_masks"].as_array().unwrap();
    let view1 = tcf::io::labelme::read(&data.join("annotations/view1.json"), "vein").unwrap();
    let in_view1 = named.iter().filter(|n| n["photo"] == "view1.png").count();
    assert_eq!(in_view1, view1.strokes.len(), "{named:?}");
    assert!(
        stderr.contains("strokes that lie wholly outside their photograph's mask"),
        "{stderr}"
    );
    // The pixels are masked too: fewer colour samples.
    let colours = |s: &serde_json::Value| s["observations"]["colour_samples"].as_u64().unwrap();
    assert!(
        colours(&s) < colours(&whole) / 2,
        "{} of {}",
        colours(&s),
        colours(&whole)
    );
    // The verification names them too, and measures the renders against the masks, none
    // of which is the sphere's outline (half an image, nothing): every one disagrees.
    let verified = dir.path().join("verified");
    let o = Command::new(TCF)
        .arg("verify")
        .arg(&data)
        .arg("--controls")
        .arg(out.join("controls.json"))
        .arg("-o")
        .arg(&verified)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(verified.join("metrics.json")).unwrap())
            .unwrap();
    let named_again = metrics["left_out"]["strokes_outside_masks"]
        .as_array()
        .unwrap();
    assert_eq!(named_again.len(), named.len(), "{}", metrics["left_out"]);
    let alignment = &metrics["overall"]["alignment"];
    assert_eq!(alignment["photographs"], 3);
    assert_eq!(
        alignment["disagreeing"],
        serde_json::json!(["view0.png", "view1.png", "view2.png"])
    );
    assert_eq!(metrics["photos"][1]["alignment"]["iou"], 0.0);
    // A mask of another size than its photograph: bad input, named, nothing written.
    write_masks(&data, 320, 239, |_, _, _| true);
    let out = dir.path().join("wrong");
    let wrong = fit(&data, &out, false);
    let stderr = String::from_utf8_lossy(&wrong.stderr);
    assert_eq!(wrong.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("masks/view0.png: image size: expected a mask of its photograph's 320 × 240, found 320 × 239"), "{stderr}");
    assert!(!out.exists());
}

#[test]
fn files_no_photograph_uses_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    // A photograph the mapper did not register, and its labelme file.
    std::fs::copy(
        data.join("images/view0.png"),
        data.join("images/unregistered.png"),
    )
    .unwrap();
    std::fs::copy(
        data.join("annotations/view0.json"),
        data.join("annotations/unregistered.json"),
    )
    .unwrap();
    let out = dir.path().join("fit");
    let o = fit(&data, &out, true);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("left out 1 photographs under images/ the model does not pose"),
        "{stderr}"
    );
    assert!(stderr.contains("unregistered.png"), "{stderr}");
    assert!(
        stderr.contains("left out 1 labelme files under annotations/"),
        "{stderr}"
    );
    let left_out = &summary(&out)["left_out"];
    assert_eq!(
        left_out["unposed_photographs"],
        serde_json::json!(["unregistered.png"])
    );
    assert_eq!(
        left_out["annotations_without_photograph"],
        serde_json::json!(["unregistered.json"])
    );
    assert_eq!(left_out["masks_without_photograph"], serde_json::json!([]));
}

#[test]
fn without_strokes_the_fit_says_so_and_refuses_what_nothing_determines() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    // Every stroke relabelled: none is a vein.
    for stem in ["view0", "view1", "view2"] {
        let path = data.join("annotations").join(format!("{stem}.json"));
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, text.replace("\"vein\"", "\"Vein\"")).unwrap();
    }
    // Nothing determines the geometry: no stroke, no photographs' field, no pixels.
    let project = r#"{"fit": ["rotation", "scale"],
        "solver": {"photograph_field": false, "photometric_weight": 0}}"#;
    std::fs::write(data.join("project.json"), project).unwrap();
    let out = dir.path().join("refused");
    let o = fit(&data, &out, false);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("annotations: vein strokes: expected something that determines"),
        "{stderr}"
    );
    assert!(stderr.contains("only lines labelled \"Vein\""), "{stderr}");
    assert!(stderr.contains("draw vein strokes in labelme"), "{stderr}");
    assert!(!out.exists());
    // With the photographs' field (the default), said before the fit, and fitted.
    std::fs::write(
        data.join("project.json"),
        r#"{"fit": ["rotation", "scale"]}"#,
    )
    .unwrap();
    let out = dir.path().join("photographs");
    let o = fit(&data, &out, true);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let first = stderr.lines().position(|l| l.contains("no vein strokes"));
    let stage = stderr.lines().position(|l| l.contains("parameters"));
    assert!(first.is_some() && first < stage, "{stderr}");
    assert_eq!(summary(&out)["observations"]["strokes"], 0);
}

#[test]
fn masks_of_the_mesh_itself_line_up_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    // The scene's own object masks, from tcf render: the verification's renders meet them
    // pixel for pixel.
    let renders = dir.path().join("renders");
    let o = Command::new(TCF)
        .arg("render")
        .arg(dir.path())
        .args(["--aux", "mask", "-o"])
        .arg(&renders)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::create_dir(data.join("masks")).unwrap();
    for stem in ["view0", "view1", "view2"] {
        std::fs::copy(
            renders.join(format!("{stem}.mask.png")),
            data.join("masks").join(format!("{stem}.png")),
        )
        .unwrap();
    }
    let out = dir.path().join("verified");
    let o = Command::new(TCF)
        .arg("verify")
        .arg(&data)
        .arg("--controls")
        .arg(data.join("truth.json"))
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("alignment with the masks of 3 photographs: IoU median 1.000"),
        "{stderr}"
    );
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    for photo in metrics["photos"].as_array().unwrap() {
        assert_eq!(photo["alignment"]["iou"], 1.0, "{photo}");
        assert_eq!(photo["alignment"]["boundary_offset_px"], 0.0);
    }
    assert_eq!(
        metrics["overall"]["alignment"]["disagreeing"],
        serde_json::json!([])
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("alt=\"alignment\""));
}
