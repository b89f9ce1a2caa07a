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

/// Width of a bin of the ΔE histogram, in ΔE: percentiles are reported to half of it.
const DELTA_E_BIN: f64 = 1.0 / 1024.0;

/// The colour difference of image pairs on their masks, in sums that pool over images:
/// memory bounded by the spread of ΔE, not by the pixels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ColourComparison {
    /// Object pixels compared.
    pub pixels: usize,
    /// Σ of squared differences of the 8-bit samples over the object, all channels.
    pub squared_error: f64,
    /// Σ of the SSIM map over the object.
    pub ssim_sum: f64,
    /// Σ ΔE over the object.
    pub delta_e_sum: f64,
    /// Object pixels per ΔE bin of width `DELTA_E_BIN` from 0.
    pub delta_e_counts: Vec<u64>,
}

impl ColourComparison {
    /// Adds `other`'s pixels to these.
    pub fn add(&mut self, other: &ColourComparison) {
        self.pixels += other.pixels;
        self.squared_error += other.squared_error;
        self.ssim_sum += other.ssim_sum;
        self.delta_e_sum += other.delta_e_sum;
        if self.delta_e_counts.len() < other.delta_e_counts.len() {
            self.delta_e_counts.resize(other.delta_e_counts.len(), 0);
        }
        for (a, b) in self.delta_e_counts.iter_mut().zip(&other.delta_e_counts) {
            *a += b;
        }
    }
}

/// Compares `render` with `photo` (8-bit sRGB, `width × height`) on `mask`; returns the
/// sums and the ΔE map (`NaN` outside the mask, row-major).
pub fn compare(
    photo: &[u8],
    render: &[u8],
    width: usize,
    height: usize,
    mask: &[bool],
) -> (ColourComparison, Vec<f64>) {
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
    let mut comparison = ColourComparison {
        ssim_sum: ssim_sum(photo, render, width, height, mask),
        ..ColourComparison::default()
    };
    for i in (0..width * height).filter(|&i| mask[i]) {
        comparison.pixels += 1;
        comparison.squared_error += (0..3)
            .map(|c| (f64::from(photo[3 * i + c]) - f64::from(render[3 * i + c])).powi(2))
            .sum::<f64>();
        let value = delta[i];
        comparison.delta_e_sum += value;
        // ΔE between colours in the sRGB gamut stays below 260: the cast cannot wrap.
        let bin = (value / DELTA_E_BIN) as usize;
        if comparison.delta_e_counts.len() <= bin {
            comparison.delta_e_counts.resize(bin + 1, 0);
        }
        comparison.delta_e_counts[bin] += 1;
    }
    (comparison, delta)
}

/// The figures of a comparison, or of several pooled (`null` without object pixels).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourMetrics {
    /// Object pixels compared.
    pub pixels: usize,
    /// Mean CIE76 ΔE.
    pub delta_e_mean: Option<f64>,
    /// 95th percentile of ΔE, to 1/2048 (the middle of its histogram bin).
    pub delta_e_p95: Option<f64>,
    /// PSNR of the 8-bit sRGB samples on the object, dB (capped at [`PSNR_CAP_DB`]).
    pub psnr_db: Option<f64>,
    /// Mean SSIM of the luma on the object, in [−1, 1].
    pub ssim: Option<f64>,
}

impl ColourMetrics {
    /// The figures of `comparison`, one or several pooled: every object pixel counts once.
    pub fn of(comparison: &ColourComparison) -> Self {
        let pixels = comparison.pixels;
        if pixels == 0 {
            return Self {
                pixels,
                delta_e_mean: None,
                delta_e_p95: None,
                psnr_db: None,
                ssim: None,
            };
        }
        let n = pixels as f64;
        // The 0-based rank of the 95th percentile, and the bin that holds it.
        let rank = ((n - 1.0) * 0.95).round() as u64;
        let mut below = 0;
        let bin = comparison
            .delta_e_counts
            .iter()
            .position(|&count| {
                below += count;
                below > rank
            })
            .unwrap_or(comparison.delta_e_counts.len());
        let mse = comparison.squared_error / (3.0 * n);
        let psnr = if mse > 0.0 {
            (10.0 * (255.0 * 255.0 / mse).log10()).min(PSNR_CAP_DB)
        } else {
            PSNR_CAP_DB
        };
        Self {
            pixels,
            delta_e_mean: Some(comparison.delta_e_sum / n),
            delta_e_p95: Some((bin as f64 + 0.5) * DELTA_E_BIN),
            psnr_db: Some(psnr),
            ssim: Some(comparison.ssim_sum / n),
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

/// Rows of the image the SSIM works on at once (each thread holds its band's windows,
/// with [`SSIM_RADIUS_PX`] rows above and below).
const SSIM_BAND_ROWS: usize = 32;

/// Σ over the mask of the SSIM map of the lumas, with every window restricted to the
/// mask: the Gaussian window's weights are renormalised over its pixels inside the mask,
/// so the background around the object never enters. Computed in bands of rows, so
/// memory stays a few bands' worth whatever the image size.
fn ssim_sum(photo: &[u8], render: &[u8], width: usize, height: usize, mask: &[bool]) -> f64 {
    let r = SSIM_RADIUS_PX;
    let kernel: Vec<f64> = (-(r as isize)..=r as isize)
        .map(|d| (-((d * d) as f64) / (2.0 * SSIM_SIGMA_PX * SSIM_SIGMA_PX)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
    // The six planes at pixel i: the mask, the masked lumas, their squares and product.
    let planes = |i: usize| -> [f64; 6] {
        let m = f64::from(u8::from(mask[i]));
        let (x, y) = (m * luma(photo, i), m * luma(render, i));
        [m, x, y, x * x, y * y, x * y]
    };
    let band_sums: Vec<f64> = (0..height.div_ceil(SSIM_BAND_ROWS))
        .into_par_iter()
        .map(|band| {
            let (y0, y1) = (
                band * SSIM_BAND_ROWS,
                ((band + 1) * SSIM_BAND_ROWS).min(height),
            );
            // Filtered along the rows, for the band's rows and the window's reach
            // beyond them (zero beyond the image's edges).
            let (h0, h1) = (y0.saturating_sub(r), (y1 + r).min(height));
            let mut along_rows = vec![[0.0; 6]; (h1 - h0) * width];
            let mut row = Vec::with_capacity(width);
            for y in h0..h1 {
                row.clear();
                row.extend((0..width).map(|x| planes(y * width + x)));
                for x in 0..width {
                    let mut sum = [0.0; 6];
                    for (k, weight) in kernel.iter().enumerate() {
                        let Some(sx) = (x + k).checked_sub(r).filter(|&sx| sx < width) else {
                            continue;
                        };
                        for (s, v) in sum.iter_mut().zip(row[sx]) {
                            *s += weight * v;
                        }
                    }
                    along_rows[(y - h0) * width + x] = sum;
                }
            }
            let mut band_sum = 0.0;
            for y in y0..y1 {
                for x in (0..width).filter(|&x| mask[y * width + x]) {
                    let mut g = [0.0; 6];
                    for (k, weight) in kernel.iter().enumerate() {
                        let Some(sy) = (y + k).checked_sub(r).filter(|&sy| sy < height) else {
                            continue;
                        };
                        for (s, v) in g.iter_mut().zip(along_rows[(sy - h0) * width + x]) {
                            *s += weight * v;
                        }
                    }
                    let [gm, gx, gy, gxx, gyy, gxy] = g;
                    if gm <= 0.0 {
                        continue;
                    }
                    let (mx, my) = (gx / gm, gy / gm);
                    let vx = (gxx / gm - mx * mx).max(0.0);
                    let vy = (gyy / gm - my * my).max(0.0);
                    let cxy = gxy / gm - mx * my;
                    band_sum += ((2.0 * mx * my + SSIM_C1) * (2.0 * cxy + SSIM_C2))
                        / ((mx * mx + my * my + SSIM_C1) * (vx + vy + SSIM_C2));
                }
            }
            band_sum
        })
        .collect();
    band_sums.iter().sum()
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
        let (c, map) = compare(&a, &a, w, h, &mask);
        assert!(map[0].is_nan() && map[w + 1] == 0.0);
        let m = ColourMetrics::of(&c);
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
        let m = ColourMetrics::of(&compare(&a, &b, w, h, &mask).0);
        let expected = 10.0 * (255.0f64 * 255.0 / 100.0).log10();
        assert!((m.psnr_db.unwrap() - expected).abs() < 1e-12);
        // A shift of the mean lowers SSIM's luminance term only a little.
        assert!(m.ssim.unwrap() > 0.99 && m.ssim.unwrap() < 1.0);
        let (mean, p95) = (m.delta_e_mean.unwrap(), m.delta_e_p95.unwrap());
        assert!(
            mean > 2.0 && (p95 - mean).abs() <= 0.5 * DELTA_E_BIN,
            "{m:?}"
        );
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
        let masked = ColourMetrics::of(&compare(&a, &b, w, h, &mask).0);
        assert!((masked.ssim.unwrap() - 1.0).abs() < 1e-12, "{masked:?}");
        let whole = vec![true; w * h];
        let unmasked = ColourMetrics::of(&compare(&a, &b, w, h, &whole).0);
        assert!(unmasked.ssim.unwrap() < 0.8, "{unmasked:?}");
    }

    #[test]
    fn the_histograms_percentile_is_the_exact_one_to_half_a_bin() {
        let (w, h) = (40, 30);
        let a = ramp(w, h, 0);
        let b: Vec<u8> = (0..3 * w * h)
            .map(|i| a[i].wrapping_add(((i * 2_654_435_761) >> 9) as u8 % 23))
            .collect();
        let mask: Vec<bool> = (0..w * h).map(|i| i % 7 != 3).collect();
        let (c, map) = compare(&a, &b, w, h, &mask);
        let mut values: Vec<f64> = map.into_iter().filter(|v| !v.is_nan()).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let rank = ((values.len() - 1) as f64 * 0.95).round() as usize;
        let (_, exact, _) = values.select_nth_unstable_by(rank, f64::total_cmp);
        let m = ColourMetrics::of(&c);
        assert!(
            (m.delta_e_p95.unwrap() - *exact).abs() <= 0.5 * DELTA_E_BIN,
            "{m:?} {exact}"
        );
        assert!((m.delta_e_mean.unwrap() - mean).abs() < 1e-12 * mean);
        assert!(*exact > 2.0 * m.delta_e_mean.unwrap() / 3.0);
    }

    /// The SSIM sum over one image-wide plane per statistic, filtered along rows, then
    /// columns: what the banded computation must equal.
    fn ssim_sum_whole(photo: &[u8], render: &[u8], w: usize, h: usize, mask: &[bool]) -> f64 {
        let r = SSIM_RADIUS_PX as isize;
        let kernel: Vec<f64> = (-r..=r)
            .map(|d| (-((d * d) as f64) / (2.0 * SSIM_SIGMA_PX * SSIM_SIGMA_PX)).exp())
            .collect();
        let total: f64 = kernel.iter().sum();
        let filter = |plane: &[f64], along_rows: bool| -> Vec<f64> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as isize, (i / w) as isize);
                    (-r..=r)
                        .map(|d| {
                            let (sx, sy) = if along_rows { (x + d, y) } else { (x, y + d) };
                            let inside = sx >= 0 && sy >= 0 && sx < w as isize && sy < h as isize;
                            if inside {
                                kernel[(d + r) as usize] / total
                                    * plane[sy as usize * w + sx as usize]
                            } else {
                                0.0
                            }
                        })
                        .sum()
                })
                .collect()
        };
        let m: Vec<f64> = mask.iter().map(|&v| f64::from(u8::from(v))).collect();
        let x: Vec<f64> = (0..w * h).map(|i| m[i] * luma(photo, i)).collect();
        let y: Vec<f64> = (0..w * h).map(|i| m[i] * luma(render, i)).collect();
        let products =
            |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(a, b)| a * b).collect() };
        let planes = [
            m.clone(),
            x.clone(),
            y.clone(),
            products(&x, &x),
            products(&y, &y),
            products(&x, &y),
        ];
        let [gm, gx, gy, gxx, gyy, gxy] = planes.map(|p| filter(&filter(&p, true), false));
        (0..w * h)
            .filter(|&i| mask[i] && gm[i] > 0.0)
            .map(|i| {
                let (mx, my) = (gx[i] / gm[i], gy[i] / gm[i]);
                let vx = (gxx[i] / gm[i] - mx * mx).max(0.0);
                let vy = (gyy[i] / gm[i] - my * my).max(0.0);
                let cxy = gxy[i] / gm[i] - mx * my;
                ((2.0 * mx * my + SSIM_C1) * (2.0 * cxy + SSIM_C2))
                    / ((mx * mx + my * my + SSIM_C1) * (vx + vy + SSIM_C2))
            })
            .sum()
    }

    #[test]
    fn ssim_in_bands_of_rows_sums_what_whole_planes_do() {
        // Three bands and a part, so windows cross every band boundary.
        let (w, h) = (23, 3 * SSIM_BAND_ROWS + 7);
        let a = ramp(w, h, 0);
        let b: Vec<u8> = (0..3 * w * h)
            .map(|i| a[i].wrapping_add(((i * 2_654_435_761) >> 11) as u8 % 40))
            .collect();
        let mask: Vec<bool> = (0..w * h).map(|i| (i / w + i % w) % 11 != 0).collect();
        let banded = ssim_sum(&a, &b, w, h, &mask);
        let whole = ssim_sum_whole(&a, &b, w, h, &mask);
        assert!(
            (banded - whole).abs() < 1e-11 * whole.abs(),
            "{banded} vs {whole}"
        );
        assert!(banded < 0.9 * mask.iter().filter(|&&m| m).count() as f64);
    }

    #[test]
    fn pooling_weights_every_pixel_once_and_empty_masks_give_null() {
        let (w, h) = (10, 10);
        let a = vec![50u8; 3 * w * h];
        let b = vec![60u8; 3 * w * h];
        let all = vec![true; w * h];
        let none = vec![false; w * h];
        let (mut pooled, _) = compare(&a, &a, w, h, &all);
        let (off, _) = compare(&a, &b, w, h, &all);
        pooled.add(&off);
        let pooled = ColourMetrics::of(&pooled);
        let alone = ColourMetrics::of(&off);
        assert_eq!(pooled.pixels, 200);
        assert!((pooled.delta_e_mean.unwrap() - alone.delta_e_mean.unwrap() / 2.0).abs() < 1e-12);
        let empty = ColourMetrics::of(&compare(&a, &b, w, h, &none).0);
        assert_eq!(empty.pixels, 0);
        assert!(empty.psnr_db.is_none() && empty.ssim.is_none());
    }
}
