//! One pixel-stage iteration's parts, on a dataset's pixels and strokes as
//! `fit::stages::pixels` builds its problem (every pixel of the fit's colour budget, the
//! palette held at its closed form, the geometric fields free), at the dataset's start:
//!
//! * `pixels/cost`: the residuals alone, as every step tried costs them;
//! * `pixels/linearise`: the residuals with their Jacobian rows, `Jᵀr` and the
//!   block-sparse `JᵀJ`;
//! * `pixels/factor`: one damped step, `(JᵀJ + λ diag JᵀJ) δ = −Jᵀr` by sparse Cholesky.
//!
//! The dataset is `TCF_BENCH_DATASET` (default: the bundled drum). The 1 000-point case of
//! `scripts/many_points.py --points 1000`, started from its own fitted set (so that its
//! start is where the pixel rounds work): copy the dataset and put the fit's
//! `controls.json` in it. Run with `cargo bench --bench pixel_stage`.

use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use tcf::dataset::Dataset;
use tcf::fit::lm::{Curvature, NormalEquations};
use tcf::fit::stages::pixels::PixelSamples;
use tcf::fit::{FitContext, FitControl};

fn pixel_stage(c: &mut Criterion) {
    let dir = std::env::var_os("TCF_BENCH_DATASET").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/examples/drum-marble"),
        PathBuf::from,
    );
    let dataset = Dataset::load(&dir).expect("the benchmark's dataset");
    let control = FitControl::default();
    let (fit, set) = FitContext::prepare(&dataset, &control).expect("a fit's context");
    let solver = fit.solver();
    let data = PixelSamples::gather(&fit, &set).expect("the pixels");
    let free = fit.geometric_fields();
    let problem = data.attach(
        fit.problem(&free, &set, Some(solver.levels), fit.full_octaves()),
        data.palette.clone(),
        solver.photometric_weight,
    );
    let x = problem.layout.pack(&set);
    let lin = problem.linearise(&x).expect("a linearisation");
    eprintln!(
        "{}: {} pixels, {} residuals, {} parameters",
        dir.display(),
        data.samples.len(),
        lin.residuals,
        x.len()
    );
    let mut group = c.benchmark_group("pixels");
    group.sample_size(20);
    group.bench_function("cost", |b| b.iter(|| problem.cost(&x).unwrap()));
    group.bench_function("linearise", |b| {
        b.iter(|| problem.linearise(&x).unwrap().cost)
    });
    if let Curvature::Sparse(matrix) = &lin.hessian {
        let shift: Vec<f64> = matrix.diagonal().iter().map(|d| 1e-3 * d).collect();
        let held = vec![false; x.len()];
        let rhs: Vec<f64> = lin.gradient.iter().map(|g| -g).collect();
        group.bench_function("factor", |b| {
            b.iter(|| matrix.solve_shifted(&shift, &held, &rhs).is_some())
        });
    }
    group.finish();
}

criterion_group!(benches, pixel_stage);
criterion_main!(benches);
