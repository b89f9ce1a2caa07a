//! The command line (SPEC §6): clap structs holding raw values, validated into the
//! library's types before any work starts. Nothing in the library imports this module.

mod bench_fit;
mod eval;
mod export;
mod fit;
mod render;
mod run;
mod simulate;
mod slice;
mod verify;

use std::path::Path;

use clap::{Args, Parser, Subcommand};

use crate::error::{InputError, Result};
use crate::tcf::{ControlSet, Tcf};
use crate::texture::PatternParams;

/// tcf: the texture control function of Papaioannou, Theoharis and Boehm (1998).
///
/// Control points placed on an object say how a procedural texture (sine, checker, marble,
/// wood, stripes) behaves there; tcf interpolates them everywhere else, renders the result
/// on meshes seen by calibrated (COLMAP) cameras, makes synthetic datasets from a known
/// truth, and fits control points to photographs with vein strokes drawn in labelme.
#[derive(Debug, Parser)]
#[command(name = "tcf", version, about, long_about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Evaluate a control set at points read as CSV rows x,y,z; print x,y,z,v,r,g,b.
    ///
    /// v is the texture value in [0, 1] and r,g,b the sRGB-encoded colour in [0, 1], all
    /// at full precision (shortest round-trip decimal). Any number of rows is streamed in
    /// bounded memory. A bad row stops the run with exit status 2 and its line number;
    /// rows before it have already been printed.
    Eval(eval::EvalArgs),
    /// Write a PNG of the TCF colour on a planar section x, y or z = constant.
    ///
    /// The quickest preview of a control set. The image's horizontal axis is the first
    /// remaining world axis (increasing to the right), its vertical axis the second
    /// (increasing upwards): for z = c that is x to the right and y up.
    Slice(slice::SliceArgs),
    /// Render every camera of a scene folder to DIR/<image name>.png (8-bit sRGB).
    ///
    /// One ray per pixel through the camera model (lens distortion included), the TCF
    /// colour at the first hit, and only the effects project.json asks for under
    /// `photos`: shading, shadows, bump, antialiasing, background.
    Render(render::RenderArgs),
    /// Make a synthetic dataset from a scene: photographs, labelme strokes, the truth.
    ///
    /// Writes DIR/ in the dataset layout (SPEC §5): the mesh, cameras.txt and images.txt,
    /// images/ (rendered with the effects project.json asks for under `photos`: shading,
    /// shadows, bump, antialiasing, blur, vignetting, exposure, shot and read noise),
    /// annotations/ (vein strokes as labelme linestrips, drawn with the errors asked for
    /// under `annotations`), truth.json (the scene's controls.json), controls.json (the
    /// same points with the fitted fields at their defaults), project.json and
    /// simulation.json (the seed and which strokes are outliers).
    Simulate(simulate::SimulateArgs),
    /// Fit a control set to a dataset's annotated photographs; write DIR/controls.json
    /// and DIR/summary.json.
    ///
    /// Starts from the dataset's controls.json (or places `solver.control_points` points
    /// over the annotated surface), finds a global start from the strokes, then fits the
    /// fields project.json lists under `fit` by Levenberg–Marquardt on the stroke
    /// directions and vein levels, and the colours in closed form from the photographs.
    /// A fit that stops without converging is written all the same, marked so in its
    /// summary; Ctrl-C ends the current iteration and writes the best set so far.
    Fit(fit::FitArgs),
    /// Render a control set from every camera of a dataset and compare it with the
    /// photographs and strokes; write DIR/report.html and DIR/metrics.json.
    ///
    /// Each camera renders the set with the effects project.json lists under `photos`
    /// (sensor noise left out) to DIR/renders/<image stem>.png; the render is compared
    /// with the photograph on the object (CIE76 ΔE mean and 95th percentile, PSNR, SSIM),
    /// every stroke sample with the set's vein direction, and, where the dataset has a
    /// truth.json, every control point with the truth. report.html is one file with
    /// everything embedded; metrics.json holds every figure it shows.
    Verify(verify::VerifyArgs),
    /// Fit, then verify: the main job. Writes DIR/controls.json, DIR/summary.json,
    /// DIR/report.html, DIR/metrics.json and DIR/renders/.
    ///
    /// The same as `tcf fit DATASET -o DIR` followed by
    /// `tcf verify DATASET --controls DIR/controls.json -o DIR`. Open DIR/report.html in
    /// a browser to see the result.
    Run(run::RunArgs),
    /// Write the mesh with a control set's texture for other tools: DIR/textured.glb
    /// (glTF 2.0 binary) and DIR/textured.ply.
    ///
    /// The colour of the TCF at every vertex of the mesh as given, in the mesh's own frame
    /// and units: glTF's COLOR_0 (linear RGB) for Blender, three.js or any browser viewer,
    /// and a binary PLY with 8-bit sRGB vertex colours for MeshLab. The colour's detail is
    /// the mesh's vertex spacing.
    Export(export::ExportArgs),
    /// Time tcf's solver on a fixed problem and export it for another solver (benchmark).
    #[command(hide = true)]
    BenchFit(bench_fit::BenchFitArgs),
}

/// The pattern settings a scene may change, as flags.
#[derive(Debug, Clone, Args)]
pub struct PatternArgs {
    /// Octaves of turbulence (SPEC §4 uses 6).
    #[arg(long, default_value_t = PatternParams::default().octaves)]
    pub octaves: u32,
    /// Share of each stripes period covered by the band, in (0, 1).
    #[arg(long, default_value_t = PatternParams::default().stripe_duty)]
    pub stripe_duty: f64,
    /// Width of a stripes edge as a share of the period, in [0, 1).
    #[arg(long, default_value_t = PatternParams::default().stripe_softness)]
    pub stripe_softness: f64,
}

impl PatternArgs {
    fn validate(&self) -> Result<PatternParams> {
        let bad = |flag: &str, expected: &str, found: f64| {
            InputError::new(
                "command line",
                flag,
                format!("expected {expected}, found {found}"),
            )
        };
        if self.octaves > 32 {
            return Err(bad("--octaves", "at most 32", f64::from(self.octaves)).into());
        }
        if !(self.stripe_duty > 0.0 && self.stripe_duty < 1.0) {
            return Err(bad("--stripe-duty", "a number in (0, 1)", self.stripe_duty).into());
        }
        if !(0.0..1.0).contains(&self.stripe_softness) {
            return Err(bad(
                "--stripe-softness",
                "a number in [0, 1)",
                self.stripe_softness,
            )
            .into());
        }
        Ok(PatternParams {
            octaves: self.octaves,
            stripe_duty: self.stripe_duty,
            stripe_softness: self.stripe_softness,
        })
    }
}

/// The image rows every camera of a scene renders.
fn scene_rows(scene: &crate::render::Scene) -> u64 {
    scene
        .model
        .images
        .iter()
        .filter_map(|i| scene.model.cameras.get(&i.camera_id))
        .map(|c| u64::from(c.height))
        .sum()
}

/// A progress bar over `rows` image rows; `{msg}` shows what is being rendered.
fn rows_bar(rows: u64) -> indicatif::ProgressBar {
    indicatif::ProgressBar::new(rows).with_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} rows, {eta} left")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    )
}

/// Reads a control set and compiles it.
fn load_tcf(path: &Path, pattern: &PatternArgs) -> Result<(ControlSet, Tcf)> {
    let params = pattern.validate()?;
    let set = ControlSet::read(path)?;
    let tcf = Tcf::new(&set, params);
    Ok((set, tcf))
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Eval(args) => eval::run(&args),
        Command::Slice(args) => slice::run(&args),
        Command::Render(args) => render::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Fit(args) => fit::run(&args),
        Command::Verify(args) => verify::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Export(args) => export::run(&args),
        Command::BenchFit(args) => bench_fit::run(&args),
    }
}
