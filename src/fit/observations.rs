//! Observations from annotated strokes, tied to the surface.
//!
//! Each stroke gives two kinds of samples, both back-projected through the camera (lens
//! distortion removed) to the first mesh hit:
//! - **direction samples** every `sample_spacing_px` along its length, each with the
//!   direction of the stroke segment it lies on;
//! - **level samples** at the vertices the person placed, which all lie on one vein.
//!
//! Samples that miss the mesh, fall outside the photograph's mask or see the surface more
//! obliquely than `max_view_angle_deg` are dropped and counted. The weights of every
//! control point and their gradients are computed once per sample: positions are fixed
//! while the attributes are fitted.

use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

use crate::dataset::Dataset;
use crate::geometry::camera::PosedCamera;
use crate::observe::{back_project, image_rows};

use super::tracings::{Tracing, tracings};
use super::weights::{WeightTable, Weighting};

/// One sample on the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Photograph index.
    pub photo: usize,
    /// Stroke index over the whole dataset.
    pub stroke: usize,
    /// The pixel, COLMAP convention.
    pub pixel: DVec2,
    /// Surface point, world frame, mesh units.
    pub position: DVec3,
    /// Unit shading normal (the smooth surface the mesh approximates, interpolated from
    /// its vertex normals), facing the camera. Strokes drawn a few pixels apart follow
    /// that surface, not the kinks between facets.
    pub normal: DVec3,
    /// `∂pixel/∂world`: rows are the world gradients of pixel x and y.
    pub pixel_rows: [DVec3; 2],
    /// The image gradient of a world gradient g is `(rows[0]·g, rows[1]·g)`, per pixel
    /// (the quantity sliding over the surface as the pixel moves).
    pub image_gradient_rows: [DVec3; 2],
    /// Unit stroke direction in the image (direction samples).
    pub tangent: DVec2,
    /// |cos| of the angle between the view ray and the normal.
    pub view_cosine: f64,
}

impl Sample {
    /// The image direction of a world vector lying in the tangent plane.
    pub fn image_vector(&self, v: DVec3) -> DVec2 {
        DVec2::new(self.pixel_rows[0].dot(v), self.pixel_rows[1].dot(v))
    }

    /// The tangent-plane vector whose image is `t` (the stroke direction carried back
    /// onto the surface): `T (J T)⁻¹ t`, T a tangent basis, unnormalised.
    pub fn surface_vector(&self, t: DVec2) -> DVec3 {
        let t1 = self.normal.any_orthonormal_vector();
        let t2 = self.normal.cross(t1);
        let (a, b) = (self.pixel_rows[0].dot(t1), self.pixel_rows[0].dot(t2));
        let (c, d) = (self.pixel_rows[1].dot(t1), self.pixel_rows[1].dot(t2));
        let det = a * d - b * c;
        let alpha = (d * t.x - b * t.y) / det;
        let beta = (-c * t.x + a * t.y) / det;
        t1 * alpha + t2 * beta
    }
}

/// Where the samples of a stroke are.
#[derive(Debug, Clone, PartialEq)]
pub struct StrokeSamples {
    /// Photograph index.
    pub photo: usize,
    /// Index of the stroke in its photograph's file.
    pub index: usize,
    /// The other strokes of that file tracing the same vein, merged into this one
    /// ([`super::tracings`]).
    pub merged: Vec<usize>,
    /// Range in [`Observations::levels`].
    pub levels: std::ops::Range<usize>,
    /// Range in [`Observations::directions`].
    pub directions: std::ops::Range<usize>,
}

/// Why samples were left out.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Dropped {
    /// The ray missed the mesh.
    pub missed_mesh: usize,
    /// Outside the photograph's mask.
    pub outside_mask: usize,
    /// Seen too obliquely.
    pub grazing: usize,
    /// Strokes left with fewer than two level samples (their level samples dropped).
    pub short_strokes: usize,
}

/// Every sample of a dataset, with the weights of each control point.
#[derive(Debug, Clone)]
pub struct Observations {
    /// Direction samples.
    pub directions: Vec<Sample>,
    /// Level samples (stroke vertices).
    pub levels: Vec<Sample>,
    /// Per stroke, its samples.
    pub strokes: Vec<StrokeSamples>,
    /// Control points.
    pub control_points: usize,
    /// The control points' weights (and gradients) at each direction sample.
    pub direction_weights: WeightTable,
    /// The control points' weights (and gradients) at each level sample.
    pub level_weights: WeightTable,
    /// What was left out.
    pub dropped: Dropped,
    /// Spacing of the direction samples along each stroke, pixels.
    pub spacing_px: f64,
    /// Every this many of a stroke's vertices is a level sample (and its last).
    pub level_stride: usize,
    /// The strokes every sample of which lies outside their photograph's mask: (photograph
    /// index, stroke index in its file), each merged stroke named.
    pub outside_mask_strokes: Vec<(usize, usize)>,
}

/// How samples are taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplingSettings {
    /// Spacing of direction samples along a stroke, pixels.
    pub spacing_px: f64,
    /// Every this many vertices of a stroke is a level sample (and its last), ≥ 1.
    pub level_stride: usize,
    /// Largest angle between view ray and normal, degrees.
    pub max_view_angle_deg: f64,
}

impl SamplingSettings {
    /// The project's sampling for `dataset` (its strokes merged where they trace the same
    /// vein): direction samples every
    /// `solver.sample_spacing_px`, widened for every stroke alike where the strokes' total
    /// length would give more than `solver.max_direction_samples` of them; level samples
    /// at every vertex, or every k-th where the vertices are more than
    /// `solver.max_level_samples`.
    pub fn of_dataset(dataset: &Dataset) -> Self {
        let solver = &dataset.project.solver;
        let veins = traced_veins(dataset);
        let length: f64 = veins
            .iter()
            .flat_map(|(_, vein)| vein.points.windows(2))
            .map(|chord| chord[0].distance(chord[1]))
            .sum();
        let budget = f64::from(solver.max_direction_samples);
        let spacing_px = if budget > 0.0 {
            solver.sample_spacing_px.max(length / budget)
        } else {
            solver.sample_spacing_px
        };
        let lengths: Vec<usize> = veins.iter().map(|(_, vein)| vein.points.len()).collect();
        let level_stride = level_stride(&lengths, solver.max_level_samples as usize);
        Self {
            spacing_px,
            level_stride,
            max_view_angle_deg: solver.max_view_angle_deg,
        }
    }
}

/// Every photograph's veins as its strokes trace them (`solver.same_vein_px`): (photograph
/// index, vein), photograph by photograph.
fn traced_veins(dataset: &Dataset) -> Vec<(usize, Tracing)> {
    let tolerance = dataset.project.solver.same_vein_px;
    dataset
        .photos
        .par_iter()
        .enumerate()
        .map(|(p, photo)| {
            tracings(&photo.strokes, tolerance)
                .into_iter()
                .map(|vein| (p, vein))
                .collect::<Vec<_>>()
        })
        .flatten()
        .collect()
}

/// The smallest stride at which strokes of `lengths` vertices give at most `budget` level
/// samples (0: no budget, every vertex), or the longest stroke's length where even two a
/// stroke are more.
fn level_stride(lengths: &[usize], budget: usize) -> usize {
    let longest = lengths.iter().copied().max().unwrap_or(1).max(1);
    let kept = |stride: usize| -> usize {
        lengths
            .iter()
            .map(|&n| (0..n).filter(|&k| is_level_vertex(k, n, stride)).count())
            .sum()
    };
    if budget == 0 || kept(1) <= budget {
        return 1;
    }
    // Fewer are kept as the stride grows: bisect for the first that fits.
    let (mut fits, mut over) = (longest, 1);
    if kept(fits) > budget {
        return longest;
    }
    while fits - over > 1 {
        let mid = (fits + over) / 2;
        if kept(mid) <= budget {
            fits = mid;
        } else {
            over = mid;
        }
    }
    fits
}

/// Whether vertex `k` of a stroke of `n` is a level sample at `stride`: every stride-th
/// from the first, and the last (`⌈(n − 1) / stride⌉ + 1` of them, fewer as the stride
/// grows).
fn is_level_vertex(k: usize, n: usize, stride: usize) -> bool {
    k.is_multiple_of(stride) || k + 1 == n
}

enum Outcome {
    Kept(Sample),
    Missed,
    OutsideMask,
    Grazing,
}

/// Back-projects one pixel into a sample.
fn sample_at(
    dataset: &Dataset,
    photo: usize,
    camera: &PosedCamera,
    pixel: DVec2,
    tangent: DVec2,
    min_cosine: f64,
) -> Outcome {
    if !dataset.photos[photo].in_mask(pixel) {
        return Outcome::OutsideMask;
    }
    let Some(surface) = back_project(camera, &dataset.bvh, &dataset.mesh, pixel) else {
        return Outcome::Missed;
    };
    let Some((_, view)) = camera.ray(pixel) else {
        return Outcome::Missed;
    };
    let n = surface.shading_normal;
    let view_cosine = n.dot(view).abs();
    if view_cosine < min_cosine {
        return Outcome::Grazing;
    }
    let Some((pixel_rows, image_gradient_rows)) = image_rows(camera, surface.position, n) else {
        return Outcome::Grazing;
    };
    Outcome::Kept(Sample {
        photo,
        stroke: 0,
        pixel,
        position: surface.position,
        normal: n,
        pixel_rows,
        image_gradient_rows,
        tangent,
        view_cosine,
    })
}

/// The sample of photograph `photo` at `pixel` with direction `tangent` in the image, if
/// its ray meets the mesh inside the photograph's mask at a view cosine of at least
/// `min_cosine`.
pub fn sample_pixel(
    dataset: &Dataset,
    photo: usize,
    pixel: DVec2,
    tangent: DVec2,
    min_cosine: f64,
) -> Option<Sample> {
    let camera = &dataset.photos[photo].camera;
    match sample_at(dataset, photo, camera, pixel, tangent, min_cosine) {
        Outcome::Kept(sample) => Some(sample),
        _ => None,
    }
}

/// Points every `spacing` along a polyline (at arc lengths s/2, 3s/2, … of its chords),
/// placed on the uniform Catmull–Rom curve through its vertices, with the curve's unit
/// tangent there. A chord's own direction is the vein's only at its midpoint; the curve's
/// tangent follows the vein to third order in the vertex spacing.
fn along(points: &[DVec2], spacing: f64) -> Vec<(DVec2, DVec2)> {
    let n = points.len();
    // Vertex k, with the ends continued linearly.
    let vertex = |k: isize| -> DVec2 {
        if k < 0 {
            points[0] * 2.0 - points[1]
        } else if k as usize >= n {
            points[n - 1] * 2.0 - points[n - 2]
        } else {
            points[k as usize]
        }
    };
    let mut out = Vec::new();
    let mut next = 0.5 * spacing;
    let mut travelled = 0.0;
    for i in 0..n.saturating_sub(1) {
        let length = points[i].distance(points[i + 1]);
        if length == 0.0 {
            continue;
        }
        let k = i as isize;
        let (p0, p1, p2, p3) = (vertex(k - 1), vertex(k), vertex(k + 1), vertex(k + 2));
        while next <= travelled + length {
            let t = (next - travelled) / length;
            let (t2, t3) = (t * t, t * t * t);
            let position = (p1 * 2.0
                + (p2 - p0) * t
                + (p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3) * t2
                + (p1 * 3.0 - p0 - p2 * 3.0 + p3) * t3)
                * 0.5;
            let tangent = ((p2 - p0)
                + (p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3) * (2.0 * t)
                + (p1 * 3.0 - p0 - p2 * 3.0 + p3) * (3.0 * t2))
                * 0.5;
            let tangent = tangent.normalize_or(p2 - p1);
            out.push((position, tangent.normalize_or_zero()));
            next += spacing;
        }
        travelled += length;
    }
    out
}

impl StrokeSamples {
    /// The strokes of the photograph's file these samples stand for: its own and those
    /// merged into it.
    pub fn annotated(&self) -> impl Iterator<Item = usize> + '_ {
        std::iter::once(self.index).chain(self.merged.iter().copied())
    }
}

impl Observations {
    /// The annotated strokes the observations stand for (each merged stroke counted).
    pub fn annotated_strokes(&self) -> usize {
        self.strokes.iter().map(|s| 1 + s.merged.len()).sum()
    }

    /// Samples every stroke of `dataset`, with the weights of `weighting`'s control points.
    pub fn new(dataset: &Dataset, weighting: &Weighting, settings: &SamplingSettings) -> Self {
        let min_cosine = settings.max_view_angle_deg.to_radians().cos();
        // (photo, vein) for every vein the strokes trace, in order.
        let strokes = traced_veins(dataset);
        let per_stroke: Vec<(Vec<Outcome>, Vec<Outcome>)> = strokes
            .par_iter()
            .map(|(p, vein)| {
                let (p, points) = (*p, &vein.points);
                let camera = &dataset.photos[p].camera;
                let vertices = points
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| is_level_vertex(*k, points.len(), settings.level_stride))
                    .map(|(k, &v)| {
                        let neighbour = points[if k + 1 < points.len() { k + 1 } else { k - 1 }];
                        let t = (neighbour - v).normalize_or_zero();
                        sample_at(dataset, p, camera, v, t, min_cosine)
                    })
                    .collect();
                let directions = along(points, settings.spacing_px)
                    .into_iter()
                    .map(|(pixel, t)| sample_at(dataset, p, camera, pixel, t, min_cosine))
                    .collect();
                (vertices, directions)
            })
            .collect();
        let mut out = Observations {
            directions: Vec::new(),
            levels: Vec::new(),
            strokes: Vec::new(),
            control_points: weighting.len(),
            direction_weights: WeightTable::default(),
            level_weights: WeightTable::default(),
            dropped: Dropped::default(),
            spacing_px: settings.spacing_px,
            level_stride: settings.level_stride,
            outside_mask_strokes: Vec::new(),
        };
        for (s, ((photo, vein), (vertices, directions))) in
            strokes.iter().zip(per_stroke).enumerate()
        {
            let keep = |outcomes: Vec<Outcome>, dropped: &mut Dropped| -> Vec<Sample> {
                outcomes
                    .into_iter()
                    .filter_map(|o| match o {
                        Outcome::Kept(mut sample) => {
                            sample.stroke = s;
                            Some(sample)
                        }
                        Outcome::Missed => {
                            dropped.missed_mesh += 1;
                            None
                        }
                        Outcome::OutsideMask => {
                            dropped.outside_mask += 1;
                            None
                        }
                        Outcome::Grazing => {
                            dropped.grazing += 1;
                            None
                        }
                    })
                    .collect()
            };
            let outside =
                |outcomes: &[Outcome]| outcomes.iter().all(|o| matches!(o, Outcome::OutsideMask));
            if !(vertices.is_empty() && directions.is_empty())
                && outside(&vertices)
                && outside(&directions)
            {
                out.outside_mask_strokes
                    .extend(vein.strokes.iter().map(|&k| (*photo, k)));
            }
            let mut levels = keep(vertices, &mut out.dropped);
            let directions = keep(directions, &mut out.dropped);
            if levels.len() < 2 {
                out.dropped.short_strokes += 1;
                levels.clear();
            }
            let level_start = out.levels.len();
            let direction_start = out.directions.len();
            out.levels.extend(levels);
            out.directions.extend(directions);
            out.strokes.push(StrokeSamples {
                photo: *photo,
                index: vein.strokes[0],
                merged: vein.strokes[1..].to_vec(),
                levels: level_start..out.levels.len(),
                directions: direction_start..out.directions.len(),
            });
        }
        let positions = |samples: &[Sample]| samples.iter().map(|s| s.position).collect::<Vec<_>>();
        out.direction_weights = weighting.table(&positions(&out.directions));
        out.level_weights = weighting.table(&positions(&out.levels));
        out
    }

    /// Direction samples that are not strokes (the photographs' own field of vein
    /// directions, [`super::field`]): each its own stroke of one sample and no vertices,
    /// with the weights of `weighting`'s control points. Samples `spacing_px` apart.
    pub fn of_directions(samples: Vec<Sample>, weighting: &Weighting, spacing_px: f64) -> Self {
        let strokes = samples
            .iter()
            .enumerate()
            .map(|(i, s)| StrokeSamples {
                photo: s.photo,
                index: i,
                merged: Vec::new(),
                levels: 0..0,
                directions: i..i + 1,
            })
            .collect();
        let directions: Vec<Sample> = samples
            .into_iter()
            .enumerate()
            .map(|(i, s)| Sample { stroke: i, ..s })
            .collect();
        let positions: Vec<DVec3> = directions.iter().map(|s| s.position).collect();
        Observations {
            direction_weights: weighting.table(&positions),
            level_weights: weighting.table(&[]),
            directions,
            levels: Vec::new(),
            strokes,
            control_points: weighting.len(),
            dropped: Dropped::default(),
            spacing_px,
            level_stride: 1,
            outside_mask_strokes: Vec::new(),
        }
    }

    /// Per control point, the strokes that weigh on it: those with a sample at which the
    /// point's weight is at least `min_weight`. A change of that point alone moves only
    /// their residuals (up to the weights below `min_weight`).
    pub fn strokes_around(&self, min_weight: f64) -> Vec<Vec<usize>> {
        let mut around = vec![Vec::new(); self.control_points];
        for (s, stroke) in self.strokes.iter().enumerate() {
            let rows = |table: &WeightTable, range: std::ops::Range<usize>| {
                range
                    .flat_map(|i| {
                        let (points, weights, _) = table.row(i);
                        points.iter().zip(weights)
                    })
                    .filter(|(_, w)| **w >= min_weight)
                    .map(|(j, _)| *j as usize)
                    .collect::<Vec<_>>()
            };
            let mut points = rows(&self.direction_weights, stroke.directions.clone());
            points.extend(rows(&self.level_weights, stroke.levels.clone()));
            points.sort_unstable();
            points.dedup();
            for j in points {
                around[j].push(s);
            }
        }
        around
    }

    /// The observations of the strokes `strokes` (indices into [`Observations::strokes`]),
    /// whole, with their samples and weight rows.
    pub fn subset(&self, strokes: &[usize]) -> Observations {
        let mut out = Observations {
            directions: Vec::new(),
            levels: Vec::new(),
            strokes: Vec::with_capacity(strokes.len()),
            control_points: self.control_points,
            direction_weights: WeightTable::default(),
            level_weights: WeightTable::default(),
            dropped: Dropped::default(),
            spacing_px: self.spacing_px,
            level_stride: self.level_stride,
            outside_mask_strokes: Vec::new(),
        };
        let (mut direction_rows, mut level_rows) = (Vec::new(), Vec::new());
        for stroke in strokes.iter().map(|&s| &self.strokes[s]) {
            let (level_start, direction_start) = (level_rows.len(), direction_rows.len());
            level_rows.extend(stroke.levels.clone());
            direction_rows.extend(stroke.directions.clone());
            out.strokes.push(StrokeSamples {
                levels: level_start..level_rows.len(),
                directions: direction_start..direction_rows.len(),
                ..stroke.clone()
            });
        }
        out.levels = level_rows.iter().map(|&i| self.levels[i]).collect();
        out.directions = direction_rows.iter().map(|&i| self.directions[i]).collect();
        out.level_weights = self.level_weights.select(&level_rows);
        out.direction_weights = self.direction_weights.select(&direction_rows);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_samples_are_every_stride_th_vertex_and_the_last() {
        let kept = |n: usize, stride: usize| -> Vec<usize> {
            (0..n).filter(|&k| is_level_vertex(k, n, stride)).collect()
        };
        assert_eq!(kept(10, 1), (0..10).collect::<Vec<_>>());
        assert_eq!(kept(10, 4), [0, 4, 8, 9]);
        assert_eq!(kept(9, 4), [0, 4, 8]);
        // A stroke keeps both its ends, whatever the stride.
        assert_eq!(kept(2, 50), [0, 1]);
        assert_eq!(kept(3, 50), [0, 2]);
    }

    #[test]
    fn the_level_stride_is_the_smallest_within_the_budget() {
        let count = |lengths: &[usize], stride: usize| -> usize {
            lengths
                .iter()
                .map(|&n| (0..n).filter(|&k| is_level_vertex(k, n, stride)).count())
                .sum()
        };
        let lengths: Vec<usize> = (0..500).map(|i| 2 + (i * 7) % 30).collect();
        let all = count(&lengths, 1);
        // Every budget from all vertices down to two a stroke (1 000).
        assert!(all > 3 * 1_100);
        for budget in [all, all - 1, all / 3, 1_100, 1_000] {
            let stride = level_stride(&lengths, budget);
            assert!(count(&lengths, stride) <= budget, "{budget}: {stride}");
            assert!(
                stride == 1 || count(&lengths, stride - 1) > budget,
                "{budget}: {stride}"
            );
        }
        assert_eq!(level_stride(&lengths, 0), 1);
        // Two a stroke (1 000) are the fewest: a smaller budget gets them.
        assert_eq!(count(&lengths, level_stride(&lengths, 10)), 1_000);
        assert_eq!(level_stride(&[], 10), 1);
    }

    #[test]
    fn samples_follow_the_curve_through_the_vertices() {
        // Vertices on a circle of radius 50, 10° apart: samples lie on the circle to well
        // under a pixel and their tangents are the circle's to a fraction of a degree.
        let points: Vec<DVec2> = (0..10)
            .map(|k| DVec2::from_angle(f64::from(k) * 10f64.to_radians()) * 50.0)
            .collect();
        let samples = along(&points, 2.0);
        assert!(samples.len() > 30);
        for (p, t) in &samples[5..samples.len() - 5] {
            assert!((p.length() - 50.0).abs() < 0.05, "{p}");
            let expected = DVec2::new(-p.y, p.x).normalize();
            assert!(
                t.dot(expected).abs() > (0.2f64).to_radians().cos(),
                "{t} at {p}"
            );
        }
        // A straight line stays straight.
        let line = along(
            &[DVec2::ZERO, DVec2::new(10.0, 0.0), DVec2::new(20.0, 0.0)],
            4.0,
        );
        assert!(
            line.iter()
                .all(|(p, t)| p.y.abs() < 1e-12 && (t.x - 1.0).abs() < 1e-12)
        );
        assert_eq!(line.len(), 5);
    }
}
