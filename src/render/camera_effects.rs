//! What a camera does to the light a render computes (`project.json` → `photos`), in the
//! order light meets them: optical blur (a Gaussian point spread), vignetting, exposure,
//! then sensor noise (shot and read), and clipping to [0, 1]. Quantisation to 8-bit sRGB
//! happens when the photograph is written. With every effect off the image is unchanged,
//! bit for bit. Images are linear RGB, row-major from the top left.

use rayon::prelude::*;

use crate::colour::Rgb;
use crate::project::Photos;

use crate::random;

/// The camera effects of a simulation, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraEffects {
    /// Gaussian blur σ, pixels (0: off).
    pub blur_px: f64,
    /// Light lost at the farthest corner, in [0, 1) (0: off).
    pub vignetting: f64,
    /// Exposure, stops.
    pub exposure_ev: f64,
    /// Photo-electrons at full scale (0: no shot noise).
    pub shot_noise_photons: f64,
    /// Read noise σ, linear units (0: off).
    pub noise_sigma: f64,
}

impl CameraEffects {
    /// The effects `photos` asks for.
    pub fn from_photos(p: &Photos) -> Self {
        Self {
            blur_px: p.blur_px,
            vignetting: p.vignetting,
            exposure_ev: p.exposure_ev,
            shot_noise_photons: p.shot_noise_photons,
            noise_sigma: p.noise_sigma,
        }
    }
}

/// Applies the effects to an image of `width × height` whose principal point is
/// `(cx, cy)` pixels; `seed` and `image_index` select the noise.
pub fn apply(
    image: &mut [Rgb],
    width: usize,
    height: usize,
    principal_point: (f64, f64),
    effects: &CameraEffects,
    seed: u64,
    image_index: u64,
) {
    if effects.blur_px > 0.0 {
        blur(image, width, height, effects.blur_px);
    }
    if effects.vignetting > 0.0 {
        vignette(image, width, height, principal_point, effects.vignetting);
    }
    if effects.exposure_ev != 0.0 {
        let gain = effects.exposure_ev.exp2();
        image.par_iter_mut().for_each(|p| *p = p.map(|c| c * gain));
    }
    let noisy = effects.shot_noise_photons > 0.0 || effects.noise_sigma > 0.0;
    if noisy {
        image.par_iter_mut().enumerate().for_each(|(i, p)| {
            for (c, v) in p.iter_mut().enumerate() {
                let shot = if effects.shot_noise_photons > 0.0 {
                    v.max(0.0) / effects.shot_noise_photons
                } else {
                    0.0
                };
                let sigma = (shot + effects.noise_sigma * effects.noise_sigma).sqrt();
                *v += sigma * random::normal(seed, image_index, 3 * i as u64 + c as u64);
            }
        });
    }
    if noisy || effects.exposure_ev != 0.0 {
        image
            .par_iter_mut()
            .for_each(|p| *p = p.map(|c| c.clamp(0.0, 1.0)));
    }
}

/// The normalised 1D Gaussian kernel of σ `sigma`, radius ⌈3σ⌉.
fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    let radius = (3.0 * sigma).ceil() as i64;
    let weights: Vec<f64> = (-radius..=radius)
        .map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp())
        .collect();
    let sum: f64 = weights.iter().sum();
    weights.into_iter().map(|w| w / sum).collect()
}

/// Separable Gaussian blur with edge pixels repeated outside the image.
fn blur(image: &mut [Rgb], width: usize, height: usize, sigma: f64) {
    let kernel = gaussian_kernel(sigma);
    let radius = (kernel.len() / 2) as i64;
    let pass = |source: &[Rgb], out: &mut [Rgb], horizontal: bool| {
        out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let mut sum = [0.0; 3];
                for (k, w) in kernel.iter().enumerate() {
                    let offset = k as i64 - radius;
                    let (sx, sy) = if horizontal {
                        ((x as i64 + offset).clamp(0, width as i64 - 1) as usize, y)
                    } else {
                        (x, (y as i64 + offset).clamp(0, height as i64 - 1) as usize)
                    };
                    let p = source[sy * width + sx];
                    (0..3).for_each(|c| sum[c] += w * p[c]);
                }
                *o = sum;
            }
        });
    };
    let mut temporary = vec![[0.0; 3]; image.len()];
    pass(image, &mut temporary, true);
    pass(&temporary, image, false);
}

/// Multiplies by `1 − strength · (r / r_max)²`, r the distance of the pixel centre from the
/// principal point and r_max that of the farthest image corner.
fn vignette(image: &mut [Rgb], width: usize, height: usize, (cx, cy): (f64, f64), strength: f64) {
    let corners = [
        (0.0, 0.0),
        (width as f64, 0.0),
        (0.0, height as f64),
        (width as f64, height as f64),
    ];
    let r_max2 = corners
        .iter()
        .map(|(x, y)| (x - cx).powi(2) + (y - cy).powi(2))
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    image
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(y, row)| {
            for (x, p) in row.iter_mut().enumerate() {
                let r2 = (x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2);
                let factor = 1.0 - strength * r2 / r_max2;
                *p = p.map(|c| c * factor);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    const OFF: CameraEffects = CameraEffects {
        blur_px: 0.0,
        vignetting: 0.0,
        exposure_ev: 0.0,
        shot_noise_photons: 0.0,
        noise_sigma: 0.0,
    };

    fn ramp(w: usize, h: usize) -> Vec<Rgb> {
        (0..w * h)
            .map(|i| [(i % w) as f64 / w as f64, (i / w) as f64 / h as f64, 0.25])
            .collect()
    }

    #[test]
    fn every_effect_off_changes_nothing() {
        let original = ramp(33, 17);
        let mut image = original.clone();
        apply(&mut image, 33, 17, (16.5, 8.5), &OFF, 1, 0);
        assert_eq!(image, original);
    }

    #[test]
    fn exposure_scales_and_clips() {
        let mut image = ramp(8, 4);
        apply(
            &mut image,
            8,
            4,
            (4.0, 2.0),
            &CameraEffects {
                exposure_ev: 1.0,
                ..OFF
            },
            1,
            0,
        );
        let original = ramp(8, 4);
        for (a, b) in image.iter().zip(&original) {
            for c in 0..3 {
                assert_eq!(a[c], (2.0 * b[c]).min(1.0));
            }
        }
    }

    #[test]
    fn vignetting_leaves_the_centre_and_darkens_the_corner() {
        let (w, h) = (101, 51);
        let mut image = vec![[0.5; 3]; w * h];
        apply(
            &mut image,
            w,
            h,
            (50.5, 25.5),
            &CameraEffects {
                vignetting: 0.4,
                ..OFF
            },
            1,
            0,
        );
        assert_eq!(image[25 * w + 50], [0.5; 3]);
        // The corner pixel centre is half a pixel inside the corner.
        let r2 = 50.0f64.powi(2) + 25.0f64.powi(2);
        let expected = 0.5 * (1.0 - 0.4 * r2 / (50.5f64.powi(2) + 25.5f64.powi(2)));
        assert!((image[0][0] - expected).abs() < 1e-12);
    }

    #[test]
    fn blur_keeps_constants_and_spreads_an_impulse_by_sigma() {
        let (w, h) = (41, 41);
        let mut flat = vec![[0.3; 3]; w * h];
        apply(
            &mut flat,
            w,
            h,
            (20.5, 20.5),
            &CameraEffects {
                blur_px: 2.0,
                ..OFF
            },
            1,
            0,
        );
        assert!(flat.iter().all(|p| (p[0] - 0.3).abs() < 1e-12));
        let mut impulse = vec![[0.0; 3]; w * h];
        impulse[20 * w + 20] = [1.0; 3];
        apply(
            &mut impulse,
            w,
            h,
            (20.5, 20.5),
            &CameraEffects {
                blur_px: 2.0,
                ..OFF
            },
            1,
            0,
        );
        let total: f64 = impulse.iter().map(|p| p[0]).sum();
        let variance_x: f64 = impulse
            .iter()
            .enumerate()
            .map(|(i, p)| p[0] * ((i % w) as f64 - 20.0).powi(2))
            .sum::<f64>()
            / total;
        assert!((total - 1.0).abs() < 1e-12);
        assert!((variance_x - 4.0).abs() < 0.05, "{variance_x}");
    }

    #[test]
    fn noise_has_the_asked_spread_and_the_seed_reproduces_it() {
        let (w, h) = (200, 200);
        let effects = CameraEffects {
            noise_sigma: 0.01,
            shot_noise_photons: 1000.0,
            ..OFF
        };
        let mut a = vec![[0.5; 3]; w * h];
        apply(&mut a, w, h, (100.0, 100.0), &effects, 42, 3);
        let values: Vec<f64> = a.iter().flat_map(|p| *p).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let sd =
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt();
        let expected = (0.5 / 1000.0 + 0.01f64.powi(2)).sqrt();
        assert!(
            (mean - 0.5).abs() < 1e-3 && (sd - expected).abs() < 0.02 * expected,
            "{mean} {sd} vs {expected}"
        );
        let mut b = vec![[0.5; 3]; w * h];
        apply(&mut b, w, h, (100.0, 100.0), &effects, 42, 3);
        assert_eq!(a, b);
        let mut c = vec![[0.5; 3]; w * h];
        apply(&mut c, w, h, (100.0, 100.0), &effects, 42, 4);
        assert_ne!(a, c);
    }
}
