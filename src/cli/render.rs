//! `tcf render`: every camera of a scene folder to a PNG.

use std::path::{Path, PathBuf};

use clap::Args;
use image::{ImageEncoder, codecs::png::PngEncoder};
use indicatif::{ProgressBar, ProgressStyle};

use crate::colour::{Rgb, linear_to_srgb8};
use crate::error::{InputError, Result};
use crate::io::{create_dir, write_atomically};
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
}

/// The output path of an image: its name under `dir`, with the extension `.png`.
pub fn output_path(dir: &Path, image_name: &str) -> Result<PathBuf> {
    let relative = Path::new(image_name);
    if relative.is_absolute()
        || relative
            .components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Err(InputError::new(
            "images.txt",
            format!("image {image_name:?}"),
            "expected a relative NAME inside the dataset",
        )
        .into());
    }
    Ok(dir.join(relative).with_extension("png"))
}

/// Writes linear colours as an 8-bit sRGB PNG, whole or not at all.
pub fn write_png(path: &Path, width: u32, height: u32, linear: &[Rgb]) -> Result<()> {
    if let Some(parent) = path.parent() {
        create_dir(parent)?;
    }
    let pixels: Vec<u8> = linear.iter().flat_map(|c| c.map(linear_to_srgb8)).collect();
    write_atomically(path, |w| {
        PngEncoder::new(w)
            .write_image(&pixels, width, height, image::ExtendedColorType::Rgb8)
            .map_err(std::io::Error::other)
    })
}

/// Runs `tcf render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    let scene = Scene::load(&args.scene, args.controls.as_deref())?;
    let outputs: Vec<PathBuf> = scene
        .model
        .images
        .iter()
        .map(|i| output_path(&args.output, &i.name))
        .collect::<Result<_>>()?;
    create_dir(&args.output)?;
    let rows: u64 = scene
        .model
        .images
        .iter()
        .filter_map(|i| scene.model.cameras.get(&i.camera_id))
        .map(|c| u64::from(c.height))
        .sum();
    let bar = ProgressBar::new(rows).with_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} rows, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let renderer = scene.renderer();
    for (image, path) in scene.model.images.iter().zip(&outputs) {
        let Some(camera) = scene.model.posed_camera(image) else {
            continue;
        };
        bar.set_message(image.name.clone());
        let pixels = renderer.render(&camera, || bar.inc(1));
        write_png(
            path,
            camera.intrinsics.width,
            camera.intrinsics.height,
            &pixels,
        )?;
    }
    bar.finish_and_clear();
    Ok(())
}
