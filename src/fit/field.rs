//! The photographs' own field of vein directions and spacings: measured on the object's
//! pixels wherever there is texture, with no stroke needed.
//!
//! Per photograph, on its linear luma L (smoothed by a Gaussian of [`SMOOTHING_PX`] to damp
//! the sensor's noise), within each face of the object the photograph shows (its pixels
//! binned by the surface normal on the six faces of a cube, inside the `mask` polygon):
//! - **direction**: the structure tensor `J = G * (∇L ∇Lᵀ)` over a small window
//!   ([`DIRECTION_WINDOW_PX`]; a sinusoid's gradient points across its veins at every
//!   pixel, so no period need be covered), its leading eigenvector the direction across
//!   the veins and the vein direction the perpendicular; `((λ₁ − λ₂)/(λ₁ + λ₂))²`, the
//!   coherence, says how clearly one direction dominates;
//! - **spacing**: for a pattern that is a sinusoid of its phase, as sine and marble are,
//!   the mean squared gradient over the local variance is `(2π f)²` (f in cycles per pixel),
//!   whatever the contrast, once the window averages over the pattern's oscillation: its
//!   σ is [`WINDOW_PERIODS`] of the photograph's median period, which a first pass
//!   measures. The gradient is the exact one of the smoothed luma (Gaussian-derivative
//!   kernels), which is isotropic: no direction is favoured.
//!
//! Every window is a normalised convolution over one face alone (`G * (m x) / G * m`, m the
//! face's mask), so neither the background nor a neighbouring face at another angle
//! enters, and a pixel is used only where its window lies on its face. A face too small for
//! the spacing's window still gives directions.
//!
//! Samples are taken on a grid where the direction is coherent and the texture has
//! contrast, then thinned so that no face of the object (samples binned by their surface
//! normal) has more than the median face's count: a dominant flat face shows only the
//! in-surface part of the vein normal, and must not drown the oblique faces that show its
//! tilt.

use glam::DVec2;
use rayon::prelude::*;

use crate::dataset::Dataset;
use crate::error::Result;
use crate::render::surface_normals;

use super::observations::{Sample, sample_pixel};

/// σ of the Gaussian that smooths the luma before its gradient, pixels.
pub const SMOOTHING_PX: f64 = 1.0;

/// σ of the spacing's window, in periods of the photograph's median vein spacing.
pub const WINDOW_PERIODS: f64 = 0.4;

/// σ of the direction's window, pixels.
pub const DIRECTION_WINDOW_PX: f64 = 2.5;

/// σ of the first pass's window, pixels.
const FIRST_WINDOW_PX: f64 = 8.0;

/// The window's σ stays within these bounds, pixels.
const WINDOW_RANGE_PX: (f64, f64) = (3.0, 96.0);

/// Frequencies from this on (periods under three pixels) are noise, cycles per pixel.
const MAX_FREQUENCY: f64 = 1.0 / 3.0;

/// Coherence below which a pixel's direction is not used.
pub const MIN_COHERENCE: f64 = 0.5;

/// Share of a window that must lie on the object.
const MIN_INSIDE: f64 = 0.95;

/// Local variance below this share of the photograph's median is flat: no texture.
const MIN_CONTRAST: f64 = 0.1;

/// Samples over all photographs at most (before the faces are evened out).
pub const MAX_SAMPLES: usize = 20_000;

/// Normal bins per axis of the cube the faces are binned on (6 × n² bins).
const NORMAL_BINS: usize = 4;

/// The field measured in the photographs: direction samples (their `tangent` the vein
/// direction in the image) and each one's vein frequency.
#[derive(Debug, Clone, Default)]
pub struct PhotoField {
    /// One sample per grid pixel kept, in photograph order.
    pub samples: Vec<Sample>,
    /// Per sample, the frequency of the veins across them, cycles per pixel (`None` where
    /// the spacing's window does not fit on the face).
    pub frequencies: Vec<Option<f64>>,
    /// The grid's stride, pixels: the samples' spacing in each photograph.
    pub stride_px: f64,
}

/// One photograph's measurement at a pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// Pixel centre, COLMAP convention.
    pub pixel: DVec2,
    /// Unit vein direction in the image (undirected).
    pub direction: DVec2,
    /// Vein frequency across the veins, cycles per pixel (`None` where the spacing's
    /// window does not fit on the face).
    pub frequency: Option<f64>,
}

/// Measures the field in every photograph of `dataset`, sampled as the fit samples
/// strokes (views within `solver.max_view_angle_deg` of the surface normal).
pub fn measure(dataset: &Dataset) -> Result<PhotoField> {
    let min_cosine = dataset.project.solver.max_view_angle_deg.to_radians().cos();
    let object_pixels: f64 = dataset
        .photos
        .iter()
        .map(|p| f64::from(p.camera.intrinsics.width) * f64::from(p.camera.intrinsics.height))
        .sum();
    // A grid fine enough for the budget over all photographs (the object covers part of
    // each, so this errs on the side of more samples).
    let stride = ((object_pixels / MAX_SAMPLES as f64).sqrt().floor() as usize).max(4);
    let mut field = PhotoField {
        stride_px: stride as f64,
        ..PhotoField::default()
    };
    for (index, photo) in dataset.photos.iter().enumerate() {
        let image = photo.read_image()?;
        let (w, h) = (image.width as usize, image.height as usize);
        let luma: Vec<f64> = (0..w * h)
            .map(|i| crate::colour::luminance(image.linear((i % w) as u32, (i / w) as u32)))
            .collect();
        let normals = surface_normals(&dataset.mesh, &dataset.bvh, &photo.camera);
        let faces: Vec<u8> = normals
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let pixel = DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                match n {
                    Some(n) if photo.in_mask(pixel) => 1 + cube_face(*n) as u8,
                    _ => 0,
                }
            })
            .collect();
        for m in measure_image(&luma, &faces, w, h, stride) {
            if let Some(sample) = sample_pixel(dataset, index, m.pixel, m.direction, min_cosine) {
                field.samples.push(sample);
                field.frequencies.push(m.frequency);
            }
        }
    }
    Ok(even_faces(field))
}

/// The field of one image (`luma` row-major; `faces` per pixel 0 off the object, else the
/// face it belongs to) on a grid of `stride` pixels.
pub fn measure_image(
    luma: &[f64],
    faces: &[u8],
    w: usize,
    h: usize,
    stride: usize,
) -> Vec<Measured> {
    let mut present: Vec<u8> = faces.iter().copied().filter(|&f| f > 0).collect();
    present.sort_unstable();
    present.dedup();
    let layers: Vec<Face> = present
        .par_iter()
        .map(|&f| Face::new(luma, faces, f, w, h))
        .collect();
    // The median frequency over every face, with a window of FIRST_WINDOW_PX.
    let mut first: Vec<f64> = layers
        .iter()
        .flat_map(|face| face.frequencies(FIRST_WINDOW_PX, stride))
        .collect();
    first.sort_by(f64::total_cmp);
    let Some(&median) = first.get(first.len() / 2) else {
        return Vec::new();
    };
    let sigma = (WINDOW_PERIODS / median).clamp(WINDOW_RANGE_PX.0, WINDOW_RANGE_PX.1);
    layers
        .iter()
        .flat_map(|face| face.measure(sigma, stride))
        .collect()
}

/// One face of an image, cropped to its bounding box: its mask, the smoothed luma on it and
/// its gradient. Off the face every weight is 0, so the crop changes nothing.
struct Face {
    /// The crop's top-left pixel in the image.
    x0: usize,
    y0: usize,
    /// The crop's size.
    w: usize,
    h: usize,
    /// 1 on the face (where the gradient is defined), else 0.
    mask: Vec<f64>,
    smooth: Vec<f64>,
    gx: Vec<f64>,
    gy: Vec<f64>,
}

impl Face {
    /// Face `face` of `faces`: the luma smoothed over it, `N / D` with N = G * (m L) and
    /// D = G * m, and its exact gradient `(∇N D − N ∇D) / D²` from Gaussian-derivative
    /// kernels.
    fn new(luma: &[f64], faces: &[u8], face: u8, image_w: usize, image_h: usize) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (image_w, image_h, 0, 0);
        for (i, _) in faces.iter().enumerate().filter(|(_, f)| **f == face) {
            let (x, y) = (i % image_w, i / image_w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
        }
        let (w, h) = (x1.saturating_sub(x0), y1.saturating_sub(y0));
        let at = |i: usize| (y0 + i / w.max(1)) * image_w + x0 + i % w.max(1);
        let on: Vec<f64> = (0..w * h)
            .map(|i| f64::from(u8::from(faces[at(i)] == face)))
            .collect();
        let weighted: Vec<f64> = (0..w * h).map(|i| luma[at(i)] * on[i]).collect();
        let blur = |v: &[f64], dx: bool, dy: bool| separable(v, w, h, SMOOTHING_PX, dx, dy);
        let (n, nx, ny) = (
            blur(&weighted, false, false),
            blur(&weighted, true, false),
            blur(&weighted, false, true),
        );
        let (d, dx, dy) = (
            blur(&on, false, false),
            blur(&on, true, false),
            blur(&on, false, true),
        );
        let mut face = Self {
            x0,
            y0,
            w,
            h,
            mask: vec![0.0; w * h],
            smooth: vec![0.0; w * h],
            gx: vec![0.0; w * h],
            gy: vec![0.0; w * h],
        };
        for i in 0..w * h {
            if on[i] > 0.0 && d[i] > 1e-6 {
                face.smooth[i] = n[i] / d[i];
                face.gx[i] = (nx[i] * d[i] - n[i] * dx[i]) / (d[i] * d[i]);
                face.gy[i] = (ny[i] * d[i] - n[i] * dy[i]) / (d[i] * d[i]);
                face.mask[i] = 1.0;
            }
        }
        face
    }

    /// Averages of `f(i)` over the face with a window of σ `sigma`, and the share of each
    /// window on the face.
    fn averages(&self, sigma: f64, f: &[&dyn Fn(usize) -> f64]) -> (Vec<Vec<f64>>, Vec<f64>) {
        let inside = box_gaussian(&self.mask, self.w, self.h, sigma);
        let averages = f
            .iter()
            .map(|f| {
                let values: Vec<f64> = (0..self.w * self.h).map(|i| self.mask[i] * f(i)).collect();
                box_gaussian(&values, self.w, self.h, sigma)
                    .iter()
                    .zip(&inside)
                    .map(|(v, d)| if *d > 1e-9 { v / d } else { 0.0 })
                    .collect()
            })
            .collect();
        (averages, inside)
    }

    /// The pixels of the image's grid (every `stride` from `stride / 2`) on the face, as
    /// indices into the crop.
    fn grid(&self, stride: usize) -> impl Iterator<Item = usize> + '_ {
        // The first grid coordinate at or after `start`.
        let first = move |start: usize| {
            let offset = stride / 2;
            if start <= offset {
                offset - start
            } else {
                (start - offset).div_ceil(stride) * stride + offset - start
            }
        };
        (first(self.y0)..self.h)
            .step_by(stride)
            .flat_map(move |y| {
                (first(self.x0)..self.w)
                    .step_by(stride)
                    .map(move |x| y * self.w + x)
            })
            .filter(|&i| self.mask[i] > 0.0)
    }

    /// Per grid pixel whose window of σ `sigma` lies on the face: its variance and its
    /// frequency (cycles per pixel), where the texture has contrast.
    fn spacing(&self, sigma: f64, stride: usize) -> Vec<(usize, f64)> {
        let (s, gx, gy) = (&self.smooth, &self.gx, &self.gy);
        let (a, inside) = self.averages(
            sigma,
            &[&|i| s[i], &|i| s[i] * s[i], &|i| {
                gx[i] * gx[i] + gy[i] * gy[i]
            }],
        );
        let kept: Vec<(usize, f64, f64)> = self
            .grid(stride)
            .filter(|&i| inside[i] >= MIN_INSIDE)
            .map(|i| (i, (a[1][i] - a[0][i] * a[0][i]).max(0.0), a[2][i]))
            .collect();
        let mut variances: Vec<f64> = kept.iter().map(|k| k.1).collect();
        variances.sort_by(f64::total_cmp);
        let Some(&typical) = variances.get(variances.len() / 2) else {
            return Vec::new();
        };
        kept.into_iter()
            .filter(|(_, variance, _)| *variance > MIN_CONTRAST * typical)
            .filter_map(|(i, variance, energy)| {
                // A sinusoid's mean squared gradient over its variance is (2π f)².
                let f = (energy / variance).sqrt() / std::f64::consts::TAU;
                (f > 0.0 && f < MAX_FREQUENCY).then_some((i, f))
            })
            .collect()
    }

    /// The frequencies of the face's grid with a window of σ `sigma`.
    fn frequencies(&self, sigma: f64, stride: usize) -> Vec<f64> {
        self.spacing(sigma, stride)
            .into_iter()
            .map(|(_, f)| f)
            .collect()
    }

    /// The field on the face's grid: directions with the direction's window, frequencies
    /// with a window of σ `sigma` where it fits.
    fn measure(&self, sigma: f64, stride: usize) -> Vec<Measured> {
        let (gx, gy) = (&self.gx, &self.gy);
        let (j, inside) = self.averages(
            DIRECTION_WINDOW_PX,
            &[&|i| gx[i] * gx[i], &|i| gx[i] * gy[i], &|i| gy[i] * gy[i]],
        );
        let spacing: std::collections::HashMap<usize, f64> =
            self.spacing(sigma, stride).into_iter().collect();
        // Directions only where the texture has contrast: the gradient energy at least
        // MIN_CONTRAST of the face's median.
        let energies: Vec<f64> = self.grid(stride).map(|i| j[0][i] + j[2][i]).collect();
        let mut sorted = energies.clone();
        sorted.sort_by(f64::total_cmp);
        let Some(&typical) = sorted.get(sorted.len() / 2) else {
            return Vec::new();
        };
        self.grid(stride)
            .filter(|&i| inside[i] >= MIN_INSIDE)
            .filter_map(|i| {
                let (a, b, c) = (j[0][i], j[1][i], j[2][i]);
                let trace = a + c;
                let split = ((a - c).powi(2) + 4.0 * b * b).sqrt();
                if trace <= MIN_CONTRAST * typical || (split / trace).powi(2) < MIN_COHERENCE {
                    return None;
                }
                // The leading eigenvector's angle: across the veins.
                let across = 0.5 * (2.0 * b).atan2(a - c);
                Some(Measured {
                    pixel: DVec2::new(
                        (self.x0 + i % self.w) as f64 + 0.5,
                        (self.y0 + i / self.w) as f64 + 0.5,
                    ),
                    direction: DVec2::new(-across.sin(), across.cos()),
                    frequency: spacing.get(&i).copied(),
                })
            })
            .collect()
    }
}

/// The face of a cube a unit normal points through (0–5: −x, +x, −y, +y, −z, +z).
fn cube_face(n: glam::DVec3) -> usize {
    let a = n.abs();
    if a.x >= a.y && a.x >= a.z {
        usize::from(n.x > 0.0)
    } else if a.y >= a.z {
        2 + usize::from(n.y > 0.0)
    } else {
        4 + usize::from(n.z > 0.0)
    }
}

/// A Gaussian blur of σ `sigma` pixels by three box blurs (running sums: the time does not
/// grow with σ), zero outside the image: three passes along the rows, then along the
/// columns of the transposed image (box passes commute).
fn box_gaussian(values: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    // Three boxes of width 2r + 1 have variance 3 ((2r + 1)² − 1) / 12 = r (r + 1) = σ².
    let r = ((((4.0 * sigma * sigma + 1.0).sqrt() - 1.0) / 2.0).round() as usize).max(1);
    let mut rows = values.to_vec();
    box_rows(&mut rows, w, r);
    let mut columns = transpose(&rows, w, h);
    box_rows(&mut columns, h, r);
    transpose(&columns, h, w)
}

/// Three passes of the mean over a window of 2r + 1 pixels along every row of `width`
/// pixels, in place, zero outside.
fn box_rows(values: &mut [f64], width: usize, r: usize) {
    let norm = 1.0 / (2 * r + 1) as f64;
    values
        .par_chunks_mut(width.max(1))
        .for_each_init(Vec::new, |prefix, row| {
            for _ in 0..3 {
                // Prefix sums, so each mean is one difference.
                prefix.clear();
                prefix.push(0.0);
                let mut sum = 0.0;
                for v in row.iter() {
                    sum += *v;
                    prefix.push(sum);
                }
                let n = row.len();
                for (k, v) in row.iter_mut().enumerate() {
                    *v = (prefix[(k + r + 1).min(n)] - prefix[k.saturating_sub(r)]) * norm;
                }
            }
        });
}

/// The `h × w` transpose of a row-major `w × h` image.
fn transpose(values: &[f64], w: usize, h: usize) -> Vec<f64> {
    let mut out = vec![0.0; w * h];
    out.par_chunks_mut(h.max(1))
        .enumerate()
        .for_each(|(x, column)| {
            for (y, v) in column.iter_mut().enumerate() {
                *v = values[y * w + x];
            }
        });
    out
}

/// A separable Gaussian blur of σ `sigma` pixels, zero outside the image, truncated at 3σ:
/// with `dx` (`dy`) the kernel along x (y) is the Gaussian's derivative, per pixel.
fn separable(values: &[f64], w: usize, h: usize, sigma: f64, dx: bool, dy: bool) -> Vec<f64> {
    let radius = (3.0 * sigma).ceil() as isize;
    let gauss: Vec<f64> = (-radius..=radius)
        .map(|k| (-(k as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = gauss.iter().sum();
    let smooth: Vec<f64> = gauss.iter().map(|g| g / total).collect();
    // d/dk of the normalised Gaussian at k, convolved: −(k / σ²) g(k).
    let derivative: Vec<f64> = (-radius..=radius)
        .zip(&smooth)
        .map(|(k, g)| -(k as f64) / (sigma * sigma) * g)
        .collect();
    let pass = |input: &[f64], along_rows: bool, kernel: &[f64]| -> Vec<f64> {
        let (n, m) = if along_rows { (h, w) } else { (w, h) };
        let lines: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|line| {
                let at = |k: usize| {
                    if along_rows {
                        input[line * w + k]
                    } else {
                        input[k * w + line]
                    }
                };
                (0..m as isize)
                    .map(|k| {
                        // Convolution: out(k) = Σ_t kernel(t) in(k − t).
                        kernel
                            .iter()
                            .enumerate()
                            .map(|(t, g)| {
                                let j = k - (t as isize - radius);
                                if (0..m as isize).contains(&j) {
                                    g * at(j as usize)
                                } else {
                                    0.0
                                }
                            })
                            .sum()
                    })
                    .collect()
            })
            .collect();
        let mut out = vec![0.0; w * h];
        for (line, values) in lines.into_iter().enumerate() {
            for (k, v) in values.into_iter().enumerate() {
                if along_rows {
                    out[line * w + k] = v;
                } else {
                    out[k * w + line] = v;
                }
            }
        }
        out
    };
    let rows = pass(values, true, if dx { &derivative } else { &smooth });
    pass(&rows, false, if dy { &derivative } else { &smooth })
}

/// The field with no face over-represented: samples binned by their surface normal on the
/// faces of a cube, every bin thinned (evenly in order) to the median bin's count.
fn even_faces(field: PhotoField) -> PhotoField {
    let bin = |s: &Sample| {
        let n = s.normal;
        let a = n.abs();
        let face = cube_face(n);
        let (u, v) = match face / 2 {
            0 => (n.y / a.x, n.z / a.x),
            1 => (n.x / a.y, n.z / a.y),
            _ => (n.x / a.z, n.y / a.z),
        };
        let cell = |t: f64| (((t + 1.0) * 0.5 * NORMAL_BINS as f64) as usize).min(NORMAL_BINS - 1);
        (face * NORMAL_BINS + cell(u)) * NORMAL_BINS + cell(v)
    };
    let bins: Vec<usize> = field.samples.iter().map(bin).collect();
    let mut counts = vec![0usize; 6 * NORMAL_BINS * NORMAL_BINS];
    for &b in &bins {
        counts[b] += 1;
    }
    let mut filled: Vec<usize> = counts.iter().copied().filter(|&c| c > 0).collect();
    filled.sort_unstable();
    let Some(&cap) = filled.get(filled.len() / 2) else {
        return field;
    };
    let mut seen = vec![0usize; counts.len()];
    let mut out = PhotoField {
        stride_px: field.stride_px,
        ..PhotoField::default()
    };
    for ((sample, frequency), b) in field.samples.into_iter().zip(field.frequencies).zip(bins) {
        // Keep the k-th of a bin of n when it starts a new share of cap/n.
        let k = seen[b];
        seen[b] += 1;
        if (k * cap) / counts[b] != ((k + 1) * cap) / counts[b] {
            out.samples.push(sample);
            out.frequencies.push(frequency);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sinusoid of `period` pixels across `angle`, on a disc of radius `r` pixels.
    fn pattern(w: usize, h: usize, period: f64, angle: f64, r: f64) -> (Vec<f64>, Vec<u8>) {
        let (c, s) = (angle.cos(), angle.sin());
        let mut luma = vec![0.0; w * h];
        let mut mask = vec![0; w * h];
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let u = (px * c + py * s) / period;
                luma[y * w + x] = 0.3 + 0.2 * (std::f64::consts::TAU * u).sin();
                let (dx, dy) = (px - w as f64 / 2.0, py - h as f64 / 2.0);
                mask[y * w + x] = u8::from(dx * dx + dy * dy < r * r);
            }
        }
        (luma, mask)
    }

    #[test]
    fn a_sinusoid_gives_its_direction_and_period() {
        for (period, degrees) in [(12.0, 0.0), (20.0, 30.0), (35.0, 100.0), (50.0, -60.0)] {
            let angle = f64::to_radians(degrees);
            let (luma, mask) = pattern(320, 320, period, angle, 150.0);
            let field = measure_image(&luma, &mask, 320, 320, 8);
            assert!(field.len() > 100, "{period} {degrees}: {}", field.len());
            // The veins run perpendicular to the direction the phase grows in.
            let vein = DVec2::new(-angle.sin(), angle.cos());
            let mut offs = Vec::new();
            let mut errors = Vec::new();
            for m in &field {
                offs.push(m.direction.dot(vein).abs().min(1.0).acos().to_degrees());
                if let Some(f) = m.frequency {
                    errors.push((f * period - 1.0).abs());
                }
            }
            assert!(errors.len() > 50, "{period} {degrees}: {}", errors.len());
            offs.sort_by(f64::total_cmp);
            errors.sort_by(f64::total_cmp);
            let (off, error) = (offs[offs.len() / 2], errors[errors.len() / 2]);
            let (worst_off, worst_error) = (offs[offs.len() - 1], errors[errors.len() - 1]);
            assert!(
                off < 0.05 && error < 0.01,
                "{period} {degrees}: {off}° {error}"
            );
            // Windows the object's edge cuts lean a little; none far.
            assert!(
                worst_off < 3.0 && worst_error < 0.05,
                "{period} {degrees}: {worst_off}° {worst_error}"
            );
        }
    }

    #[test]
    fn the_background_and_flat_regions_give_nothing() {
        let (luma, mask) = pattern(200, 200, 16.0, 0.4, 60.0);
        for m in measure_image(&luma, &mask, 200, 200, 4) {
            let d = m.pixel - DVec2::splat(100.0);
            assert!(d.length() < 60.0, "{:?}", m.pixel);
        }
        let flat = vec![0.5; 200 * 200];
        assert!(measure_image(&flat, &mask, 200, 200, 4).is_empty());
        let nothing = vec![0; 200 * 200];
        assert!(measure_image(&luma, &nothing, 200, 200, 4).is_empty());
    }
}
