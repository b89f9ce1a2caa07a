//! `tcf simulate`: a synthetic dataset folder from a scene.

use std::path::PathBuf;

use clap::Args;

use crate::error::Result;
use crate::render::Scene;
use crate::simulate::simulate;

/// Arguments of `tcf simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scene folder: mesh.obj or mesh.ply, cameras.txt + images.txt (also under
    /// sparse/ or sparse/0/), controls.json (the truth), and optionally project.json and
    /// start.json (the starting set written as the dataset's controls.json).
    #[arg(value_name = "SCENE")]
    pub scene: PathBuf,
    /// Output folder for the dataset (created; files already there are replaced).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Seed of every random choice (noise, strokes, human error): the same seed gives
    /// the same bytes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs `tcf simulate`.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let scene = Scene::load(&args.scene, None)?;
    let bar = super::rows_bar(super::scene_rows(&scene));
    bar.set_message("simulating");
    let record = simulate(&scene, &args.output, args.seed, || bar.inc(1))?;
    bar.finish_and_clear();
    let strokes: usize = record.photos.iter().map(|p| p.strokes.len()).sum();
    eprintln!(
        "wrote {} photographs with {strokes} strokes to {}",
        record.photos.len(),
        args.output.display()
    );
    Ok(())
}
