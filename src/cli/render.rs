//! `tcf render`: every camera of a scene folder to a PNG.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};

use crate::error::Result;
use crate::io::image::{write_grey_png, write_rgb8_png, write_srgb8};
use crate::io::{checked_relative, create_dir, write_json};
use crate::render::Scene;

/// Arguments of `tcf render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The scene folder: mesh.obj or mesh.ply, cameras.txt + images.txt (also under
    /// sparse/ or sparse/0/), controls.json, and optionally project.json.
    #[arg(value_name = "SCENE")]
    pub scene: PathBuf,
    /// Output folder; each camera's image is written as DIR/<image name> with a .png
    /// extension.
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Render this control set instead of the scene's controls.json.
    #[arg(long, value_name = "C.json")]
    pub controls: Option<PathBuf>,
    /// Also write auxiliary images beside each render, from one ray per pixel centre:
    /// `mask` (<stem>.mask.png, 255 on the object), `depth` (<stem>.depth.png, 16-bit:
    /// 0 where nothing is hit, else 1–65535 spanning the image's depth range, which
    /// <stem>.aux.json records), `normals` (<stem>.normals.png, world-frame shading
    /// normals as (n + 1)/2) and `phase` (<stem>.phase.png, 16-bit frac(φ)).
    #[arg(long, value_enum, value_delimiter = ',', value_name = "KIND,...")]
    pub aux: Vec<Aux>,
}

/// The auxiliary images `tcf render` can write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Aux {
    /// Object mask.
    Mask,
    /// Camera-frame depth.
    Depth,
    /// Shading normals.
    Normals,
    /// TCF phase.
    Phase,
}

/// The output path of an image: its name under `dir`, with the extension `.png`.
pub fn output_path(dir: &Path, image_name: &str) -> Result<PathBuf> {
    Ok(dir
        .join(checked_relative(image_name, "images.txt")?)
        .with_extension("png"))
}

/// `<path without extension>.<kind>.png`.
fn sibling(path: &Path, kind: &str) -> PathBuf {
    path.with_extension(format!("{kind}.png"))
}

/// Writes the auxiliary images asked for, beside the render at `path`.
fn write_auxiliary(path: &Path, b: &crate::render::AuxiliaryBuffers, kinds: &[Aux]) -> Result<()> {
    let (w, h) = (b.width, b.height);
    if kinds.contains(&Aux::Mask) {
        let mask: Vec<u16> = b
            .depth
            .iter()
            .map(|d| if d.is_some() { 255 } else { 0 })
            .collect();
        write_grey_png(&sibling(path, "mask"), w, h, &mask, false)?;
    }
    if kinds.contains(&Aux::Depth) {
        let (lo, hi) = b
            .depth
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                (lo.min(*d), hi.max(*d))
            });
        let span = if hi > lo { hi - lo } else { 1.0 };
        let depth: Vec<u16> = b
            .depth
            .iter()
            .map(|d| d.map_or(0, |d| 1 + ((d - lo) / span * 65534.0).round() as u16))
            .collect();
        write_grey_png(&sibling(path, "depth"), w, h, &depth, true)?;
        let range = if lo.is_finite() {
            serde_json::json!({"min": lo, "max": hi})
        } else {
            serde_json::Value::Null
        };
        let sidecar = serde_json::json!({
            "depth": {
                "range": range,
                "units": "mesh units, camera-frame z",
                "encoding": "16-bit: 0 = no hit; 1 + round((z - min) / (max - min) * 65534)"
            }
        });
        write_json(&path.with_extension("aux.json"), &sidecar)?;
    }
    if kinds.contains(&Aux::Normals) {
        let rgb: Vec<u8> = b
            .normal
            .iter()
            .flat_map(|n| {
                if *n == glam::DVec3::ZERO {
                    [0, 0, 0]
                } else {
                    n.to_array()
                        .map(|c| ((c + 1.0) * 0.5 * 255.0).round().clamp(0.0, 255.0) as u8)
                }
            })
            .collect();
        write_rgb8_png(&sibling(path, "normals"), w, h, &rgb)?;
    }
    if kinds.contains(&Aux::Phase) {
        let phase: Vec<u16> = b
            .phase
            .iter()
            .map(|p| {
                p.map_or(0, |p| {
                    ((p - p.floor()) * 65535.0).round().min(65535.0) as u16
                })
            })
            .collect();
        write_grey_png(&sibling(path, "phase"), w, h, &phase, true)?;
    }
    Ok(())
}

/// Runs `tcf render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    crate::io::check_output(&args.scene, &args.output)?;
    let scene = Scene::load(&args.scene, args.controls.as_deref())?;
    let outputs: Vec<PathBuf> = scene
        .model
        .images
        .iter()
        .map(|i| output_path(&args.output, &i.name))
        .collect::<Result<_>>()?;
    create_dir(&args.output)?;
    let bar = super::rows_bar(super::scene_rows(&scene));
    let renderer = scene.renderer();
    for (image, path) in scene.model.images.iter().zip(&outputs) {
        let Some(camera) = scene.model.posed_camera(image) else {
            continue;
        };
        bar.set_message(image.name.clone());
        let pixels = renderer.render(&camera, || bar.inc(1));
        write_srgb8(
            path,
            camera.intrinsics.width,
            camera.intrinsics.height,
            &pixels,
        )?;
        if !args.aux.is_empty() {
            let buffers = renderer.auxiliary(&camera, args.aux.contains(&Aux::Phase));
            write_auxiliary(path, &buffers, &args.aux)?;
        }
    }
    bar.finish_and_clear();
    Ok(())
}
