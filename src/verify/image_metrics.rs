//! A render compared with its photograph on the object: per-pixel CIE76 ΔE, PSNR and SSIM
//! over the pixels of an object mask. Both images are 8-bit sRGB, row-major from the top
//! left, three samples per pixel.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::colour::{delta_e, srgb8_to_linear};

/// The PSNR reported for identical images, whose true PSNR is infinite, dB.
pub const PSNR_CAP_DB: f64 = 150.0;

/// SSIM's Gaussian window: σ in pixels and the radius it is cut at (Wang et al. 2004).
const SSIM_SIGMA_PX: f64 = 1.5;
const SSIM_RADIUS_PX: usize = 5;
/// SSIM's stabilising constants (K1 L)² and (K2 L)² for luma in [0, 1].
const SSIM_C1: f64 = 0.01 * 0.01;
const SSIM_C2: f64 = 0.03 * 0.03;

/// The object pixels of a `width × height` image: those whose centre ray and the rays
/// one pixel left, right, up and down all meet the mesh (`hit`), and that lie inside the
/// photograph's mask (`in_mask`, pixel centre). The one-pixel margin keeps out the
/// silhouette, where a pixel mixes object and background.
pub fn object_mask(
    hit: &[bool],
    width: usize,
    height: usize,
    in_mask: impl Fn(usize, usize) -> bool + Sync,
) -> Vec<bool> {
    (0..width * height)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (i % width, i / width);
            let inner = x > 0 && y > 0 && x + 1 < width && y + 1 < height;
            inner
                && hit[i]
                && hit[i - 1]
                && hit[i + 1]
                && hit[i - width]
                && hit[i + width]
                && in_mask(x, y)
        })
        .collect()
}

/// The colour difference of one image pair on its mask, in sums that pool over images.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ColourComparison {
    /// ΔE per pixel (`NaN` outside the mask), row-major.
    pub delta_e: Vec<f64>,
    /// Object pixels compared.
    pub pixels: usize,
    /// Σ of squared differences of the 8-bit samples over the object, all channels.
    pub squared_error: f64,
    /// Σ of the SSIM map over the object.
    pub ssim_sum: f64,
}

/// Compares `render` with `photo` (8-bit sRGB, `width × height`) on `mask`.
pub fn compare(
    photo: &[u8],
    render: &[u8],
    width: usize,
    height: usize,
    mask: &[bool],
) -> ColourComparison {
    let linear = |image: &[u8], i: usize| [0, 1, 2].map(|c| srgb8_to_linear(image[3 * i + c]));
    let delta: Vec<f64> = (0..width * height)
        .into_par_iter()
        .map(|i| {
            if mask[i] {
                delta_e(linear(photo, i), linear(render, i))
            } else {
                f64::NAN
            }
        })
        .collect();
    let squared_error = (0..width * height)
        .filter(|&i| mask[i])
        .map(|i| {
            (0..3)
                .map(|c| (f64::from(photo[3 * i + c]) - f64::from(render[3 * i + c])).powi(2))
                .sum::<f64>()
        })
        .sum();
    let ssim = ssim_map(photo, render, width, height, mask);
    ColourComparison {
        pixels: mask.iter().filter(|&&m| m).count(),
        squared_error,
        ssim_sum: (0..width * height)
            .filter(|&i| mask[i])
            .map(|i| ssim[i])
            .sum(),
        delta_e: delta,
    }
}

/// The figures of a comparison, or of several pooled (`null` without object pixels).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourMetrics {
    /// Object pixels compared.
    pub pixels: usize,
    /// Mean CIE76 ΔE.
    pub delta_e_mean: Option<f64>,
    /// 95th percentile of ΔE.
    pub delta_e_p95: Option<f64>,
    /// PSNR of the 8-bit sRGB samples on the object, dB (capped at [`PSNR_CAP_DB`]).
    pub psnr_db: Option<f64>,
    /// Mean SSIM of the luma on the object, in [−1, 1].
    pub ssim: Option<f64>,
}

impl ColourMetrics {
    /// The pooled figures of `comparisons`: every object pixel counts once.
    pub fn pool(comparisons: &[&ColourComparison]) -> Self {
        let pixels: usize = comparisons.iter().map(|c| c.pixels).sum();
        if pixels == 0 {
            return Self {
                pixels,
                delta_e_mean: None,
                delta_e_p95: None,
                psnr_db: None,
                ssim: None,
            };
        }
        let mut values: Vec<f64> = comparisons
            .iter()
            .flat_map(|c| c.delta_e.iter().copied().filter(|v| !v.is_nan()))
            .collect();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let rank = ((n - 1.0) * 0.95).round() as usize;
        let (_, p95, _) = values.select_nth_unstable_by(rank, f64::total_cmp);
        let squared: f64 = comparisons.iter().map(|c| c.squared_error).sum();
        let mse = squared / (3.0 * pixels as f64);
        let psnr = if mse > 0.0 {
            (10.0 * (255.0 * 255.0 / mse).log10()).min(PSNR_CAP_DB)
        } else {
            PSNR_CAP_DB
        };
        Self {
            pixels,
            delta_e_mean: Some(mean),
            delta_e_p95: Some(*p95),
            psnr_db: Some(psnr),
            ssim: Some(comparisons.iter().map(|c| c.ssim_sum).sum::<f64>() / pixels as f64),
        }
    }
}

/// BT.601 luma of an 8-bit sRGB pixel, in [0, 1] (the usual input of SSIM).
fn luma(image: &[u8], i: usize) -> f64 {
    (0.299 * f64::from(image[3 * i])
        + 0.587 * f64::from(image[3 * i + 1])
        + 0.114 * f64::from(image[3 * i + 2]))
        / 255.0
}

/// The SSIM map of the lumas, with every window restricted to the mask: the Gaussian
/// window's weights are renormalised over its pixels inside the mask, so the background
/// around the object never enters. Outside the mask the map is 0.
fn ssim_map(photo: &[u8], render: &[u8], width: usize, height: usize, mask: &[bool]) -> Vec<f64> {
    let n = width * height;
    let m: Vec<f64> = mask.iter().map(|&v| f64::from(u8::from(v))).collect();
    let x: Vec<f64> = (0..n).map(|i| m[i] * luma(photo, i)).collect();
    let y: Vec<f64> = (0..n).map(|i| m[i] * luma(render, i)).collect();
    let xx: Vec<f64> = (0..n).map(|i| x[i] * x[i]).collect();
    let yy: Vec<f64> = (0..n).map(|i| y[i] * y[i]).collect();
    let xy: Vec<f64> = (0..n).map(|i| x[i] * y[i]).collect();
    let [gm, gx, gy, gxx, gyy, gxy] =
        [m, x, y, xx, yy, xy].map(|plane| gaussian_filter(&plane, width, height));
    (0..n)
        .into_par_iter()
        .map(|i| {
            if !mask[i] || gm[i] <= 0.0 {
                return 0.0;
            }
            let w = gm[i];
            let (mx, my) = (gx[i] / w, gy[i] / w);
            let vx = (gxx[i] / w - mx * mx).max(0.0);
            let vy = (gyy[i] / w - my * my).max(0.0);
            let cxy = gxy[i] / w - mx * my;
            ((2.0 * mx * my + SSIM_C1) * (2.0 * cxy + SSIM_C2))
                / ((mx * mx + my * my + SSIM_C1) * (vx + vy + SSIM_C2))
        })
        .collect()
}

/// A separable Gaussian filter of a plane, zero beyond its edges.
fn gaussian_filter(plane: &[f64], width: usize, height: usize) -> Vec<f64> {
    let r = SSIM_RADIUS_PX as isize;
    let kernel: Vec<f64> = (-r..=r)
        .map(|d| (-((d * d) as f64) / (2.0 * SSIM_SIGMA_PX * SSIM_SIGMA_PX)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
    let pass = |src: &[f64], along_rows: bool| -> Vec<f64> {
        (0..width * height)
            .into_par_iter()
            .map(|i| {
                let (x, y) = ((i % width) as isize, (i / width) as isize);
                let mut sum = 0.0;
                for (k, weight) in kernel.iter().enumerate() {
                    let d = k as isize - r;
                    let (sx, sy) = if along_rows { (x + d, y) } else { (x, y + d) };
                    if sx >= 0 && sy >= 0 && (sx as usize) < width && (sy as usize) < height {
                        sum += weight * src[sy as usize * width + sx as usize];
                    }
                }
                sum
            })
            .collect()
    };
    pass(&pass(plane, true), false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(width: usize, height: usize, shift: u8) -> Vec<u8> {
        (0..width * height)
            .flat_map(|i| {
                let v = ((i % width) * 7 + (i / width) * 3) as u8;
                [v.wrapping_add(shift), v / 2, 200 - v / 4]
            })
            .collect()
    }

    #[test]
    fn identical_images_give_zero_difference_and_unit_ssim() {
        let (w, h) = (24, 16);
        let a = ramp(w, h, 0);
        let mask = object_mask(&vec![true; w * h], w, h, |_, _| true);
        assert!(!mask[0] && mask[w + 1]);
        let c = compare(&a, &a, w, h, &mask);
        let m = ColourMetrics::pool(&[&c]);
        assert_eq!(m.pixels, (w - 2) * (h - 2));
        assert_eq!(m.delta_e_mean, Some(0.0));
        assert_eq!(m.psnr_db, Some(PSNR_CAP_DB));
        assert!((m.ssim.unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_uniform_error_gives_the_psnr_of_its_size() {
        let (w, h) = (20, 20);
        let a = vec![100u8; 3 * w * h];
        let b = vec![110u8; 3 * w * h];
        let mask = vec![true; w * h];
        let m = ColourMetrics::pool(&[&compare(&a, &b, w, h, &mask)]);
        let expected = 10.0 * (255.0f64 * 255.0 / 100.0).log10();
        assert!((m.psnr_db.unwrap() - expected).abs() < 1e-12);
        // A shift of the mean lowers SSIM's luminance term only a little.
        assert!(m.ssim.unwrap() > 0.99 && m.ssim.unwrap() < 1.0);
        let (mean, p95) = (m.delta_e_mean.unwrap(), m.delta_e_p95.unwrap());
        assert!(mean > 2.0 && (p95 - mean).abs() < 1e-9 * mean, "{m:?}");
    }

    #[test]
    fn ssim_falls_for_structure_that_differs_and_ignores_the_background() {
        let (w, h) = (32, 32);
        let a = ramp(w, h, 0);
        let noise: Vec<u8> = (0..3 * w * h)
            .map(|i| ((i * 2_654_435_761) >> 7) as u8)
            .collect();
        let inside = |x: usize, _y: usize| x < 16;
        let mask = object_mask(&vec![true; w * h], w, h, inside);
        // The right half differs completely but lies outside the mask.
        let mut b = a.clone();
        for i in 0..w * h {
            if i % w >= 16 {
                b[3 * i..3 * i + 3].copy_from_slice(&noise[3 * i..3 * i + 3]);
            }
        }
        let masked = ColourMetrics::pool(&[&compare(&a, &b, w, h, &mask)]);
        assert!((masked.ssim.unwrap() - 1.0).abs() < 1e-12, "{masked:?}");
        let whole = vec![true; w * h];
        let unmasked = ColourMetrics::pool(&[&compare(&a, &b, w, h, &whole)]);
        assert!(unmasked.ssim.unwrap() < 0.8, "{unmasked:?}");
    }

    #[test]
    fn pooling_weights_every_pixel_once_and_empty_masks_give_null() {
        let (w, h) = (10, 10);
        let a = vec![50u8; 3 * w * h];
        let b = vec![60u8; 3 * w * h];
        let all = vec![true; w * h];
        let none = vec![false; w * h];
        let same = compare(&a, &a, w, h, &all);
        let off = compare(&a, &b, w, h, &all);
        let pooled = ColourMetrics::pool(&[&same, &off]);
        let alone = ColourMetrics::pool(&[&off]);
        assert_eq!(pooled.pixels, 200);
        assert!((pooled.delta_e_mean.unwrap() - alone.delta_e_mean.unwrap() / 2.0).abs() < 1e-12);
        let empty = ColourMetrics::pool(&[&compare(&a, &b, w, h, &none)]);
        assert_eq!(empty.pixels, 0);
        assert!(empty.psnr_db.is_none() && empty.ssim.is_none());
    }
}
