//! **Observability**: which geometric parameters the observations determine, and their
//! standard deviations, from the normal equations of the problem that settles the
//! geometry (the strokes, and the pixels where the pixel stage ran) at the fitted set.
//!
//! Problems of at most [`EIGEN_PARAMETERS`] parameters: from the column-scaled `JᵀJ`,
//! eigenvalues below 1e-9 of the largest are the unseen directions, and a parameter mostly
//! in them (or in no residual) is unobservable; the covariance is `σ² (JᵀJ)⁺` on the seen
//! subspace. Larger ones: the diagonal of the inverse from the sparse factor. Unobservable
//! parameters stay at their start (the solver held them) and get `null` uncertainty. The
//! same analysis at the truth, where a dataset has one,
//! gives the Cramér–Rao bound the fit's errors are measured in ([`against_truth`]).
//!
//! It comes after every geometric stage, since it describes their end, and before the
//! colours, whose own uncertainties join it.

use nalgebra::{DMatrix, DVector};

use crate::error::Result;
use crate::project::FitField;
use crate::tcf::ControlSet;

use super::pixels::{Palette, PixelSamples};
use super::{FitState, Stage};
use crate::fit::colours::linear_palette;
use crate::fit::context::FitContext;
use crate::fit::lm::{Curvature, HOLD_BELOW, NormalEquations};
use crate::fit::problem::{self, GeometricProblem};
use crate::fit::sparse::BlockSparse;
use crate::fit::summary::{AgainstTruth, ParameterError, Spread, Unobservable};

/// Up to this many parameters the observability comes from the eigenvalues of the whole
/// `JᵀJ` (dense, or the block-sparse one made dense), which finds unseen combinations of
/// parameters as well as unseen parameters; above it, from the sparse factor's diagonal of
/// the inverse.
pub const EIGEN_PARAMETERS: usize = 1500;

/// Observability and uncertainty of the geometric parameters at the fitted set.
pub struct Observability;

impl Stage for Observability {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let palette = state
            .pixels
            .as_ref()
            .map(|d| d.palette.clone())
            .unwrap_or_default();
        let problem = settled_problem(fit, &state.free, state.pixels.as_ref(), &state.set, palette);
        let x = problem.start.clone();
        let (observable, deviation, method) = observability_at(&problem, &x);
        let uncertainty = &mut state.uncertainty;
        uncertainty.method = method;
        let layout = &problem.layout;
        for (jp, u) in uncertainty.per_point.iter_mut().enumerate() {
            let point = &state.set.control_points[jp];
            for field in &layout.fields {
                let count = if *field == FitField::Turbulence { 1 } else { 3 };
                let mut values = [None; 3];
                // Components the layout holds (the scales along the veins) stay `None`.
                let mut seen = [false; 3];
                for k in 0..layout.per_point() {
                    let (f, c) = problem::field_and_component(layout.local(k));
                    if f != *field {
                        continue;
                    }
                    let i = jp * layout.per_point() + k;
                    seen[c] = observable[i];
                    values[c] = deviation[i].map(|d| match field {
                        FitField::Rotation => d.to_degrees(),
                        FitField::Scale => d * point.scale[c],
                        _ => d,
                    });
                }
                for (c, _) in seen.iter().enumerate().take(count).filter(|(_, s)| !**s) {
                    uncertainty.unobservable.push(Unobservable {
                        control_point: jp,
                        field: *field,
                        component: c,
                    });
                }
                match field {
                    FitField::Rotation => u.rotation = Some(values),
                    FitField::Scale => u.scale = Some(values),
                    FitField::Offset => u.offset = Some(values),
                    FitField::Turbulence => u.turbulence = Some(values[0]),
                    FitField::Position => u.position = Some(values),
                    _ => {}
                }
            }
        }
        Ok(state)
    }
}

/// The problem that settles the geometry, at `base`: the fields `free` of the last
/// geometric stage at the finest level, from the strokes, and the pixels where the pixel stage
/// ran (with the palette `palette`, linear).
fn settled_problem<'a>(
    fit: &'a FitContext<'_>,
    free: &[FitField],
    pixels: Option<&'a PixelSamples>,
    base: &ControlSet,
    palette: Palette,
) -> GeometricProblem<'a> {
    let solver = fit.solver();
    let problem = fit.problem(free, base, Some(solver.levels), fit.full_octaves());
    match pixels {
        Some(data) => data.attach(problem, palette, solver.photometric_weight),
        None => problem,
    }
}

/// The fitted geometric parameters' errors against the dataset's truth, in units of their
/// Cramér–Rao bound there; `None` without a truth of as many points, or with no geometry
/// fitted.
pub fn against_truth(fit: &FitContext<'_>, state: &FitState) -> Option<AgainstTruth> {
    let truth = fit.dataset.truth.as_ref()?;
    if truth.control_points.len() != fit.points() || state.free.is_empty() {
        return None;
    }
    let problem = settled_problem(
        fit,
        &state.free,
        state.pixels.as_ref(),
        truth,
        (linear_palette(truth, 1), linear_palette(truth, 2)),
    );
    let x_true = problem.start.clone();
    let x_fit = problem.layout.pack(&state.set);
    let (observable, bound, _) = observability_at(&problem, &x_true);
    let layout = &problem.layout;
    let mut errors = Vec::new();
    for i in 0..layout.len() {
        let (Some(sigma), true) = (bound[i], observable[i]) else {
            continue;
        };
        if sigma.is_nan() || sigma <= 0.0 {
            continue;
        }
        let (jp, k) = (i / layout.per_point(), i % layout.per_point());
        let local = layout.local(k);
        let (field, component) = problem::field_and_component(local);
        let delta = x_fit[i] - x_true[i];
        let error = match field {
            FitField::Rotation => delta.to_degrees(),
            FitField::Scale => delta.exp() - 1.0,
            _ => delta,
        };
        errors.push(ParameterError {
            control_point: jp,
            field,
            component,
            error,
            z: delta / sigma,
        });
    }
    let z: Vec<f64> = errors.iter().map(|e| e.z).collect();
    let rms =
        (!z.is_empty()).then(|| (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt());
    let abs: Vec<f64> = z.iter().map(|v| v.abs()).collect();
    Some(AgainstTruth {
        parameters: errors.len(),
        rms_z: rms,
        median_abs_z: Spread::of(&abs).median,
        errors,
    })
}

/// Observability and standard deviations of the parameters at the end of a stage, from
/// the normal matrix `h = JᵀJ` of `m` residuals with cost `cost`: from the column-scaled
/// `JᵀJ`, eigenvalues below 1e-9 of the largest are the unseen
/// directions; a parameter mostly in them (or in no residual) is unobservable. The
/// covariance is `σ² (JᵀJ)⁺` on the seen subspace, σ² the residual variance.
fn observability(h: &DMatrix<f64>, m: usize, cost: f64) -> (Vec<bool>, Vec<Option<f64>>) {
    let p = h.ncols();
    let max_diagonal = (0..p).map(|i| h[(i, i)]).fold(0.0, f64::max);
    if p == 0 || max_diagonal <= 0.0 {
        return (vec![false; p], vec![None; p]);
    }
    let scale: Vec<f64> = (0..p)
        .map(|i| {
            let d = h[(i, i)];
            if d > 1e-14 * max_diagonal {
                1.0 / d.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let scaled = DMatrix::from_fn(p, p, |i, j| h[(i, j)] * scale[i] * scale[j]);
    let eigen = scaled.symmetric_eigen();
    let largest = eigen.eigenvalues.iter().copied().fold(0.0, f64::max);
    let seen: Vec<bool> = eigen
        .eigenvalues
        .iter()
        .map(|&l| l > 1e-9 * largest)
        .collect();
    let rank = seen.iter().filter(|s| **s).count();
    let sigma2 = 2.0 * cost / (m as f64 - rank as f64).max(1.0);
    let mut observable = vec![true; p];
    let mut deviation = vec![None; p];
    for i in 0..p {
        if scale[i] == 0.0 {
            observable[i] = false;
            continue;
        }
        let unseen: f64 = (0..p)
            .filter(|&k| !seen[k])
            .map(|k| eigen.eigenvectors[(i, k)].powi(2))
            .sum();
        if unseen > 0.5 {
            observable[i] = false;
            continue;
        }
        let variance: f64 = (0..p)
            .filter(|&k| seen[k])
            .map(|k| eigen.eigenvectors[(i, k)].powi(2) / eigen.eigenvalues[k])
            .sum::<f64>()
            * scale[i]
            * scale[i]
            * sigma2;
        deviation[i] = Some(variance.max(0.0).sqrt());
    }
    (observable, deviation)
}

/// Variance inflation `(JᵀJ)_ii (JᵀJ)⁻¹_ii` above which a parameter lies in a direction the
/// observations do not see (the sparse counterpart of the dense test's eigenvalues below
/// 1e-9 of the largest): a roll held only by the smoothness prior to its neighbours', say.
const UNSEEN_INFLATION: f64 = 1e9;

/// The covariance is taken of `JᵀJ + SINGULAR_SHIFT · diag(JᵀJ)`: a shift far below any
/// parameter's own information, which makes a singular matrix regular (its unseen
/// directions then inflate their variances by about 1/SINGULAR_SHIFT ≫
/// [`UNSEEN_INFLATION`]) and leaves the rest as it was.
const SINGULAR_SHIFT: f64 = 1e-13;

/// For problems whose normal matrix is block-sparse: a parameter is unobservable when its
/// diagonal of `JᵀJ` is below [`HOLD_BELOW`] of the largest, and the covariance of the
/// rest is `σ² (JᵀJ)⁻¹` on them, its diagonal from the sparse factor (`"covariance"`); a
/// parameter whose variance that inflates past [`UNSEEN_INFLATION`] is unobservable too.
/// Should the factorisation fail even with [`SINGULAR_SHIFT`], the standard deviation is
/// `σ / √(JᵀJ)_ii`, which ignores correlations and so understates them (`"diagonal"`).
fn sparse_observability(
    h: &BlockSparse,
    m: usize,
    cost: f64,
) -> (Vec<bool>, Vec<Option<f64>>, &'static str) {
    let p = h.len();
    let diagonal = h.diagonal();
    let largest = diagonal.iter().copied().fold(0.0, f64::max);
    let sigma2 = 2.0 * cost / (m as f64 - p as f64).max(1.0);
    let mut observable: Vec<bool> = diagonal.iter().map(|&d| d > HOLD_BELOW * largest).collect();
    let held: Vec<bool> = observable.iter().map(|o| !o).collect();
    let shift: Vec<f64> = diagonal.iter().map(|d| SINGULAR_SHIFT * d).collect();
    let (variances, method) = match h.inverse_diagonal(&shift, &held) {
        Some(inverse) => {
            for (i, o) in observable.iter_mut().enumerate() {
                *o = *o && inverse[i] * diagonal[i] <= UNSEEN_INFLATION;
            }
            (inverse, "covariance")
        }
        None => (diagonal.iter().map(|d| 1.0 / d).collect(), "diagonal"),
    };
    let deviation = (0..p)
        .map(|i| observable[i].then(|| (sigma2 * variances[i]).sqrt()))
        .collect();
    (observable, deviation, method)
}

/// [`observability`] of a problem at `x`, from its normal equations there, and how the
/// uncertainties were found (`"covariance"` or `"diagonal"`, see [`sparse_observability`]).
fn observability_at(
    problem: &GeometricProblem,
    x: &DVector<f64>,
) -> (Vec<bool>, Vec<Option<f64>>, &'static str) {
    let Ok(lin) = NormalEquations::linearise(problem, x) else {
        return (vec![false; x.len()], vec![None; x.len()], "covariance");
    };
    let made_dense;
    let h = match &lin.hessian {
        Curvature::Dense(h) => h,
        Curvature::Sparse(h) if h.len() <= EIGEN_PARAMETERS => {
            made_dense = h.to_dense();
            &made_dense
        }
        Curvature::Sparse(h) => return sparse_observability(h, lin.residuals, lin.cost),
    };
    let (observable, deviation) = observability(h, lin.residuals, lin.cost);
    (observable, deviation, "covariance")
}
