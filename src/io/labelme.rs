//! labelme annotation files (SPEC §5): one JSON per photograph, in labelme's own format.
//!
//! Reading keeps what tcf uses: `line` and `linestrip` shapes with the vein label become
//! vein strokes; `polygon` shapes labelled `mask` limit the object region; every other
//! shape is ignored. labelme's many optional fields (`group_id`, `flags`, `description`,
//! colours, `imageData`, …) are accepted and ignored, as labelme itself does across its
//! versions. Points are `[x, y]` in image pixels, (0, 0) at the top-left corner.
//!
//! Writing produces what labelme 5 writes, so the files open in labelme itself.

use std::path::Path;

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::error::{InputError, Result};

/// The label of the object-outline polygons.
pub const MASK_LABEL: &str = "mask";
/// The labelme version written into files.
pub const WRITTEN_VERSION: &str = "5.7.0";
/// How far outside the image a point may lie before the file is rejected, pixels (a click
/// on the border may land half a pixel out).
const OFF_IMAGE_TOLERANCE_PX: f64 = 1.0;

/// The shape types labelme knows.
const SHAPE_TYPES: [&str; 10] = [
    "polygon",
    "rectangle",
    "circle",
    "line",
    "point",
    "linestrip",
    "points",
    "mask",
    "ai_polygon",
    "ai_mask",
];

#[derive(Debug, Deserialize, Serialize)]
struct RawFile {
    /// Required: every labelme file has it, and it tells a labelme file from other JSON.
    shapes: Vec<RawShape>,
    #[serde(rename = "imagePath", default)]
    image_path: Option<String>,
    #[serde(rename = "imageWidth", default)]
    image_width: Option<u32>,
    #[serde(rename = "imageHeight", default)]
    image_height: Option<u32>,
}

#[derive(Debug, Deserialize, Serialize)]
struct RawShape {
    label: String,
    points: Vec<[f64; 2]>,
    #[serde(default = "polygon")]
    shape_type: String,
}

fn polygon() -> String {
    "polygon".into()
}

/// The annotations of one photograph that tcf uses.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Annotations {
    /// `imagePath` as written (relative to the JSON's folder).
    pub image_path: Option<String>,
    /// `imageWidth`, pixels.
    pub width: Option<u32>,
    /// `imageHeight`, pixels.
    pub height: Option<u32>,
    /// Vein strokes: polylines of at least two points, in file order.
    pub strokes: Vec<Vec<DVec2>>,
    /// Object-outline polygons (`mask`).
    pub masks: Vec<Vec<DVec2>>,
    /// The labels of the lines and line strips not read as vein strokes, each once, in
    /// file order (a vein label spelt another way shows here).
    pub other_line_labels: Vec<String>,
}

/// Reads a labelme file, keeping strokes labelled `vein_label`.
pub fn read(path: &Path, vein_label: &str) -> Result<Annotations> {
    Ok(parse(&crate::io::read_text(path)?, path, vein_label)?)
}

/// Parses labelme JSON; `file` names it in errors.
pub fn parse(text: &str, file: &Path, vein_label: &str) -> Result<Annotations, InputError> {
    let raw: RawFile = crate::io::parse_json(text, file)?;
    // Every point of every shape fits the image turned a quarter: drawn on a picture shown
    // turned by its EXIF orientation.
    let turned = match (raw.image_width, raw.image_height) {
        (Some(w), Some(h)) if w != h => raw.shapes.iter().flat_map(|s| &s.points).all(|p| {
            let t = OFF_IMAGE_TOLERANCE_PX;
            p[0] >= -t && p[1] >= -t && p[0] <= f64::from(h) + t && p[1] <= f64::from(w) + t
        }),
        _ => false,
    };
    let mut out = Annotations {
        image_path: raw.image_path,
        width: raw.image_width,
        height: raw.image_height,
        ..Annotations::default()
    };
    for (i, shape) in raw.shapes.into_iter().enumerate() {
        let place = |field: &str| format!("shapes[{i}].{field}");
        if !SHAPE_TYPES.contains(&shape.shape_type.as_str()) {
            return Err(InputError::new(
                file,
                place("shape_type"),
                format!(
                    "expected a labelme shape type ({}), found {:?}",
                    SHAPE_TYPES.join(", "),
                    shape.shape_type
                ),
            ));
        }
        let is_stroke =
            shape.label == vein_label && matches!(shape.shape_type.as_str(), "line" | "linestrip");
        let is_mask = shape.label == MASK_LABEL && shape.shape_type == "polygon";
        if !(is_stroke || is_mask) {
            if matches!(shape.shape_type.as_str(), "line" | "linestrip")
                && !out.other_line_labels.contains(&shape.label)
            {
                out.other_line_labels.push(shape.label);
            }
            continue;
        }
        let needed = if is_stroke { 2 } else { 3 };
        if shape.points.len() < needed {
            return Err(InputError::new(
                file,
                place("points"),
                format!(
                    "expected at least {needed} points for a {} {:?}, found {}",
                    shape.shape_type,
                    shape.label,
                    shape.points.len()
                ),
            ));
        }
        let points: Vec<DVec2> = shape.points.iter().map(|p| DVec2::from_array(*p)).collect();
        if let (Some(w), Some(h)) = (out.width, out.height) {
            let t = OFF_IMAGE_TOLERANCE_PX;
            if let Some((k, p)) = points.iter().enumerate().find(|(_, p)| {
                p.x < -t || p.y < -t || p.x > f64::from(w) + t || p.y > f64::from(h) + t
            }) {
                let hint = if turned {
                    format!(
                        "; every point fits a {h} × {w} image: drawn on the photograph shown \
                         turned by its EXIF orientation? tcf, like COLMAP, uses the pixels as \
                         stored: annotate the photograph unturned"
                    )
                } else {
                    String::new()
                };
                return Err(InputError::new(
                    file,
                    format!("shapes[{i}].points[{k}]"),
                    format!(
                        "expected a point on the {w} × {h} image, found [{}, {}]{hint}",
                        p.x, p.y
                    ),
                ));
            }
        }
        if is_stroke {
            out.strokes.push(points);
        } else {
            out.masks.push(points);
        }
    }
    Ok(out)
}

#[derive(Serialize)]
struct WrittenShape<'a> {
    label: &'a str,
    points: Vec<[f64; 2]>,
    group_id: Option<u32>,
    description: &'a str,
    shape_type: &'a str,
    flags: serde_json::Map<String, serde_json::Value>,
    mask: Option<String>,
}

#[derive(Serialize)]
struct WrittenFile<'a> {
    version: &'a str,
    flags: serde_json::Map<String, serde_json::Value>,
    shapes: Vec<WrittenShape<'a>>,
    #[serde(rename = "imagePath")]
    image_path: &'a str,
    #[serde(rename = "imageData")]
    image_data: Option<String>,
    #[serde(rename = "imageHeight")]
    image_height: u32,
    #[serde(rename = "imageWidth")]
    image_width: u32,
}

/// labelme 5 JSON for strokes (`linestrip` shapes labelled `vein_label`) and mask polygons
/// on an image of `width × height` at `image_path` (relative to the JSON's folder).
pub fn to_json(
    image_path: &str,
    width: u32,
    height: u32,
    strokes: &[Vec<DVec2>],
    masks: &[Vec<DVec2>],
    vein_label: &str,
) -> String {
    let shape = |points: &Vec<DVec2>, label, shape_type| WrittenShape {
        label,
        points: points.iter().map(|p| p.to_array()).collect(),
        group_id: None,
        description: "",
        shape_type,
        flags: serde_json::Map::new(),
        mask: None,
    };
    let file = WrittenFile {
        version: WRITTEN_VERSION,
        flags: serde_json::Map::new(),
        shapes: strokes
            .iter()
            .map(|s| shape(s, vein_label, "linestrip"))
            .chain(masks.iter().map(|m| shape(m, MASK_LABEL, "polygon")))
            .collect(),
        image_path,
        image_data: None,
        image_height: height,
        image_width: width,
    };
    // Plain numbers and strings always serialise.
    serde_json::to_string_pretty(&file).unwrap_or_default() + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_files_read_back() {
        let strokes = vec![vec![
            DVec2::new(1.5, 2.0),
            DVec2::new(10.25, 20.0),
            DVec2::new(30.0, 5.0),
        ]];
        let masks = vec![vec![
            DVec2::ZERO,
            DVec2::new(64.0, 0.0),
            DVec2::new(64.0, 48.0),
        ]];
        let text = to_json("a.png", 64, 48, &strokes, &masks, "vein");
        let back = parse(&text, Path::new("a.json"), "vein").unwrap();
        assert_eq!(back.strokes, strokes);
        assert_eq!(back.masks, masks);
        assert_eq!(
            (back.width, back.height, back.image_path.as_deref()),
            (Some(64), Some(48), Some("a.png"))
        );
        // Another label sees no strokes.
        assert!(
            parse(&text, Path::new("a.json"), "crack")
                .unwrap()
                .strokes
                .is_empty()
        );
    }

    #[test]
    fn bad_files_name_the_shape_and_field() {
        let file = |shapes: &str| {
            format!(r#"{{"imageWidth": 100, "imageHeight": 50, "shapes": [{shapes}]}}"#)
        };
        let cases = [
            (
                file(r#"{"label": "vein", "points": [[1, 2]], "shape_type": "linestrip"}"#),
                "shapes[0].points: expected at least 2 points",
            ),
            (
                file(r#"{"label": "vein", "points": [[1, 2], [200, 3]], "shape_type": "line"}"#),
                "shapes[0].points[1]: expected a point on the 100 × 50 image",
            ),
            (
                file(r#"{"label": "vein", "points": [[1, 2], [2, 3]], "shape_type": "spline"}"#),
                "shapes[0].shape_type: expected a labelme shape type",
            ),
            (
                file(r#"{"label": "vein", "points": "none", "shape_type": "line"}"#),
                "shapes[0].points",
            ),
            (
                file(r#"{"label": 3, "points": [], "shape_type": "line"}"#),
                "shapes[0].label",
            ),
            (
                file(r#"{"label": "mask", "points": [[1, 2], [2, 3]]}"#),
                "expected at least 3 points for a polygon",
            ),
            ("[]".to_string(), "a.json: line 1"),
            (
                r#"{"imagePath": "a.png"}"#.to_string(),
                "missing field `shapes`",
            ),
        ];
        for (text, expected) in cases {
            let e = parse(&text, Path::new("a.json"), "vein")
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with("a.json: ") && e.contains(expected),
                "{expected}: {e}"
            );
        }
    }
}
