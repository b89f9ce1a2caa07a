//! `tcf fit`: a control set fitted to a dataset folder.

use std::path::{Path, PathBuf};

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::fit::lm::Termination;
use crate::fit::verdict::Verdict;
use crate::fit::{FitControl, FitOutcome, FitSummary, StageSummary, fit};
use crate::io::{create_dir, write_json, write_text};

/// Arguments of `tcf fit`.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// The dataset folder (SPEC §5): mesh, cameras.txt + images.txt, images/,
    /// annotations/, and optionally controls.json (the start) and project.json.
    #[arg(value_name = "DATASET")]
    pub dataset: PathBuf,
    /// Output folder: DIR/controls.json (the fitted set) and DIR/summary.json.
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Exit with status 1 when a stage stops without converging or the result does not
    /// explain its data (`summary.json` → `verdict`); the result is still written, marked
    /// so.
    #[arg(long)]
    pub strict: bool,
    /// Print nothing but errors.
    #[arg(long)]
    pub quiet: bool,
    /// After the fit, print where every stage's time went: the residuals, their Jacobian
    /// rows, forming and factoring the normal equations, and the rest (building the
    /// stage's problem), in seconds (also in summary.json → stages[].profile).
    #[arg(long)]
    pub profile: bool,
}

/// One stage as the terminal shows it: an iterative stage with its iterations, its cost
/// from start to end and why it stopped; a stage solved in closed form with what it
/// solved and the cost it left; a measurement or a search with what it worked on.
fn stage_line(stage: &StageSummary) -> String {
    let head = format!("{:<11} {:>4} parameters", stage.name, stage.parameters);
    let what = match stage.termination {
        Some(t) => format!(
            "{:>4} iterations  cost {:.4e} -> {:.4e}  ({t:?})",
            stage.iterations, stage.start_cost, stage.end_cost
        ),
        None if stage.parameters > 0 && stage.end_cost > 0.0 => format!(
            "solved in closed form over {} residuals, cost {:.4e}",
            stage.residuals, stage.end_cost
        ),
        None if stage.parameters > 0 => format!(
            "found in {} steps over {} residuals",
            stage.iterations, stage.residuals
        ),
        None => format!("measured over {} samples", stage.residuals),
    };
    format!("{head}  {what}  {:.2} s", stage.seconds)
}

/// Writes the fitted set and the summary, each whole or not at all.
pub fn write_outcome(outcome: &FitOutcome, dir: &Path) -> Result<()> {
    create_dir(dir)?;
    write_text(&dir.join("controls.json"), &outcome.controls.to_json())?;
    write_json(&dir.join("summary.json"), &outcome.summary)
}

/// Fits `dataset` (read from `path`) with a spinner and Ctrl-C handling, writes the result
/// to `output` and reports it on the terminal unless `quiet`.
pub fn fit_and_write(
    dataset: &Dataset,
    path: &Path,
    output: &Path,
    quiet: bool,
) -> Result<FitOutcome> {
    if !quiet {
        eprintln!(
            "fitting {} photographs of {}",
            dataset.photos.len(),
            path.display()
        );
        for line in dataset.left_out.lines() {
            eprintln!("  {line}");
        }
        if let Some(found) = dataset.no_strokes_found() {
            eprintln!("  {found}: the veins' geometry comes from the photographs' pixels alone");
        }
    }
    // Ctrl-C or a termination signal ends the current iteration and writes the best set
    // so far (a second one, if the handler cannot be installed, kills as usual).
    let interrupt = Arc::new(AtomicBool::new(false));
    let flag = interrupt.clone();
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner().with_style(
            ProgressStyle::with_template("{spinner} {msg} ({elapsed})")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        )
    };
    let spinner = bar.clone();
    let control = FitControl {
        interrupt: Some(interrupt),
        observer: Some(Arc::new(move |stage: &str, iteration: u64, cost: f64| {
            spinner.set_message(format!("{stage}: iteration {iteration}, cost {cost:.6e}"));
            spinner.tick();
        })),
    };
    let outcome = fit(dataset, &control)?;
    bar.finish_and_clear();
    write_outcome(&outcome, output)?;
    let s = &outcome.summary;
    if !quiet {
        for stage in &s.stages {
            eprintln!("  {}", stage_line(stage));
        }
        if let Some(line) = s.left_out.stroke_line() {
            eprintln!("  {line}");
        }
        let o = &s.observations;
        if o.merged_strokes > 0 {
            eprintln!(
                "  {} of the {} strokes trace the same vein as another stroke of their \
                 photograph: merged into it, each vein counted once (solver.same_vein_px)",
                o.merged_strokes, o.strokes
            );
        }
        eprintln!(
            "wrote {} ({} unobservable parameters, {})",
            output.join("controls.json").display(),
            s.unobservable.len(),
            if s.converged {
                "converged"
            } else {
                "NOT converged"
            }
        );
        print_verdict(&s.verdict);
    }
    if s.termination == Some(Termination::Interrupted) {
        return Err(Error::Failed(format!(
            "interrupted: wrote the best set so far to {}, marked so",
            output.join("controls.json").display()
        )));
    }
    Ok(outcome)
}

/// Where every stage's time went, as a table for the terminal.
pub fn profile_table(summary: &FitSummary) -> String {
    let mut out = format!(
        "taking the samples and their weights: {:.2} s\n{:<50} {:>8} {:>10} {:>10} {:>10} {:>10} {:>8}\n",
        summary.observations.seconds,
        "stage",
        "seconds",
        "residuals",
        "jacobian",
        "normal eq",
        "factoring",
        "other"
    );
    for stage in &summary.stages {
        let name: String = stage.name.chars().take(50).collect();
        match &stage.profile {
            Some(p) => {
                let other = stage.seconds
                    - p.residuals_seconds
                    - p.jacobian_seconds
                    - p.normal_equations_seconds
                    - p.factoring_seconds;
                out.push_str(&format!(
                    "{name:<50} {:>8.2} {:>10.2} {:>10.2} {:>10.2} {:>10.3} {:>8.2}\n",
                    stage.seconds,
                    p.residuals_seconds,
                    p.jacobian_seconds,
                    p.normal_equations_seconds,
                    p.factoring_seconds,
                    other.max(0.0)
                ));
            }
            None => out.push_str(&format!(
                "{name:<50} {:>8.2} {:>10} {:>10} {:>10} {:>10} {:>8.2}\n",
                stage.seconds, "", "", "", "", stage.seconds
            )),
        }
    }
    let staged: f64 = summary.stages.iter().map(|s| s.seconds).sum();
    out.push_str(&format!(
        "{:<50} {:>8.2}\n{:<50} {:>8.2}\n",
        "between the stages (residuals per photograph, verdict)",
        (summary.seconds - staged - summary.observations.seconds).max(0.0),
        "whole fit",
        summary.seconds
    ));
    out
}

/// Tells the terminal whether the fit explains its data, and if not, why and where.
fn print_verdict(verdict: &Verdict) {
    if verdict.explained {
        eprintln!(
            "the fit explains its data: {} of {} strokes unexplained{}",
            verdict.unexplained_strokes,
            verdict.strokes,
            verdict
                .vertex_distance_px
                .map(|d| format!(", vertices {d:.2} px from their veins (median)"))
                .unwrap_or_default()
        );
        return;
    }
    eprintln!("THE FIT DOES NOT EXPLAIN ITS DATA:");
    for reason in &verdict.reasons {
        eprintln!("  - {reason}");
    }
    if !verdict.photos.is_empty() {
        eprintln!("  photographs that disagree: {}", verdict.photos.join(", "));
    }
    if !verdict.control_points.is_empty() {
        let points: Vec<String> = verdict
            .control_points
            .iter()
            .map(|j| j.to_string())
            .collect();
        eprintln!("  control points that disagree: {}", points.join(", "));
    }
}

/// With `--strict`: the error for a fit that stopped without converging or does not
/// explain its data (its result is written all the same).
pub fn strict_failure(summary: &FitSummary) -> Option<Error> {
    let mut why = Vec::new();
    if !summary.converged {
        why.push("stopped without converging");
    }
    if !summary.verdict.explained {
        why.push("does not explain its data");
    }
    (!why.is_empty()).then(|| Error::Failed(format!("the fit {} (--strict)", why.join(" and "))))
}

/// Runs `tcf fit`.
pub fn run(args: &FitArgs) -> Result<()> {
    crate::io::check_output(&args.dataset, &args.output)?;
    let dataset = Dataset::load(&args.dataset)?;
    let outcome = fit_and_write(&dataset, &args.dataset, &args.output, args.quiet)?;
    if args.profile {
        eprint!("{}", profile_table(&outcome.summary));
    }
    match strict_failure(&outcome.summary) {
        Some(failure) if args.strict => Err(failure),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_stages_and_measurements_read_as_what_they_did() {
        let iterative = StageSummary {
            termination: Some(Termination::CostTolerance),
            iterations: 6,
            start_cost: 10.0,
            end_cost: 2.0,
            ..StageSummary::without_iterations("crests", 16, 900, 0.5)
        };
        let line = stage_line(&iterative);
        assert!(
            line.contains("6 iterations  cost 1.0000e1 -> 2.0000e0  (CostTolerance)"),
            "{line}"
        );
        let colours = StageSummary {
            end_cost: 4867.0,
            iterations: 4,
            ..StageSummary::without_iterations("colours", 24, 1200, 0.1)
        };
        let line = stage_line(&colours);
        assert!(
            line.contains("solved in closed form over 1200 residuals, cost 4.8670e3"),
            "{line}"
        );
        assert!(!line.contains("0.0000e0"), "{line}");
        let start = StageSummary::without_iterations("start", 0, 300, 0.4);
        let line = stage_line(&start);
        assert!(line.contains("measured over 300 samples"), "{line}");
        assert!(!line.contains("iterations"), "{line}");
        let search = StageSummary {
            iterations: 5,
            ..StageSummary::without_iterations("rolls", 4, 633, 0.2)
        };
        assert!(stage_line(&search).contains("found in 5 steps over 633 residuals"));
    }
}
