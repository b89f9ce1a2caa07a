//! Verification (`tcf verify`, SPEC §6): a control set put back on the object. Every
//! camera of the dataset renders the set with the effects the project says the
//! photographs have (shading, shadows, bump, antialiasing, blur, vignetting, exposure;
//! sensor noise, being random, is left out), and the render is compared with the
//! photograph on the object: CIE76 ΔE, PSNR and SSIM. The strokes are measured as the
//! fit measures them: the angle of each direction sample to the set's vein direction,
//! each vertex's distance from its vein, and the strokes the set does not explain. With
//! a `truth.json`, the set is compared with the truth point by point.

pub mod alignment;
pub mod image_metrics;
pub mod report;
pub mod svg;
pub mod truth;

use std::path::Path;
use std::time::Instant;

use glam::DVec2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::colour::linear_to_srgb8;
use crate::dataset::Dataset;
use crate::error::Result;
use crate::fit::lm::Termination;
use crate::fit::summary::LeftOutSummary;
use crate::fit::verdict::Verdict;
use crate::fit::{Spread, StageSummary, Unobservable, measure_strokes};
use crate::io::image::{Format, encode_rgb8, write_rgb8_png};
use crate::project::FitField;
use crate::render::camera_effects::{self, CameraEffects};
use crate::render::{Effects, Renderer};
use crate::tcf::{ControlSet, Tcf};

use alignment::{Alignment, AlignmentOverall};
use image_metrics::{ColourComparison, ColourMetrics, compare, object_mask};
use svg::Histogram;
use truth::TruthComparison;

/// The metrics.json format version.
pub const METRICS_VERSION: u32 = 1;

/// Edges of the direction-residual histograms, degrees (doubling: the residuals of a good
/// fit are a fraction of a degree, a wrong stroke's tens of degrees).
pub const DIRECTION_EDGES_DEG: [f64; 11] =
    [0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 90.0];

/// The longest side of the report's images, pixels; larger photographs are shrunk by a
/// whole factor (box filter) for the page, never for the measurements.
pub const DISPLAY_SIZE_PX: u32 = 960;

/// JPEG quality of the report's images.
const DISPLAY_JPEG_QUALITY: u8 = 90;

/// Fitted vein directions are drawn about every this many pixels along a stroke.
const TICK_SPACING_PX: f64 = 14.0;

/// Direction residuals of a set of samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DirectionMetrics {
    /// Samples with a model direction.
    pub samples: usize,
    /// Median angle, degrees.
    pub median_deg: Option<f64>,
    /// 95th percentile, degrees.
    pub p95_deg: Option<f64>,
    /// Histogram over [`DIRECTION_EDGES_DEG`].
    pub histogram: Histogram,
}

impl DirectionMetrics {
    fn of(angles: &[f64]) -> Self {
        let spread = Spread::of(angles);
        Self {
            samples: spread.count,
            median_deg: spread.median,
            p95_deg: spread.p95,
            histogram: Histogram::of(angles.iter().copied(), &DIRECTION_EDGES_DEG),
        }
    }
}

/// One photograph's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhotoMetrics {
    /// The image NAME of images.txt.
    pub name: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Render against photograph on the object.
    pub colour: ColourMetrics,
    /// Stroke direction residuals.
    pub directions: DirectionMetrics,
    /// Distances of stroke vertices from their vein, pixels.
    pub level_px: Spread,
    /// Vein strokes in the annotation file.
    pub strokes: usize,
    /// Strokes (indices among the file's vein strokes) the set does not explain.
    pub unexplained_strokes: Vec<usize>,
    /// The render's object against the photograph's mask, where it has one.
    #[serde(default)]
    pub alignment: Option<Alignment>,
    /// Time to render the photograph, seconds.
    pub render_seconds: f64,
}

/// The figures over every photograph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Overall {
    /// Photographs.
    pub photos: usize,
    /// Render against photograph, every object pixel of every photograph pooled.
    pub colour: ColourMetrics,
    /// Every direction sample.
    pub directions: DirectionMetrics,
    /// Every level sample, pixels.
    pub level_px: Spread,
    /// Vein strokes.
    pub strokes: usize,
    /// Strokes the set does not explain.
    pub unexplained_strokes: usize,
    /// The renders' objects against the photographs' masks, where any has one.
    #[serde(default)]
    pub alignment: Option<AlignmentOverall>,
}

/// What the fit that made the set reported (from its summary.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitRecord {
    /// Whether every stage converged.
    pub converged: bool,
    /// Why the last iterative stage stopped.
    pub termination: Option<Termination>,
    /// Whether the fitted set explains its data (`null` for a summary written before the
    /// verdict was).
    #[serde(default)]
    pub verdict: Option<Verdict>,
    /// The stages, with their cost per iteration.
    pub stages: Vec<StageSummary>,
    /// Total wall time, seconds.
    pub seconds: f64,
}

/// Wall times of the verification, seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// Rendering every photograph.
    pub render_seconds: f64,
    /// Measuring the strokes.
    pub strokes_seconds: f64,
    /// The whole verification.
    pub total_seconds: f64,
}

/// `metrics.json`: every figure of the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Format version.
    pub version: u32,
    /// The dataset folder.
    pub dataset: String,
    /// The control set verified.
    pub controls: String,
    /// Over every photograph.
    pub overall: Overall,
    /// Per photograph, in images.txt order.
    pub photos: Vec<PhotoMetrics>,
    /// The set verified, with its uncertainties.
    pub control_set: ControlSet,
    /// The fitted parameters whose uncertainty is `null`: the data did not determine them.
    pub unobservable: Vec<Unobservable>,
    /// Against the dataset's truth.json, where it has one with as many points.
    pub against_truth: Option<TruthComparison>,
    /// What the dataset holds that the verification did not use.
    #[serde(default)]
    pub left_out: LeftOutSummary,
    /// The fit that made the set, where its summary is known.
    pub fit: Option<FitRecord>,
    /// Wall times.
    pub timings: Timings,
}

/// What the report shows of one photograph beyond its figures.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoView {
    /// Size of the display images, pixels.
    pub display_width: u32,
    /// Height of the display images, pixels.
    pub display_height: u32,
    /// The photograph, JPEG.
    pub photograph_jpeg: Vec<u8>,
    /// The render, JPEG.
    pub render_jpeg: Vec<u8>,
    /// The ΔE map (see [`difference_colour`]), JPEG.
    pub difference_jpeg: Vec<u8>,
    /// The vein strokes, photograph pixels.
    pub strokes: Vec<Vec<DVec2>>,
    /// The set's vein direction at points along the strokes: (pixel, unit direction).
    pub fitted_directions: Vec<(DVec2, DVec2)>,
    /// Where the photograph has a mask: the photograph with the outline of the render's
    /// object and of its mask, JPEG.
    pub alignment_jpeg: Option<Vec<u8>>,
}

/// A finished verification.
pub struct Verification {
    /// The figures.
    pub metrics: Metrics,
    /// Per photograph, what the report draws.
    pub views: Vec<PhotoView>,
}

/// The colour of ΔE `value` in the difference maps: black at 0 through purple (2.3, about
/// the smallest difference seen) and orange (10) to pale yellow at 20 and above.
pub fn difference_colour(value: f64) -> [u8; 3] {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [0.0, 0.0, 0.0]),
        (2.3, [80.0, 20.0, 120.0]),
        (5.0, [190.0, 40.0, 90.0]),
        (10.0, [245.0, 130.0, 30.0]),
        (20.0, [252.0, 250.0, 180.0]),
    ];
    if value.is_nan() {
        return [96, 96, 96];
    }
    let v = value.clamp(0.0, STOPS[4].0);
    let k = STOPS
        .partition_point(|s| s.0 <= v)
        .clamp(1, STOPS.len() - 1);
    let ((a, ca), (b, cb)) = (STOPS[k - 1], STOPS[k]);
    let t = ((v - a) / (b - a)).clamp(0.0, 1.0);
    [0, 1, 2].map(|c| (ca[c] + (cb[c] - ca[c]) * t).round() as u8)
}

/// Shrinks 8-bit RGB by a whole factor with a box filter.
fn shrink(samples: &[u8], width: u32, height: u32, factor: u32) -> (Vec<u8>, u32, u32) {
    if factor <= 1 {
        return (samples.to_vec(), width, height);
    }
    let (w, h) = (width / factor, height / factor);
    let mut out = Vec::with_capacity(3 * (w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..factor {
                    for dx in 0..factor {
                        let i = ((y * factor + dy) * width + x * factor + dx) as usize;
                        sum += u32::from(samples[3 * i + c]);
                    }
                }
                out.push(((sum + factor * factor / 2) / (factor * factor)) as u8);
            }
        }
    }
    (out, w.max(1), h.max(1))
}

/// Colour of the render's object outline in the report.
const RENDER_OUTLINE: [u8; 3] = [0, 229, 255];

/// Colour of the photograph's mask outline in the report.
const MASK_OUTLINE: [u8; 3] = [255, 40, 200];

/// The photograph (8-bit RGB, `width` × `height`) shrunk by `factor` as the report shows
/// it, with the outline of the render's object `render` and of the photograph's mask `mask`
/// drawn over it, one display pixel wide.
fn outlined(
    samples: &[u8],
    width: u32,
    height: u32,
    factor: u32,
    render: &[bool],
    mask: &[bool],
) -> Vec<u8> {
    let (mut out, dw, dh) = shrink(samples, width, height, factor);
    let (w, h) = (width as usize, height as usize);
    for (outline, colour) in [
        (alignment::outline(mask, w, h), MASK_OUTLINE),
        (alignment::outline(render, w, h), RENDER_OUTLINE),
    ] {
        for (i, _) in outline.iter().enumerate().filter(|(_, on)| **on) {
            let (x, y) = ((i % w) as u32 / factor, (i / w) as u32 / factor);
            if x < dw && y < dh {
                let d = 3 * (y * dw + x) as usize;
                out[d..d + 3].copy_from_slice(&colour);
            }
        }
    }
    out
}

/// The fitted parameters of `set` whose uncertainty is `null`.
pub fn unobservable_of(set: &ControlSet) -> Vec<Unobservable> {
    let mut out = Vec::new();
    for (j, point) in set.control_points.iter().enumerate() {
        let Some(u) = &point.uncertainty else {
            continue;
        };
        let triples = [
            (FitField::Position, u.position),
            (FitField::Rotation, u.rotation),
            (FitField::Scale, u.scale),
            (FitField::Offset, u.offset),
            (FitField::Colour1, u.colour1),
            (FitField::Colour2, u.colour2),
        ];
        for (field, values) in triples {
            for (component, v) in values.iter().flatten().enumerate() {
                if v.is_none() {
                    out.push(Unobservable {
                        control_point: j,
                        field,
                        component,
                    });
                }
            }
        }
        if u.turbulence == Some(None) {
            out.push(Unobservable {
                control_point: j,
                field: FitField::Turbulence,
                component: 0,
            });
        }
    }
    out
}

/// Verifies `set` (read from `controls_path`) on `dataset`; `fit` is the summary of the fit
/// that made it, if known. With `renders_dir`, each render is also written there at full
/// size as `<image name stem>.png`. `on_row` is told of every rendered row.
pub fn verify(
    dataset: &Dataset,
    set: &ControlSet,
    controls_path: &Path,
    fit: Option<FitRecord>,
    renders_dir: Option<&Path>,
    on_row: impl Fn() + Sync,
) -> Result<Verification> {
    let clock = Instant::now();
    let project = &dataset.project;
    let tcf = Tcf::new(set, project.pattern);
    let effects = Effects::from_photos(&project.photos);
    let renderer = Renderer::new(&dataset.mesh, &dataset.bvh, &tcf, &effects);
    let lens = CameraEffects {
        shot_noise_photons: 0.0,
        noise_sigma: 0.0,
        ..CameraEffects::from_photos(&project.photos)
    };

    let strokes_clock = Instant::now();
    let measured = measure_strokes(dataset, set);
    let strokes_seconds = strokes_clock.elapsed().as_secs_f64();

    let mut pooled = ColourComparison::default();
    let mut photos = Vec::new();
    let mut views = Vec::new();
    let mut render_seconds = 0.0;
    for (index, photo) in dataset.photos.iter().enumerate() {
        let image = photo.read_image()?;
        let camera = &photo.camera;
        let (w, h) = (image.width, image.height);
        let render_clock = Instant::now();
        let (mut linear, hit) = renderer.render_with_coverage(camera, &on_row);
        camera_effects::apply(
            &mut linear,
            w as usize,
            h as usize,
            (camera.intrinsics.cx, camera.intrinsics.cy),
            &lens,
            0,
            index as u64,
        );
        let seconds = render_clock.elapsed().as_secs_f64();
        render_seconds += seconds;
        let render: Vec<u8> = linear
            .par_iter()
            .flat_map_iter(|c| c.map(linear_to_srgb8))
            .collect();
        if let Some(dir) = renders_dir {
            let stem = Path::new(&photo.name)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| format!("photo{index}"));
            write_rgb8_png(&dir.join(format!("{stem}.png")), w, h, &render)?;
        }
        // The photograph's mask at every pixel centre, once: for the compared pixels and the
        // alignment alike.
        let photo_mask = alignment::photo_mask(photo);
        let mask = object_mask(&hit, w as usize, h as usize, |x, y| {
            photo_mask.as_ref().is_none_or(|m| m[y * w as usize + x])
        });
        let (comparison, delta_e) = compare(&image.srgb8, &render, w as usize, h as usize, &mask);
        let alignment = photo_mask
            .as_ref()
            .map(|m| alignment::measure(&hit, m, w as usize, h as usize));

        let (angles, distances, unexplained, fitted_directions) = match &measured {
            Some(m) => {
                let strokes = m.observations.strokes.iter().filter(|s| s.photo == index);
                let mut angles = Vec::new();
                let mut distances = Vec::new();
                let mut ticks = Vec::new();
                for s in strokes {
                    angles.extend(s.directions.clone().filter_map(|i| m.directions[i]));
                    distances.extend(s.levels.clone().filter_map(|i| m.levels[i]));
                    let spacing = m.observations.spacing_px.max(1e-3);
                    let every = (TICK_SPACING_PX / spacing).ceil().max(1.0) as usize;
                    ticks.extend(s.directions.clone().step_by(every).filter_map(|i| {
                        m.model_directions[i].map(|d| (m.observations.directions[i].pixel, d))
                    }));
                }
                (
                    angles,
                    distances,
                    m.photos[index].unexplained_strokes.clone(),
                    ticks,
                )
            }
            None => Default::default(),
        };

        let factor = w.max(h).div_ceil(DISPLAY_SIZE_PX).max(1);
        let difference: Vec<u8> = delta_e.iter().flat_map(|&v| difference_colour(v)).collect();
        let jpeg = |samples: &[u8]| {
            let (s, dw, dh) = shrink(samples, w, h, factor);
            encode_rgb8(Format::Jpeg, DISPLAY_JPEG_QUALITY, dw, dh, &s).map(|b| (b, dw, dh))
        };
        let (photograph_jpeg, display_width, display_height) = jpeg(&image.srgb8)?;
        let alignment_jpeg = photo_mask
            .as_ref()
            .map(|m| {
                let outlines = outlined(&image.srgb8, w, h, factor, &hit, m);
                encode_rgb8(
                    Format::Jpeg,
                    DISPLAY_JPEG_QUALITY,
                    display_width,
                    display_height,
                    &outlines,
                )
            })
            .transpose()?;
        views.push(PhotoView {
            display_width,
            display_height,
            photograph_jpeg,
            render_jpeg: jpeg(&render)?.0,
            difference_jpeg: jpeg(&difference)?.0,
            strokes: photo.strokes.clone(),
            fitted_directions,
            alignment_jpeg,
        });
        photos.push(PhotoMetrics {
            name: photo.name.clone(),
            width: w,
            height: h,
            colour: ColourMetrics::of(&comparison),
            directions: DirectionMetrics::of(&angles),
            level_px: Spread::of(&distances),
            strokes: photo.strokes.len(),
            unexplained_strokes: unexplained,
            alignment,
            render_seconds: seconds,
        });
        // Only the pooled sums are kept: the per-pixel map has been drawn.
        pooled.add(&comparison);
    }

    let all_angles: Vec<f64> = measured
        .as_ref()
        .map(|m| m.directions.iter().flatten().copied().collect())
        .unwrap_or_default();
    let all_distances: Vec<f64> = measured
        .as_ref()
        .map(|m| m.levels.iter().flatten().copied().collect())
        .unwrap_or_default();
    let overall = Overall {
        photos: photos.len(),
        colour: ColourMetrics::of(&pooled),
        directions: DirectionMetrics::of(&all_angles),
        level_px: Spread::of(&all_distances),
        strokes: photos.iter().map(|p| p.strokes).sum(),
        unexplained_strokes: photos.iter().map(|p| p.unexplained_strokes.len()).sum(),
        alignment: AlignmentOverall::of(
            photos
                .iter()
                .filter_map(|p| p.alignment.as_ref().map(|a| (p.name.as_str(), a))),
        ),
    };
    let against_truth = dataset
        .truth
        .as_ref()
        .and_then(|t| truth::compare(&t.control_points, &set.control_points));
    let metrics = Metrics {
        version: METRICS_VERSION,
        dataset: dataset.dir.display().to_string(),
        controls: controls_path.display().to_string(),
        overall,
        photos,
        unobservable: unobservable_of(set),
        control_set: set.clone(),
        against_truth,
        left_out: LeftOutSummary::of(dataset, measured.as_ref().map(|m| &m.observations)),
        fit,
        timings: Timings {
            render_seconds,
            strokes_seconds,
            total_seconds: clock.elapsed().as_secs_f64(),
        },
    };
    Ok(Verification { metrics, views })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn difference_colours_rise_from_black_and_mark_the_background() {
        assert_eq!(difference_colour(0.0), [0, 0, 0]);
        assert_eq!(difference_colour(2.3), [80, 20, 120]);
        assert_eq!(difference_colour(1e9), [252, 250, 180]);
        assert_eq!(difference_colour(f64::NAN), [96, 96, 96]);
        let brightness = |v: f64| {
            difference_colour(v)
                .iter()
                .map(|&c| u32::from(c))
                .sum::<u32>()
        };
        assert!(
            (1..40).all(|i| brightness(f64::from(i) * 0.5) >= brightness(f64::from(i - 1) * 0.5))
        );
    }

    #[test]
    fn shrinking_averages_whole_blocks() {
        let samples: Vec<u8> = (0..4 * 2).flat_map(|i| [i as u8 * 10, 0, 255]).collect();
        let (s, w, h) = shrink(&samples, 4, 2, 2);
        assert_eq!((w, h), (2, 1));
        // Block 0 holds pixels 0, 1, 4, 5: mean 25.
        assert_eq!(&s[..3], &[25, 0, 255]);
        assert_eq!(shrink(&samples, 4, 2, 1).0, samples);
    }
}
