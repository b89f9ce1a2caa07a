//! The labelme reader on real labelme output (`../shared/data/real/labelme_examples`),
//! read in place; skipped where that folder is absent. And the writer's files compared with
//! labelme's own in structure, so they open in labelme.

use glam::DVec2;
use tcf::io::labelme;

use crate::common::shared_data;

#[test]
fn real_labelme_files_read() {
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let dir = real.join("labelme_examples");
    // primitives.json (labelme 5.7.0): one `line` and one `linestrip`, besides rectangles,
    // circles, a polygon, a point and a mask; labelled by their type.
    let a = labelme::read(&dir.join("primitives/primitives.json"), "line").unwrap();
    assert_eq!(a.strokes.len(), 1);
    assert_eq!(
        a.strokes[0],
        vec![DVec2::new(188.0, 178.0), DVec2::new(160.0, 224.0)]
    );
    assert_eq!((a.width, a.height), (Some(560), Some(450)));
    let b = labelme::read(&dir.join("primitives/primitives.json"), "line_strip").unwrap();
    assert_eq!(b.strokes.len(), 1);
    assert_eq!(b.strokes[0].len(), 3);
    // The same drawing in labelme 4.0.0's format, with its colour fields.
    let old = labelme::read(
        &dir.join("primitives/primitives_v4.0.0_with_colors.json"),
        "line",
    )
    .unwrap();
    assert_eq!(old.strokes, a.strokes);
    // A polygon-only file has no strokes and no mask (its polygons are labelled by class).
    let voc = labelme::read(&dir.join("instance_segmentation/2011_000025.json"), "vein").unwrap();
    assert!(voc.strokes.is_empty() && voc.masks.is_empty());
    assert_eq!((voc.width, voc.height), (Some(500), Some(375)));
}

#[test]
fn written_files_have_labelmes_own_structure() {
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let theirs: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(real.join("labelme_examples/primitives/primitives.json")).unwrap(),
    )
    .unwrap();
    let ours: serde_json::Value = serde_json::from_str(&labelme::to_json(
        "a.png",
        64,
        48,
        &[vec![DVec2::new(1.0, 2.0), DVec2::new(3.0, 4.0)]],
        &[vec![DVec2::ZERO, DVec2::X, DVec2::Y]],
        "vein",
    ))
    .unwrap();
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    // The same top-level fields (labelme 5.7.0 writes imageData only when embedding).
    let mut expected = keys(&theirs);
    if !expected.contains(&"imageData".to_string()) {
        expected.push("imageData".into());
        expected.sort();
    }
    assert_eq!(keys(&ours), expected);
    // Every shape has the same fields as labelme's own shapes.
    let their_shape = keys(&theirs["shapes"][0]);
    for shape in ours["shapes"].as_array().unwrap() {
        assert_eq!(keys(shape), their_shape);
    }
    assert_eq!(ours["shapes"][0]["shape_type"], "linestrip");
}
