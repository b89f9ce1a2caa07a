//! `tcf bench-fit` (hidden): one fixed least-squares problem solved by tcf's solver, timed,
//! and written out so another solver can take on the very same residuals
//! (`scripts/bench-fit-scipy.sh` gives it to scipy.optimize.least_squares).
//!
//! The problem: the rotations of every control point of the dataset's `controls.json`
//! (the start) fitted to its strokes' direction samples alone, plain least squares. The
//! file holds, per sample, the surface point, `a_x = ∂x/∂P × n` and `a_y = ∂y/∂P × n` (the
//! model's image direction is `(a_x·∇φ, a_y·∇φ)`), the stroke's unit image tangent and the
//! weights of every control point with their gradients; per control point its attributes.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde_json::json;

use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::fit::lm::{LevenbergMarquardt, minimise};
use crate::fit::observations::{Observations, SamplingSettings};
use crate::fit::problem::{GeometricProblem, Layout, ResidualSettings};
use crate::fit::weights::Weighting;
use crate::io::write_text;
use crate::project::{FitField, Loss};

/// Arguments of `tcf bench-fit`.
#[derive(Debug, Args)]
pub struct BenchFitArgs {
    /// The dataset folder, with controls.json as the start.
    #[arg(value_name = "DATASET")]
    pub dataset: PathBuf,
    /// Where to write the problem (JSON).
    #[arg(long, value_name = "FILE")]
    pub export: PathBuf,
    /// Repetitions of tcf's solve (the fastest is reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
}

/// Runs `tcf bench-fit`: prints one JSON line with tcf's time, iterations and costs.
pub fn run(args: &BenchFitArgs) -> Result<()> {
    let dataset = Dataset::load(&args.dataset)?;
    let start = dataset
        .start
        .clone()
        .ok_or_else(|| Error::Failed("bench-fit needs a controls.json start".into()))?;
    let positions: Vec<glam::DVec3> = start
        .control_points
        .iter()
        .map(|p| glam::DVec3::from_array(p.position))
        .collect();
    let weighting = Weighting::new(&positions, start.order, start.radius, 0);
    let observations = Observations::new(
        &dataset,
        &weighting,
        &SamplingSettings::of_dataset(&dataset),
    );
    let layout = Layout::new(&[FitField::Rotation], start.control_points.len());
    let x0 = layout.pack(&start);
    let problem = GeometricProblem {
        observations: &observations,
        layout,
        base: start.clone(),
        textures: crate::fit::problem::Textures::of_set(&start),
        params: dataset.project.pattern,
        turbulence_on: false,
        settings: ResidualSettings {
            directions: true,
            levels: None,
            crest: 0.25,
            loss: Loss::Linear,
            direction_scale: 1.0,
            level_scale_px: 1.0,
            prior_weight: 0.0,
            smoothness_weight: 0.0,
            exact_phase_gradient: true,
        },
        start: x0.clone(),
        rotation_prior: Vec::new(),
        neighbours: Vec::new(),
        photometric: None,
        nearest: 0,
        ties: Vec::new(),
        far_field: None,
        normal_plan: Default::default(),
        block_pool: Default::default(),
    };
    let start_cost = crate::fit::lm::NormalEquations::cost(&problem, &x0)
        .map_err(|e| Error::Failed(e.to_string()))?;
    let mut best: Option<(f64, crate::fit::lm::Minimum)> = None;
    for _ in 0..args.repeat.max(1) {
        let clock = Instant::now();
        let m = minimise(&problem, x0.clone(), LevenbergMarquardt::default(), 200)
            .map_err(|e| Error::Failed(e.to_string()))?;
        let seconds = clock.elapsed().as_secs_f64();
        if best.as_ref().is_none_or(|(t, _)| seconds < *t) {
            best = Some((seconds, m));
        }
    }
    let (seconds, m) = best.ok_or_else(|| Error::Failed("no solve".into()))?;
    let n = observations.control_points;
    let samples: Vec<serde_json::Value> = observations
        .directions
        .iter()
        .enumerate()
        .map(|(i, d)| {
            // Dense rows: every point's weight (all are kept).
            let (points, w, gw) = observations.direction_weights.row(i);
            let (mut weights, mut gradients) = (vec![0.0; n], vec![[0.0; 3]; n]);
            for ((&j, w), g) in points.iter().zip(w).zip(gw) {
                weights[j as usize] = *w;
                gradients[j as usize] = g.to_array();
            }
            json!({
                "p": d.position.to_array(),
                "ax": d.pixel_rows[0].cross(d.normal).to_array(),
                "ay": d.pixel_rows[1].cross(d.normal).to_array(),
                "t": d.tangent.to_array(),
                "w": weights,
                "gw": gradients,
            })
        })
        .collect();
    let points: Vec<serde_json::Value> = start
        .control_points
        .iter()
        .map(|p| {
            json!({
                "offset": p.offset,
                "rotation_rad": p.rotation.map(f64::to_radians),
                "scale": p.scale,
            })
        })
        .collect();
    let problem_json = json!({
        "samples": samples,
        "points": points,
        "x0": x0.as_slice(),
        "start_cost": start_cost,
    });
    let text = serde_json::to_string(&problem_json).unwrap_or_default();
    write_text(&args.export, &text)?;
    println!(
        "{}",
        json!({
            "solver": "tcf",
            "parameters": x0.len(),
            "residuals": 2 * observations.directions.len(),
            "seconds": seconds,
            "iterations": m.iterations,
            "start_cost": start_cost,
            "final_cost": m.cost,
            "termination": m.termination,
        })
    );
    Ok(())
}
