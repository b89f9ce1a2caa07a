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

use crate::colour::linear_to_srgb;
use crate::error::Result;
use crate::geometry::bvh::Ray;
use crate::io::image::read_photograph;
use crate::observe::back_project;
use crate::project::Photos;
use crate::tcf::{Scratch, Tcf};

use super::dataset::Dataset;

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

/// The shading factor of a surface point under the project's light.
fn shading_factor(
    dataset: &Dataset,
    photos: &Photos,
    position: DVec3,
    geometric: DVec3,
    normal: DVec3,
    offset: f64,
) -> f64 {
    let Some(lambert) = &photos.shading else {
        return 1.0;
    };
    let light = lambert.light_direction();
    let lit = normal.dot(light) > 0.0
        && !(photos.shadows
            && dataset.bvh.any_hit(&Ray {
                origin: position + geometric * offset,
                direction: light,
                t_min: 0.0,
                t_max: f64::INFINITY,
            }));
    if lit {
        lambert.factor(normal)
    } else {
        lambert.ambient
    }
}

/// Samples every photograph of the dataset.
pub fn colour_samples(dataset: &Dataset, stride: u32) -> Result<Vec<ColourSample>> {
    let (lo, hi) = dataset.mesh.bounds();
    let offset = 1e-7 * (hi - lo).length().max(1e-300);
    let mut out = Vec::new();
    for (index, photo) in dataset.photos.iter().enumerate() {
        let image = read_photograph(&photo.image_path)?;
        let camera = &photo.camera;
        if (image.width, image.height) != (camera.intrinsics.width, camera.intrinsics.height) {
            return Err(crate::error::InputError::new(
                &photo.image_path,
                "image size",
                format!(
                    "expected {} × {} as in cameras.txt, found {} × {}",
                    camera.intrinsics.width, camera.intrinsics.height, image.width, image.height
                ),
            )
            .into());
        }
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
                        let shading = shading_factor(
                            dataset,
                            &dataset.project.photos,
                            surface.position,
                            surface.geometric_normal,
                            surface.shading_normal,
                            offset,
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

/// Solves the colours of `tcf`'s control points (the set's geometry as fitted) from the
/// samples; `fit1`/`fit2` say which palette colours are unknowns (others stay at
/// `start1`/`start2`, linear).
pub fn solve_colours(
    tcf: &Tcf,
    samples: &[ColourSample],
    start1: &[[f64; 3]],
    start2: &[[f64; 3]],
    fit1: bool,
    fit2: bool,
) -> ColourFit {
    let n = tcf.len();
    // Per sample: shading, value, weights.
    let rows: Vec<(f64, f64, Vec<f64>)> = samples
        .par_iter()
        .map_init(Scratch::default, |scratch, s| {
            let v = tcf.evaluate(s.position, scratch).value;
            let w = tcf.weights(s.position, scratch).to_vec();
            (s.shading, v, w)
        })
        .collect();
    let unknowns: Vec<(usize, usize)> = (0..n)
        .flat_map(|j| {
            let mut u = Vec::new();
            if fit1 {
                u.push((1, j));
            }
            if fit2 {
                u.push((2, j));
            }
            u
        })
        .collect();
    let k = unknowns.len();
    let design = |(f, v, w): &(f64, f64, Vec<f64>), (palette, j): (usize, usize)| {
        if palette == 1 {
            f * (1.0 - v) * w[j]
        } else {
            f * v * w[j]
        }
    };
    let known = |(f, v, w): &(f64, f64, Vec<f64>), c: usize| {
        let mut sum = 0.0;
        for j in 0..n {
            if !fit1 {
                sum += f * (1.0 - v) * w[j] * start1[j][c];
            }
            if !fit2 {
                sum += f * v * w[j] * start2[j][c];
            }
        }
        sum
    };
    let mut robust = vec![1.0; samples.len()];
    let mut solution = vec![[0.0; 3]; k];
    let mut covariance_diagonal = vec![0.0; k];
    let mut rms = 0.0;
    for _pass in 0..4 {
        let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
        let mut b = nalgebra::DMatrix::<f64>::zeros(k, 3);
        for ((row, s), r) in rows.iter().zip(samples).zip(&robust) {
            let d: Vec<f64> = unknowns.iter().map(|&u| design(row, u)).collect();
            for p in 0..k {
                if d[p] == 0.0 {
                    continue;
                }
                for q in 0..k {
                    a[(p, q)] += r * d[p] * d[q];
                }
                for c in 0..3 {
                    b[(p, c)] += r * d[p] * (s.observed[c] - known(row, c));
                }
            }
        }
        // A tiny ridge towards the start keeps colours no pixel sees where they were.
        let trace: f64 = (0..k)
            .map(|p| a[(p, p)])
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        let ridge = 1e-9 * trace / k.max(1) as f64;
        for (p, &(palette, j)) in unknowns.iter().enumerate() {
            a[(p, p)] += ridge;
            let start = if palette == 1 { start1[j] } else { start2[j] };
            for c in 0..3 {
                b[(p, c)] += ridge * start[c];
            }
        }
        let Some(cholesky) = a.clone().cholesky() else {
            break;
        };
        let x = cholesky.solve(&b);
        for p in 0..k {
            solution[p] = [x[(p, 0)], x[(p, 1)], x[(p, 2)]];
        }
        let inverse = cholesky.inverse();
        // Residuals, their robust scale and the Huber weights of the next pass.
        let residuals: Vec<f64> = rows
            .iter()
            .zip(samples)
            .map(|(row, s)| {
                let mut sum = 0.0;
                for (c, observed) in s.observed.iter().enumerate() {
                    let model = known(row, c)
                        + unknowns
                            .iter()
                            .zip(&solution)
                            .map(|(&u, x)| design(row, u) * x[c])
                            .sum::<f64>();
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
        rms = (residuals
            .iter()
            .zip(&robust)
            .map(|(r, w)| w * r * r)
            .sum::<f64>()
            / used.max(1.0))
        .sqrt();
        let dof = (samples.len() as f64 - k as f64).max(1.0);
        let sigma2 = residuals
            .iter()
            .zip(&robust)
            .map(|(r, w)| w * r * r)
            .sum::<f64>()
            / dof;
        for p in 0..k {
            covariance_diagonal[p] = inverse[(p, p)] * sigma2;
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
    // Support of each unknown: whether any sample weighs on it.
    let support: Vec<f64> = unknowns
        .iter()
        .map(|&u| rows.iter().map(|row| design(row, u).abs()).sum())
        .collect();
    let most = support.iter().copied().fold(0.0, f64::max);
    for (p, &(palette, j)) in unknowns.iter().enumerate() {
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
    fit
}

/// A linear standard deviation at linear value `v` in sRGB units (first order).
pub fn srgb_sigma(v: f64, sigma: f64) -> f64 {
    let h = 1e-4;
    let slope = (linear_to_srgb((v + h).min(1.0)) - linear_to_srgb((v - h).max(0.0)))
        / ((v + h).min(1.0) - (v - h).max(0.0));
    slope * sigma
}
