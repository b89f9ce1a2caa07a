//! `tcf run`: fit, then verify, the main job.

use std::path::PathBuf;

use clap::Args;

use crate::dataset::Dataset;
use crate::error::Result;
use crate::verify::FitRecord;

/// Arguments of `tcf run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The dataset folder (SPEC §5): mesh, cameras.txt + images.txt, images/,
    /// annotations/, and optionally controls.json (the start) and project.json.
    #[arg(value_name = "DATASET")]
    pub dataset: PathBuf,
    /// Output folder: controls.json, summary.json, report.html, metrics.json, renders/,
    /// textured.glb.
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Exit with status 1 when the fit stops without converging or does not explain its
    /// data (everything is still written and verified, marked so).
    #[arg(long)]
    pub strict: bool,
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `tcf run`.
pub fn run(args: &RunArgs) -> Result<()> {
    crate::io::check_output(&args.dataset, &args.output)?;
    let dataset = Dataset::load(&args.dataset)?;
    let outcome = super::fit::fit_and_write(&dataset, &args.dataset, &args.output, args.quiet)?;
    let s = &outcome.summary;
    let record = FitRecord {
        converged: s.converged,
        termination: s.termination,
        verdict: Some(s.verdict.clone()),
        stages: s.stages.clone(),
        seconds: s.seconds,
    };
    super::verify::verify_and_write(
        &dataset,
        &outcome.controls,
        &args.output.join("controls.json"),
        Some(record),
        &args.output,
        args.quiet,
    )?;
    let tcf = crate::tcf::Tcf::new(&outcome.controls, dataset.project.pattern);
    super::export::export_to(&dataset.mesh, &tcf, None, &args.output, false)?;
    if !args.quiet {
        eprintln!(
            "wrote {} (the fitted texture on the mesh, glTF)",
            args.output.join(super::export::GLB).display()
        );
    }
    match super::fit::strict_failure(s) {
        Some(failure) if args.strict => Err(failure),
        _ => Ok(()),
    }
}
