//! The palette colours from the photographs, in closed form.
//!
//! The photographed linear colour of a surface point is
//! `f · ((1 − v) Σ_i w_i c1_i + v Σ_i w_i c2_i)`, with f the shading the project says the
//! photographs have (1 without shading; Lambert with the shading normal, and shadows when
//! asked) and v the texture value: linear in every control point's colours once the
//! geometry is fixed. So the colours are a linear least-squares problem, one per channel
//! sharing one matrix, solved by Cholesky after the geometric stages, with iteratively
//! reweighted Huber weights (scale 3 × the median absolute residual) so highlights and
//! shadows the model lacks do not pull them.
//!
//! Pixels are sampled every `colour_stride_px` on the object, away from silhouettes (the
//! four neighbours one pixel off must see the object too), inside the mask, and not
//! clipped (no channel at 0 or 255).

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use crate::colour::{linear_to_srgb, rgb_srgb_to_linear};
use crate::dataset::Dataset;
use crate::error::Result;
use crate::observe::back_project;
use crate::render::{Effects, light_factor, shadow_offset};
use crate::tcf::{ControlSet, Scratch, Tcf};

use super::weights::Weighting;

/// Share of the largest support (Σ of a colour's design entries) below which a colour is
/// taken as unseen.
const UNSEEN_SUPPORT: f64 = 1e-6;

/// One pixel on the object.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourSample {
    /// Photograph index.
    pub photo: usize,
    /// The pixel.
    pub pixel: DVec2,
    /// Surface point.
    pub position: DVec3,
    /// Shading factor f.
    pub shading: f64,
    /// Observed linear colour.
    pub observed: [f64; 3],
}

/// Every control point's palette colour 1 or 2 (`palette`), linear.
pub fn linear_palette(set: &ControlSet, palette: u8) -> Vec<[f64; 3]> {
    set.control_points
        .iter()
        .map(|p| rgb_srgb_to_linear(if palette == 1 { p.colour1 } else { p.colour2 }))
        .collect()
}

/// The pixel stride of the colour samples: `solver.colour_stride_px`, widened for every
/// photograph alike where the grid over all photographs would have more than
/// `solver.max_colour_samples` points.
pub fn colour_stride(dataset: &Dataset) -> u32 {
    let solver = &dataset.project.solver;
    let budget = u64::from(solver.max_colour_samples);
    if budget == 0 {
        return solver.colour_stride_px;
    }
    let sizes: Vec<(u32, u32)> = dataset
        .photos
        .iter()
        .map(|p| (p.camera.intrinsics.width, p.camera.intrinsics.height))
        .collect();
    let grid_points = |stride: u32| -> u64 {
        sizes
            .iter()
            .map(|&(w, h)| u64::from(w.div_ceil(stride)) * u64::from(h.div_ceil(stride)))
            .sum()
    };
    // No stride below √(pixels / budget) fits; past the largest side every photograph
    // is one grid point.
    let pixels: f64 = sizes
        .iter()
        .map(|&(w, h)| f64::from(w) * f64::from(h))
        .sum();
    let largest_side = sizes.iter().map(|&(w, h)| w.max(h)).max().unwrap_or(1);
    let mut stride = solver
        .colour_stride_px
        .max(((pixels / budget as f64).sqrt() as u32).min(largest_side));
    while grid_points(stride) > budget && stride < largest_side {
        stride += 1;
    }
    stride
}

/// Samples every photograph of the dataset on a grid of `stride` pixels.
pub fn colour_samples(dataset: &Dataset, stride: u32) -> Result<Vec<ColourSample>> {
    let offset = shadow_offset(&dataset.mesh);
    let effects = &Effects::from_photos(&dataset.project.photos);
    let mut out = Vec::new();
    for (index, photo) in dataset.photos.iter().enumerate() {
        let image = photo.read_image()?;
        let camera = &photo.camera;
        let rows: Vec<u32> = (0..image.height).step_by(stride as usize).collect();
        let samples: Vec<ColourSample> = rows
            .par_iter()
            .flat_map_iter(|&y| {
                let image = &image;
                (0..image.width)
                    .step_by(stride as usize)
                    .filter_map(move |x| {
                        let samples = image.srgb8
                            [3 * (y as usize * image.width as usize + x as usize)..][..3]
                            .to_vec();
                        if samples.iter().any(|&c| c == 0 || c == 255) {
                            return None;
                        }
                        let pixel = DVec2::new(f64::from(x) + 0.5, f64::from(y) + 0.5);
                        if !photo.in_mask(pixel) {
                            return None;
                        }
                        let surface = back_project(camera, &dataset.bvh, &dataset.mesh, pixel)?;
                        let edge = [DVec2::X, -DVec2::X, DVec2::Y, -DVec2::Y].iter().any(|d| {
                            back_project(camera, &dataset.bvh, &dataset.mesh, pixel + *d).is_none()
                        });
                        if edge {
                            return None;
                        }
                        let shading = light_factor(
                            effects,
                            &dataset.bvh,
                            offset,
                            &surface,
                            surface.shading_normal,
                        );
                        Some(ColourSample {
                            photo: index,
                            pixel,
                            position: surface.position,
                            shading,
                            observed: image.linear(x, y),
                        })
                    })
            })
            .collect();
        out.extend(samples);
    }
    Ok(out)
}

/// The colours found, per control point, linear RGB, with one standard deviation each
/// (`None` where no pixel constrains it).
#[derive(Debug, Clone, PartialEq)]
pub struct ColourFit {
    /// colour1 per point, linear.
    pub colour1: Vec<[f64; 3]>,
    /// colour2 per point, linear.
    pub colour2: Vec<[f64; 3]>,
    /// Standard deviation of colour1, linear units.
    pub colour1_sigma: Vec<Option<f64>>,
    /// Standard deviation of colour2, linear units.
    pub colour2_sigma: Vec<Option<f64>>,
    /// RMS residual over the samples used, linear units.
    pub rms: f64,
    /// Samples used.
    pub samples: usize,
}

/// One sample's sparse design row (unknown, coefficient) and the known part of its model.
type DesignRow = (Vec<(usize, f64)>, [f64; 3]);

/// Solves the colours of `tcf`'s control points (the set's geometry as fitted) from the
/// samples, with the weights of `weighting` (all points, or the nearest); `fit1`/`fit2`
/// say which palette colours are unknowns (others stay at `start1`/`start2`, linear).
pub fn solve_colours(
    tcf: &Tcf,
    weighting: &Weighting,
    samples: &[ColourSample],
    start1: &[[f64; 3]],
    start2: &[[f64; 3]],
    fit1: bool,
    fit2: bool,
) -> ColourFit {
    let n = tcf.len();
    let positions: Vec<glam::DVec3> = samples.iter().map(|s| s.position).collect();
    let table = weighting.table(&positions);
    let values: Vec<f64> = samples
        .par_iter()
        .map_init(Scratch::default, |scratch, s| {
            tcf.evaluate(s.position, scratch).value
        })
        .collect();
    // Unknown k: (palette, point), both palettes of a point side by side.
    let per_point = usize::from(fit1) + usize::from(fit2);
    let k = per_point * n;
    let index = |palette: usize, j: usize| -> Option<usize> {
        match (palette, fit1, fit2) {
            (1, true, _) => Some(j * per_point),
            (2, true, true) => Some(j * per_point + 1),
            (2, false, true) => Some(j * per_point),
            _ => None,
        }
    };
    // Per sample: the sparse design row and the part of the model that is known.
    let rows: Vec<DesignRow> = (0..samples.len())
        .into_par_iter()
        .map(|i| {
            let (f, v) = (samples[i].shading, values[i]);
            let (points, w, _) = table.row(i);
            let mut design = Vec::with_capacity(2 * points.len());
            let mut known = [0.0; 3];
            for (&j, w) in points.iter().zip(w) {
                let j = j as usize;
                for (palette, d, start) in
                    [(1, f * (1.0 - v) * w, start1[j]), (2, f * v * w, start2[j])]
                {
                    match index(palette, j) {
                        Some(u) => design.push((u, d)),
                        None => (0..3).for_each(|c| known[c] += d * start[c]),
                    }
                }
            }
            (design, known)
        })
        .collect();
    let mut robust = vec![1.0; samples.len()];
    let mut solution = vec![[0.0; 3]; k];
    let mut covariance_diagonal = vec![0.0; k];
    let mut support = vec![0.0; k];
    for (design, _) in &rows {
        for (u, d) in design {
            support[*u] += d.abs();
        }
    }
    let mut rms = 0.0;
    for _pass in 0..4 {
        let (x, inverse_diagonal) = if k <= DENSE_UNKNOWNS {
            let Some(dense) = solve_dense(&rows, samples, &robust, k, n, &index, start1, start2)
            else {
                break;
            };
            dense
        } else {
            solve_iterative(&rows, samples, &robust, k, n, &index, start1, start2)
        };
        for (p, value) in solution.iter_mut().enumerate() {
            *value = x[p];
        }
        // Residuals, their robust scale and the Huber weights of the next pass.
        let residuals: Vec<f64> = rows
            .iter()
            .zip(samples)
            .map(|((design, known), s)| {
                let mut sum = 0.0;
                for (c, observed) in s.observed.iter().enumerate() {
                    let model =
                        known[c] + design.iter().map(|&(u, d)| d * solution[u][c]).sum::<f64>();
                    sum += (observed - model).powi(2);
                }
                (sum / 3.0).sqrt()
            })
            .collect();
        let mut sorted = residuals.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
        let scale = (3.0 * median / 0.6745).max(1e-6);
        robust = residuals
            .iter()
            .map(|r| if *r <= scale { 1.0 } else { scale / r })
            .collect();
        let used: f64 = robust.iter().sum();
        let weighted: f64 = residuals.iter().zip(&robust).map(|(r, w)| w * r * r).sum();
        rms = (weighted / used.max(1.0)).sqrt();
        let dof = (samples.len() as f64 - k as f64).max(1.0);
        for (p, c) in covariance_diagonal.iter_mut().enumerate() {
            *c = inverse_diagonal[p] * weighted / dof;
        }
    }
    let mut fit = ColourFit {
        colour1: start1.to_vec(),
        colour2: start2.to_vec(),
        colour1_sigma: vec![None; n],
        colour2_sigma: vec![None; n],
        rms,
        samples: samples.len(),
    };
    let most = support.iter().copied().fold(0.0, f64::max);
    for j in 0..n {
        for palette in [1, 2] {
            let Some(p) = index(palette, j) else { continue };
            // A colour the pixels barely weigh on stays at its start, with no uncertainty.
            if support[p].is_nan() || support[p] <= UNSEEN_SUPPORT * most {
                continue;
            }
            let value = solution[p].map(|c| c.clamp(0.0, 1.0));
            let sigma = Some(covariance_diagonal[p].max(0.0).sqrt());
            if palette == 1 {
                fit.colour1[j] = value;
                fit.colour1_sigma[j] = sigma;
            } else {
                fit.colour2[j] = value;
                fit.colour2_sigma[j] = sigma;
            }
        }
    }
    fit
}

/// Unknowns above which the colours are solved by conjugate gradients instead of a dense
/// Cholesky factorisation (whose matrix would take k² doubles).
const DENSE_UNKNOWNS: usize = 2000;

/// A tiny ridge towards the start keeps colours no pixel sees where they were: this share
/// of the mean diagonal.
const RIDGE: f64 = 1e-9;

/// The ridge of a normal matrix whose diagonal is `diagonal`.
fn ridge(diagonal: impl Iterator<Item = f64>, k: usize) -> f64 {
    RIDGE * diagonal.sum::<f64>().max(f64::MIN_POSITIVE) / k.max(1) as f64
}

/// The unknown of palette 1 or 2 of point j, if it is one.
type Index<'a> = &'a dyn Fn(usize, usize) -> Option<usize>;

/// The right-hand sides `Σ r d (observed − known)` per unknown and channel, and the ridge's
/// pull towards the start added to them, for ridge weight `ridge`.
#[allow(clippy::too_many_arguments)]
fn right_hand_sides(
    rows: &[DesignRow],
    samples: &[ColourSample],
    robust: &[f64],
    k: usize,
    n: usize,
    index: Index,
    start: (&[[f64; 3]], &[[f64; 3]]),
    ridge: f64,
) -> Vec<[f64; 3]> {
    let mut b = vec![[0.0; 3]; k];
    for (((design, known), s), r) in rows.iter().zip(samples).zip(robust) {
        for &(p, dp) in design {
            for c in 0..3 {
                b[p][c] += r * dp * (s.observed[c] - known[c]);
            }
        }
    }
    for j in 0..n {
        for (palette, colour) in [(1, start.0[j]), (2, start.1[j])] {
            if let Some(p) = index(palette, j) {
                (0..3).for_each(|c| b[p][c] += ridge * colour[c]);
            }
        }
    }
    b
}

/// One weighted least-squares solve by a dense Cholesky factorisation: the solution per
/// unknown and the diagonal of the inverse normal matrix (`None` if not positive definite).
#[allow(clippy::too_many_arguments)]
fn solve_dense(
    rows: &[DesignRow],
    samples: &[ColourSample],
    robust: &[f64],
    k: usize,
    n: usize,
    index: Index,
    start1: &[[f64; 3]],
    start2: &[[f64; 3]],
) -> Option<(Vec<[f64; 3]>, Vec<f64>)> {
    let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
    for ((design, _), r) in rows.iter().zip(robust) {
        for &(p, dp) in design {
            for &(q, dq) in design {
                a[(p, q)] += r * dp * dq;
            }
        }
    }
    let ridge = ridge((0..k).map(|p| a[(p, p)]), k);
    for p in 0..k {
        a[(p, p)] += ridge;
    }
    let b = right_hand_sides(rows, samples, robust, k, n, index, (start1, start2), ridge);
    let cholesky = a.cholesky()?;
    let rhs = nalgebra::DMatrix::from_fn(k, 3, |p, c| b[p][c]);
    let x = cholesky.solve(&rhs);
    let inverse = cholesky.inverse();
    Some((
        (0..k).map(|p| [x[(p, 0)], x[(p, 1)], x[(p, 2)]]).collect(),
        (0..k).map(|p| inverse[(p, p)]).collect(),
    ))
}

/// One weighted least-squares solve by conjugate gradients on the sparse rows, Jacobi
/// preconditioned, to a relative residual of 1e-10 (at most 500 iterations per channel):
/// the solution and, for the uncertainties, the inverse of the normal matrix's diagonal
/// (which ignores correlations between neighbouring points).
#[allow(clippy::too_many_arguments)]
fn solve_iterative(
    rows: &[DesignRow],
    samples: &[ColourSample],
    robust: &[f64],
    k: usize,
    n: usize,
    index: Index,
    start1: &[[f64; 3]],
    start2: &[[f64; 3]],
) -> (Vec<[f64; 3]>, Vec<f64>) {
    let mut diagonal = vec![0.0; k];
    for ((design, _), r) in rows.iter().zip(robust) {
        for &(p, dp) in design {
            diagonal[p] += r * dp * dp;
        }
    }
    let ridge = ridge(diagonal.iter().copied(), k);
    diagonal.iter_mut().for_each(|d| *d += ridge);
    let b = right_hand_sides(rows, samples, robust, k, n, index, (start1, start2), ridge);
    // A v = Σ_rows r d (d · v) + ridge v, summed in row order (the same bits on any
    // number of threads).
    let apply = |v: &[f64]| -> Vec<f64> {
        let mut out: Vec<f64> = v.iter().map(|x| ridge * x).collect();
        for ((design, _), r) in rows.iter().zip(robust) {
            let dv: f64 = design.iter().map(|&(p, d)| d * v[p]).sum();
            for &(p, d) in design {
                out[p] += r * d * dv;
            }
        }
        out
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut x = vec![[0.0; 3]; k];
    for c in 0..3 {
        let rhs: Vec<f64> = b.iter().map(|v| v[c]).collect();
        let norm = dot(&rhs, &rhs).sqrt();
        let mut xc = vec![0.0; k];
        let mut r = rhs.clone();
        let mut z: Vec<f64> = r.iter().zip(&diagonal).map(|(r, d)| r / d).collect();
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        for _ in 0..500 {
            if dot(&r, &r).sqrt() <= 1e-10 * norm || rz <= 0.0 {
                break;
            }
            let ap = apply(&p);
            let alpha = rz / dot(&p, &ap);
            if !alpha.is_finite() {
                break;
            }
            xc.iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
            r.iter_mut().zip(&ap).for_each(|(r, a)| *r -= alpha * a);
            z = r.iter().zip(&diagonal).map(|(r, d)| r / d).collect();
            let next = dot(&r, &z);
            let beta = next / rz;
            rz = next;
            p.iter_mut().zip(&z).for_each(|(p, z)| *p = z + beta * *p);
        }
        for (value, v) in x.iter_mut().zip(xc) {
            value[c] = v;
        }
    }
    (x, diagonal.iter().map(|d| 1.0 / d).collect())
}

/// A linear standard deviation at linear value `v` in sRGB units (first order).
pub fn srgb_sigma(v: f64, sigma: f64) -> f64 {
    let h = 1e-4;
    let slope = (linear_to_srgb((v + h).min(1.0)) - linear_to_srgb((v - h).max(0.0)))
        / ((v + h).min(1.0) - (v - h).max(0.0));
    slope * sigma
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conjugate_gradients_give_the_dense_solution() {
        // 30 points, each pixel weighing on three neighbouring points' two palettes.
        let n = 30;
        let k = 2 * n;
        let index = |palette: usize, j: usize| Some(2 * j + palette - 1);
        let mut rows = Vec::new();
        let mut samples = Vec::new();
        for i in 0..2000 {
            let j = i % (n - 2);
            let v = 0.5 + 0.45 * (i as f64 * 0.37).sin();
            let a = 0.2 * (i as f64 * 0.23).sin();
            let w = [0.5 + a, 0.3 - a / 2.0, 0.2 - a / 2.0];
            let design: Vec<(usize, f64)> = (0..3)
                .flat_map(|e| [(2 * (j + e), (1.0 - v) * w[e]), (2 * (j + e) + 1, v * w[e])])
                .collect();
            rows.push((design, [0.0; 3]));
            let c = (i as f64 * 0.11).cos();
            samples.push(ColourSample {
                photo: 0,
                pixel: DVec2::ZERO,
                position: DVec3::ZERO,
                shading: 1.0,
                observed: [0.4 + 0.1 * c, 0.5 - 0.2 * c, 0.3],
            });
        }
        let robust = vec![1.0; rows.len()];
        let start = vec![[0.5; 3]; n];
        let (dense, dense_inverse) =
            solve_dense(&rows, &samples, &robust, k, n, &index, &start, &start).unwrap();
        let (iterative, diagonal_inverse) =
            solve_iterative(&rows, &samples, &robust, k, n, &index, &start, &start);
        for (a, b) in dense.iter().zip(&iterative) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-7, "{a:?} {b:?}");
            }
        }
        // 1/A_pp never exceeds (A⁻¹)_pp: the diagonal uncertainties are a lower bound.
        for (d, i) in diagonal_inverse.iter().zip(&dense_inverse) {
            assert!(*d <= i * (1.0 + 1e-9) && *d > 0.0);
        }
    }
}
