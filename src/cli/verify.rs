//! `tcf verify`: a control set rendered from every camera of a dataset and compared with
//! the photographs and strokes.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::dataset::Dataset;
use crate::error::Result;
use crate::io::{create_dir, parse_json, read_text, write_json, write_text};
use crate::tcf::ControlSet;
use crate::verify::{FitRecord, Verification, report, verify};

/// Arguments of `tcf verify`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The dataset folder (SPEC §5).
    #[arg(value_name = "DATASET")]
    pub dataset: PathBuf,
    /// The control set to verify (a fitted controls.json, or any control set).
    #[arg(long, value_name = "C.json")]
    pub controls: PathBuf,
    /// Output folder: DIR/report.html, DIR/metrics.json and DIR/renders/.
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// The summary.json of the fit that made the set, for the report's cost plot and
    /// stage table [default: summary.json beside C.json, if there is one].
    #[arg(long, value_name = "S.json")]
    pub summary: Option<PathBuf>,
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
}

/// Verifies `set` on `dataset` and writes the report, the metrics and the renders to
/// `output`, each file whole or not at all.
pub fn verify_and_write(
    dataset: &Dataset,
    set: &ControlSet,
    controls: &Path,
    fit: Option<FitRecord>,
    output: &Path,
    quiet: bool,
) -> Result<Verification> {
    if !quiet {
        for line in dataset.left_out.lines() {
            eprintln!("{line}");
        }
    }
    create_dir(output)?;
    let rows: u64 = dataset
        .photos
        .iter()
        .map(|p| u64::from(p.camera.intrinsics.height))
        .sum();
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        super::rows_bar(rows)
    };
    bar.set_message("verifying");
    let verification = verify(
        dataset,
        set,
        controls,
        fit,
        Some(&output.join("renders")),
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    write_json(&output.join("metrics.json"), &verification.metrics)?;
    write_text(&output.join("report.html"), &report::html(&verification))?;
    if !quiet {
        let o = &verification.metrics.overall;
        let show = |v: Option<f64>, digits: usize| {
            v.map_or_else(|| "—".to_string(), |v| format!("{v:.digits$}"))
        };
        eprintln!(
            "colour on the object: ΔE mean {} (95th percentile {}), PSNR {} dB, SSIM {}",
            show(o.colour.delta_e_mean, 2),
            show(o.colour.delta_e_p95, 2),
            show(o.colour.psnr_db, 2),
            show(o.colour.ssim, 4)
        );
        eprintln!(
            "strokes: {} direction samples, median residual {}° (95th percentile {}°); {} of {} strokes unexplained",
            o.directions.samples,
            show(o.directions.median_deg, 2),
            show(o.directions.p95_deg, 2),
            o.unexplained_strokes,
            o.strokes
        );
        if let Some(line) = verification.metrics.left_out.stroke_line() {
            eprintln!("{line}");
        }
        if let Some(a) = &o.alignment {
            eprintln!(
                "alignment with the masks of {} photographs: IoU median {} (smallest {}), \
                 outlines {} px apart (median)",
                a.photographs,
                show(a.median_iou, 3),
                show(a.min_iou, 3),
                show(a.median_boundary_offset_px, 1)
            );
            for p in &verification.metrics.photos {
                if let Some(x) = p.alignment.as_ref().filter(|x| x.disagrees) {
                    eprintln!(
                        "  {}: IoU {}, outlines {} px apart: pose, mesh or mask disagree \
                         (IoU below {})",
                        p.name,
                        show(x.iou, 3),
                        show(x.boundary_offset_px, 1),
                        a.min_iou_expected
                    );
                }
            }
        }
        if let Some(t) = &verification.metrics.against_truth {
            eprintln!(
                "against the truth: median vein-axis error {}°, median scale error {} %",
                show(t.median_axis_deg, 2),
                show(t.median_abs_scale_error.map(|e| e * 100.0), 2)
            );
        }
        eprintln!("wrote {}", output.join("report.html").display());
    }
    Ok(verification)
}

/// Runs `tcf verify`.
pub fn run(args: &VerifyArgs) -> Result<()> {
    crate::io::check_output(&args.dataset, &args.output)?;
    let dataset = Dataset::load(&args.dataset)?;
    let set = ControlSet::read(&args.controls)?;
    let summary = args.summary.clone().or_else(|| {
        let beside = args.controls.with_file_name("summary.json");
        beside.is_file().then_some(beside)
    });
    let fit = summary
        .map(|path| -> Result<FitRecord> { Ok(parse_json(&read_text(&path)?, &path)?) })
        .transpose()?;
    verify_and_write(
        &dataset,
        &set,
        &args.controls,
        fit,
        &args.output,
        args.quiet,
    )?;
    Ok(())
}
