//! The COLMAP reader and camera models on real models nobody here wrote
//! (`../shared/data/real/colmap_*`), read in place; skipped where that folder is absent.

use std::collections::HashMap;

use glam::{DVec2, DVec3};
use std::path::Path;
use tcf::geometry::camera::CameraModel;

use tcf::io::colmap;
use tcf::verify::alignment;

use crate::common::shared_data;

#[test]
fn statue_of_liberty_reprojects_its_own_points() {
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let dataset = real.join("colmap_statue_of_liberty");
    let dir = colmap::find_model_dir(&dataset).unwrap();
    assert!(dir.ends_with("sparse/0"));
    let model = colmap::read(&dir).unwrap();
    assert_eq!(model.cameras.len(), 1);
    assert_eq!(model.cameras[&1].model, CameraModel::SimpleRadial);
    assert_eq!(model.images.len(), 40);
    // The oracle of SOURCE.md: reprojecting every observed 3D point with COLMAP's
    // conventions gives 7,760 observations, mean error 1.22 px, maximum 3.90 px.
    let points3d: HashMap<i64, DVec3> = std::fs::read_to_string(dir.join("points3D.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l
                .split_whitespace()
                .take(4)
                .map(|v| v.parse().unwrap())
                .collect();
            (f[0] as i64, DVec3::new(f[1], f[2], f[3]))
        })
        .collect();
    let text = std::fs::read_to_string(dir.join("images.txt")).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    let (mut count, mut sum, mut max) = (0usize, 0.0, 0.0f64);
    for pair in lines.chunks(2) {
        let id: u32 = pair[0].split_whitespace().next().unwrap().parse().unwrap();
        let image = model.images.iter().find(|i| i.id == id).unwrap();
        let camera = model.posed_camera(image).unwrap();
        let values: Vec<f64> = pair[1]
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        for obs in values.chunks(3) {
            let Some(point) = points3d.get(&(obs[2] as i64)) else {
                continue;
            };
            let pixel = camera
                .project(*point)
                .expect("observed points are in front");
            let error = (pixel - DVec2::new(obs[0], obs[1])).length();
            count += 1;
            sum += error;
            max = max.max(error);
        }
    }
    assert_eq!(count, 7_760);
    let mean = sum / count as f64;
    assert!((mean - 1.22).abs() < 0.01, "mean {mean}");
    assert!((max - 3.90).abs() < 0.01, "max {max}");
    // Written and read back, the model is unchanged.
    let out = tempfile::tempdir().unwrap();
    colmap::write(&model, out.path()).unwrap();
    assert_eq!(colmap::read(out.path()).unwrap(), model);
}

#[test]
fn a_real_marble_heads_cameras_parse() {
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let path = real.join("colmap_alexander_marble_head/sparse/0/cameras.txt");
    let text = std::fs::read_to_string(&path).unwrap();
    let cameras = colmap::parse_cameras(&text, &path).unwrap();
    let k = cameras[&1].intrinsics();
    assert_eq!((k.width, k.height), (3376, 3376));
    assert_eq!((k.fx, k.cx, k.cy), (4361.9, 1688.0, 1688.0));
    // Every pixel of the 3376² image back-projects and reprojects to itself.
    for i in 0..=16 {
        for j in 0..=16 {
            let pixel = DVec2::new(3376.0 * f64::from(i) / 16.0, 3376.0 * f64::from(j) / 16.0);
            let n = k.normalised_from_pixel(pixel).unwrap();
            assert!((k.pixel_from_normalised(n) - pixel).length() < 1e-9);
        }
    }
}

#[test]
fn real_photographs_decode_whole_and_refuse_to_when_cut_short() {
    // The photographs of a real COLMAP chain (baseline JPEG from a camera) and the
    // progressive JPEG of the Alexander texture decode in strict mode; cut in half, both
    // are refused, naming the file, where the image crate alone returned grey pixels.
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let files = [
        real.join("alexander_sfm/images/DSC05103.JPG"),
        real.join("colmap_alexander_marble_head/texture/alexander.jpg"),
    ];
    for path in files.iter().filter(|p| p.is_file()) {
        let bytes = std::fs::read(path).unwrap();
        let whole = tcf::io::image::decode_photograph(&bytes, path).unwrap();
        assert!(whole.width > 100 && whole.height > 100);
        let e = tcf::io::image::decode_photograph(&bytes[..bytes.len() / 2], path)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        let name = path.file_name().unwrap().to_string_lossy();
        assert!(
            e.contains(name.as_ref()) && e.contains("decodes whole"),
            "{e}"
        );
    }
}

#[test]
fn colmaps_binary_model_reads_as_its_own_text_conversion() {
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    // alexander_sfm: the mapper's sparse/0/*.bin, and model_converter's text of them in the
    // dataset folder itself.
    let dataset = real.join("alexander_sfm");
    let binary = colmap::read(&dataset.join("sparse/0")).unwrap();
    let text = colmap::read(&dataset).unwrap();
    assert_eq!(binary.cameras, text.cameras);
    assert_eq!(binary.images.len(), 52);
    let mut names: Vec<&str> = binary.images.iter().map(|i| i.name.as_str()).collect();
    names.sort_unstable();
    let mut text_names: Vec<&str> = text.images.iter().map(|i| i.name.as_str()).collect();
    text_names.sort_unstable();
    assert_eq!(names, text_names);
    for image in &binary.images {
        // The text holds 17 significant digits: the same doubles to an ulp (COLMAP's
        // converter renormalises a quaternion or two).
        let other = text.image(&image.name).unwrap();
        assert_eq!((image.id, image.camera_id), (other.id, other.camera_id));
        let values = image.quaternion_wxyz.iter().chain(&image.translation);
        let others = other.quaternion_wxyz.iter().chain(&other.translation);
        for (a, b) in values.zip(others) {
            assert!(
                (a - b).abs() <= 1e-15 * a.abs().max(1.0),
                "{}: {a} {b}",
                image.name
            );
        }
    }
    assert_eq!(binary.cameras[&1].model, CameraModel::SimpleRadial);
    assert_eq!(
        (binary.cameras[&1].width, binary.cameras[&1].height),
        (1200, 1200)
    );

    // The binary model alone, where a dataset has only what the mapper wrote, is found
    // under sparse/0 and read.
    let alone = tempfile::tempdir().unwrap();
    let sparse = alone.path().join("sparse/0");
    std::fs::create_dir_all(&sparse).unwrap();
    for file in ["cameras.bin", "images.bin"] {
        std::fs::copy(dataset.join("sparse/0").join(file), sparse.join(file)).unwrap();
    }
    let dir = colmap::find_model_dir(alone.path()).unwrap();
    assert!(dir.ends_with("sparse/0"));
    assert_eq!(colmap::read(&dir).unwrap(), binary);
    // Beside a text model that disagrees with it, the binary is named.
    colmap::write(&binary, &sparse).unwrap();
    assert_eq!(colmap::read(&sparse).unwrap(), binary);
    let mut moved = binary.clone();
    moved.images[3].translation[0] += 0.01;
    colmap::write(&moved, &sparse).unwrap();
    let e = colmap::read(&sparse).unwrap_err().to_string();
    assert!(e.contains("images.txt: image \"DSC05"), "{e}");
    assert!(
        e.contains("expected the model images.bin beside it holds"),
        "{e}"
    );
}

#[test]
fn alexanders_renders_line_up_with_its_masks_but_for_the_one_shifted_off_the_stone() {
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    // The dataset as it is on disk: text and binary model, raster masks, five photographs
    // COLMAP did not register, no annotations.
    let dataset = tcf::dataset::Dataset::load(&real.join("alexander_sfm")).unwrap();
    assert_eq!(dataset.photos.len(), 52);
    assert_eq!(
        dataset.left_out.unposed_photographs,
        [
            "DSC05096.JPG",
            "DSC05097.JPG",
            "DSC05102.JPG",
            "DSC05103.JPG",
            "DSC05104.JPG"
        ]
    );
    assert_eq!(dataset.left_out.masks_without_photograph.len(), 5);
    assert!(dataset.photos.iter().all(|p| p.raster_mask.is_some()));
    let set = tcf::tcf::ControlSet::from_json(
        r#"{"version": 1, "control_points": [{"position": [0, 0, 0], "texture": "sine"}]}"#,
        Path::new("set"),
    )
    .unwrap();
    let tcf = tcf::tcf::Tcf::new(&set, dataset.project.pattern);
    let effects = tcf::render::Effects::from_photos(&dataset.project.photos);
    let renderer = tcf::render::Renderer::new(&dataset.mesh, &dataset.bvh, &tcf, &effects);
    let measured: Vec<(String, alignment::Alignment)> = dataset
        .photos
        .iter()
        .map(|photo| {
            let hit = renderer.coverage(&photo.camera);
            let mask = alignment::photo_mask(photo).unwrap();
            let (w, h) = (
                photo.camera.intrinsics.width,
                photo.camera.intrinsics.height,
            );
            let a = alignment::measure(&hit, &mask, w as usize, h as usize);
            (photo.name.clone(), a)
        })
        .collect();
    let overall =
        alignment::AlignmentOverall::of(measured.iter().map(|(n, a)| (n.as_str(), a))).unwrap();
    // SOURCE.md: median 0.90, 0.79–0.97 but for DSC05138 (its upstream mask off the stone).
    assert!(overall.median_iou.unwrap() >= 0.85, "{overall:?}");
    assert_eq!(overall.disagreeing, ["DSC05138.JPG"]);
    let worst_kept = measured
        .iter()
        .filter(|(n, _)| n != "DSC05138.JPG")
        .filter_map(|(_, a)| a.iou)
        .fold(1.0, f64::min);
    assert!(worst_kept > 0.75, "{worst_kept}");
}
