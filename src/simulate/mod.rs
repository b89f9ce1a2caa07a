//! Synthetic datasets (`tcf simulate`, SPEC §5–6): photographs and annotations made from a
//! known control set, written as the dataset folder a user would assemble from a real
//! object, so the same `fit` and `verify` run on both.
//!
//! A dataset made from scene `S` holds:
//! - `mesh.obj` or `mesh.ply`: the scene's mesh file, byte for byte;
//! - `cameras.txt`, `images.txt`: the scene's cameras (rewritten at the top level);
//! - `images/<NAME>`: one photograph per image of images.txt, rendered in linear light
//!   with the effects `project.json` → `photos` asks for ([`camera_effects`]), written
//!   8-bit sRGB as PNG or JPEG, as NAME's extension says;
//! - `annotations/<NAME stem>.json`: labelme 5 files of the vein strokes ([`mod@annotate`]);
//! - `truth.json`: the control set the photographs were made from;
//! - `controls.json`: the same points a user would start a fit from: every field listed
//!   in `project.json` → `fit` back at its SPEC default, every other field (the ones the
//!   user knows and the fit holds fixed) as in the truth. A scene may give the start
//!   itself as `start.json`, a control set with the same number of points;
//! - `project.json`: the scene's settings with every default written out;
//! - `simulation.json`: the seed and, per photograph, which strokes are veins, outliers
//!   or cut short, for tests and verification.
//!
//! Every value is a pure function of the scene and the seed, so a dataset is reproducible
//! to the byte whatever the thread count.

pub mod annotate;
pub mod crests;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::dataset::annotation_paths;
use crate::error::{InputError, Result};
use crate::io::image::write_srgb8;
use crate::io::{colmap, labelme, write_atomically, write_json, write_text};
use crate::project::{FitField, Project};
use crate::render::Scene;
use crate::render::scene::find_mesh;
use crate::tcf::{ControlPoint, ControlSet};
use crate::texture::TextureKind;

use crate::render::camera_effects::{self, CameraEffects};
use annotate::{StrokeKind, annotate};

/// The version of `simulation.json`.
pub const SIMULATION_RECORD_VERSION: u32 = 1;

/// The starting set a user would have: `truth` with the fields being fitted back at their
/// defaults, and no uncertainties or fit summary.
pub fn starting_set(truth: &ControlSet, fit: &[FitField]) -> ControlSet {
    let defaults = ControlPoint {
        position: [0.0; 3],
        texture: TextureKind::default(),
        colour1: [0.0; 3],
        colour2: [1.0; 3],
        turbulence: 0.0,
        scale: [1.0; 3],
        rotation: [0.0; 3],
        offset: [0.0; 3],
        uncertainty: None,
    };
    let control_points = truth
        .control_points
        .iter()
        .map(|p| {
            let mut start = ControlPoint {
                uncertainty: None,
                ..p.clone()
            };
            for field in fit {
                match field {
                    FitField::Rotation => start.rotation = defaults.rotation,
                    FitField::Scale => start.scale = defaults.scale,
                    FitField::Offset => start.offset = defaults.offset,
                    FitField::Colour1 => start.colour1 = defaults.colour1,
                    FitField::Colour2 => start.colour2 = defaults.colour2,
                    FitField::Turbulence => start.turbulence = defaults.turbulence,
                    // The user placed the points: positions start where they are.
                    FitField::Position => {}
                }
            }
            start
        })
        .collect();
    ControlSet {
        control_points,
        fit: None,
        ..truth.clone()
    }
}

/// One photograph's entry in `simulation.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhotoRecord {
    /// The image NAME.
    pub name: String,
    /// The labelme file, relative to the dataset.
    pub annotations: String,
    /// Vein pieces found before the choice.
    pub candidates: usize,
    /// Per stroke, in file order: `vein` or `outlier`.
    pub strokes: Vec<StrokeKind>,
    /// Indices of strokes cut short.
    pub cut: Vec<usize>,
}

/// `simulation.json`: how a dataset was made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulationRecord {
    /// Format version.
    pub version: u32,
    /// The tcf version that wrote it.
    pub tcf_version: &'static str,
    /// The seed.
    pub seed: u64,
    /// The crest level strokes follow, `φ ≡ level (mod 1)`; `null` without a vein texture.
    pub crest_level: Option<f64>,
    /// Per photograph, in images.txt order.
    pub photos: Vec<PhotoRecord>,
}
/// Writes the dataset of `scene` under `seed` into `out` (created if needed; must not be
/// the scene folder). `on_row` is called once per rendered row.
pub fn simulate(
    scene: &Scene,
    out: &Path,
    seed: u64,
    on_row: impl Fn() + Sync,
) -> Result<SimulationRecord> {
    crate::io::check_output(&scene.dir, out)?;
    let project: &Project = &scene.project;
    let start_path = scene.dir.join("start.json");
    let start = if start_path.is_file() {
        let start = ControlSet::read(&start_path)?;
        if start.control_points.len() != scene.controls.control_points.len() {
            return Err(InputError::new(
                &start_path,
                "control_points",
                format!(
                    "expected {} control points, as in controls.json, found {}",
                    scene.controls.control_points.len(),
                    start.control_points.len()
                ),
            )
            .into());
        }
        start
    } else {
        starting_set(&scene.controls, &project.fit)
    };
    let names: Vec<PathBuf> = scene
        .model
        .images
        .iter()
        .map(|i| crate::io::checked_relative(&i.name, "images.txt"))
        .collect::<Result<_>>()?;
    for name in &names {
        crate::io::image::Format::of(name)?;
    }
    crate::io::create_dir(out)?;
    let mesh_file = find_mesh(&scene.dir)?;
    let mesh_bytes = crate::io::read_bytes(&mesh_file)?;
    let mesh_name = mesh_file.file_name().unwrap_or_default();
    write_atomically(&out.join(mesh_name), |w| w.write_all(&mesh_bytes))?;
    colmap::write(&scene.model, out)?;
    write_text(&out.join("truth.json"), &scene.controls.to_json())?;
    write_text(&out.join("controls.json"), &start.to_json())?;
    write_json(&out.join("project.json"), project)?;

    let renderer = scene.renderer();
    let effects = CameraEffects::from_photos(&project.photos);
    let crest = scene.controls.crest_level(&project.pattern);
    let mut photos = Vec::new();
    for (index, (image, name)) in scene.model.images.iter().zip(&names).enumerate() {
        let Some(camera) = scene.model.posed_camera(image) else {
            continue;
        };
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let mut pixels = renderer.render(&camera, &on_row);
        camera_effects::apply(
            &mut pixels,
            w as usize,
            h as usize,
            (camera.intrinsics.cx, camera.intrinsics.cy),
            &effects,
            seed,
            index as u64,
        );
        write_srgb8(&out.join("images").join(name), w, h, &pixels)?;
        let drawn = match crest {
            Some(level) => annotate(
                &renderer,
                &camera,
                &project.annotations,
                level,
                seed,
                index as u64,
            ),
            None => annotate::PhotoAnnotations::empty(w as usize, h as usize),
        };
        let (json_path, image_path) = annotation_paths(&image.name);
        let strokes: Vec<_> = drawn.strokes.iter().map(|s| s.points.clone()).collect();
        let text = labelme::to_json(&image_path, w, h, &strokes, &[], &project.vein_label);
        let json_file = out.join(&json_path);
        if let Some(parent) = json_file.parent() {
            crate::io::create_dir(parent)?;
        }
        write_text(&json_file, &text)?;
        photos.push(PhotoRecord {
            name: image.name.clone(),
            annotations: json_path.to_string_lossy().replace('\\', "/"),
            candidates: drawn.candidates,
            strokes: drawn.strokes.iter().map(|s| s.kind).collect(),
            cut: (0..drawn.strokes.len())
                .filter(|&k| drawn.strokes[k].cut)
                .collect(),
        });
    }
    let record = SimulationRecord {
        version: SIMULATION_RECORD_VERSION,
        tcf_version: env!("CARGO_PKG_VERSION"),
        seed,
        crest_level: crest,
        photos,
    };
    write_json(&out.join("simulation.json"), &record)?;
    Ok(record)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_start_resets_only_fitted_fields() {
        let truth = ControlSet::from_json(
            r#"{"version": 1, "order": 3, "control_points": [{"position": [1, 2, 3],
                "texture": "wood", "turbulence": 0.4, "rotation": [10, 20, 30],
                "scale": [2, 2, 2], "colour1": [0.5, 0.4, 0.3]}]}"#,
            Path::new("c.json"),
        )
        .unwrap();
        let start = starting_set(&truth, &[FitField::Rotation, FitField::Colour1]);
        let p = &start.control_points[0];
        assert_eq!(p.rotation, [0.0; 3]);
        assert_eq!(p.colour1, [0.0; 3]);
        assert_eq!(p.scale, [2.0; 3]);
        assert_eq!(p.turbulence, 0.4);
        assert_eq!(p.texture, TextureKind::Wood);
        assert_eq!((start.order, p.position), (3.0, [1.0, 2.0, 3.0]));
    }
}
