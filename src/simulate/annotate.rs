//! Simulated annotations: the vein strokes a careful person would draw in labelme on one
//! photograph, with the human errors a scene asks for (`project.json` → `annotations`).
//!
//! 1. **What the camera sees.** One ray per pixel centre gives the phase φ at the first hit.
//!    A pixel is drawable when it sees the object, the view is not grazing, its depth
//!    continues smoothly into its neighbours' (no occlusion edge) and it lies at least
//!    `margin_px` (Chebyshev distance) from every pixel that fails those tests. Occluded
//!    and back-facing parts are never the first hit, so they are never drawn.
//! 2. **Crests.** The curves `φ ≡ crest (mod 1)` are traced over drawable pixels
//!    ([`super::crests`]), resampled every `vertex_spacing_px` along their length, and
//!    every vertex is moved onto the crest by Newton steps through the camera
//!    ([`crate::observe::refine_onto_crest`]); a vertex that leaves the drawable region
//!    ends its stroke.
//! 3. **Choice.** Pieces longer than `max_length_px` are split evenly, those shorter than
//!    `min_length_px` dropped, and at most `max_strokes` chosen: the longest first, then
//!    each time the one farthest from those already chosen, so the strokes spread over
//!    the photograph as a person's would.
//! 4. **Human error**, all from the seed: strokes left out (`drop_fraction`), cut short
//!    (`cut_fraction`), replaced by wrong straight strokes at least 30° off
//!    (`outlier_fraction`), and every vertex moved by Gaussian jitter (`jitter_px`).
//!
//! Pixel coordinates are COLMAP's: (0, 0) is the top-left corner, pixel centres are at
//! half-integers, +y is down.

use glam::DVec2;
use serde::Serialize;

use crate::geometry::camera::PosedCamera;
use crate::observe::refine_onto_crest;
use crate::project::Annotations;
use crate::render::Renderer;
use crate::tcf::Scratch;

use super::crests;
use crate::random;

/// Smallest |cos| between the view ray and the surface normal for a drawable pixel (75°
/// from the normal): beyond it a vein's image direction is ill-defined.
const MIN_VIEW_COSINE: f64 = 0.26;
/// Largest depth step between neighbouring pixels on one smooth surface, in pixel
/// footprints (depth / focal length): a surface at 75° steps by tan 75° ≈ 3.7 footprints.
const MAX_DEPTH_STEP_FOOTPRINTS: f64 = 8.0;
/// Farthest a vertex may move when put on the crest, pixels; more means it jumped to
/// another vein.
const MAX_REFINEMENT_PX: f64 = 1.0;
/// The first random stream of annotations (camera noise uses the streams below it).
const STREAM_BASE: u64 = 1 << 40;
/// Random streams per photograph, one per kind of error.
const STREAMS_PER_IMAGE: u64 = 8;

/// What a stroke is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StrokeKind {
    /// Drawn along a vein crest.
    Vein,
    /// A wrong stroke, across the veins.
    Outlier,
}

/// One simulated stroke.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulatedStroke {
    /// Vertices in pixels, after jitter.
    pub points: Vec<DVec2>,
    /// Vein or outlier.
    pub kind: StrokeKind,
    /// Whether it was cut short.
    pub cut: bool,
}

/// The random streams of one photograph's annotations.
#[derive(Debug, Clone, Copy)]
enum Stream {
    Drop,
    Cut,
    OutlierChoice,
    OutlierAngle,
    JitterX,
    JitterY,
}

struct Random {
    seed: u64,
    image_index: u64,
}

impl Random {
    fn stream(&self, s: Stream) -> u64 {
        STREAM_BASE + self.image_index * STREAMS_PER_IMAGE + s as u64
    }
    fn uniform(&self, s: Stream, index: u64) -> f64 {
        random::uniform(self.seed, self.stream(s), index)
    }
    fn normal(&self, s: Stream, index: u64) -> f64 {
        random::normal(self.seed, self.stream(s), index)
    }
    fn bits(&self, s: Stream, index: u64) -> u64 {
        random::bits(self.seed, self.stream(s), index)
    }
}

/// The pixels a careful annotator would draw on, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawableRegion {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Whether each pixel is drawable.
    pub drawable: Vec<bool>,
}

impl DrawableRegion {
    /// Whether the pixel containing `p` is drawable (false outside the image).
    pub fn contains(&self, p: DVec2) -> bool {
        if !(p.x >= 0.0 && p.y >= 0.0) {
            return false;
        }
        let (x, y) = (p.x as usize, p.y as usize);
        x < self.width && y < self.height && self.drawable[y * self.width + x]
    }
}

/// The strokes of one photograph and the region they were drawn in.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoAnnotations {
    /// The strokes, in drawing order.
    pub strokes: Vec<SimulatedStroke>,
    /// Where strokes may lie.
    pub region: DrawableRegion,
    /// Vein pieces found before the choice.
    pub candidates: usize,
}

impl PhotoAnnotations {
    /// No strokes on a `width × height` photograph (a texture without veins).
    pub fn empty(width: usize, height: usize) -> Self {
        Self {
            strokes: Vec::new(),
            region: DrawableRegion {
                width,
                height,
                drawable: vec![false; width * height],
            },
            candidates: 0,
        }
    }
}

/// Draws the strokes on the photograph of `camera` (its index `image_index` selects the
/// random numbers), along crests `φ ≡ crest (mod 1)`.
pub fn annotate(
    renderer: &Renderer,
    camera: &PosedCamera,
    settings: &Annotations,
    crest: f64,
    seed: u64,
    image_index: u64,
) -> PhotoAnnotations {
    let aux = renderer.auxiliary(camera, true);
    let (w, h) = (aux.width as usize, aux.height as usize);
    let region = drawable_region(camera, &aux, settings.margin_px);
    let phase: Vec<Option<f64>> = aux
        .phase
        .iter()
        .zip(&region.drawable)
        .map(|(p, &ok)| if ok { *p } else { None })
        .collect();
    let mut scratch = Scratch::default();
    let mut pieces = Vec::new();
    for line in crests::trace(&phase, w, h, crest) {
        let mut run: Vec<DVec2> = Vec::new();
        for p in resample(&line, settings.vertex_spacing_px) {
            let refined = refine_onto_crest(
                camera,
                renderer.bvh,
                renderer.mesh,
                renderer.tcf,
                p,
                crest,
                &mut scratch,
            )
            .filter(|q| q.distance(p) <= MAX_REFINEMENT_PX && region.contains(*q));
            match refined {
                Some(q) => run.push(q),
                None => pieces.extend(split(std::mem::take(&mut run), settings)),
            }
        }
        pieces.extend(split(run, settings));
    }
    let candidates = pieces.len();
    let chosen = choose(pieces, settings.max_strokes as usize);
    let random = Random { seed, image_index };
    let strokes = human_error(chosen, settings, &region, &random);
    PhotoAnnotations {
        strokes,
        region,
        candidates,
    }
}

/// The drawable pixels of a camera's view from its auxiliary buffers.
fn drawable_region(
    camera: &PosedCamera,
    aux: &crate::render::AuxiliaryBuffers,
    margin_px: f64,
) -> DrawableRegion {
    let (w, h) = (aux.width as usize, aux.height as usize);
    let focal = camera.intrinsics.fx.abs().max(camera.intrinsics.fy.abs());
    let mut ok: Vec<bool> = (0..w * h)
        .map(|i| {
            let (Some(_), Some(_)) = (aux.depth[i], aux.phase[i]) else {
                return false;
            };
            let pixel = DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            camera
                .ray(pixel)
                .is_some_and(|(_, d)| aux.normal[i].dot(d).abs() >= MIN_VIEW_COSINE)
        })
        .collect();
    // Occlusion edges: a depth step no smooth surface makes between neighbours.
    let jump = |a: usize, b: usize| match (aux.depth[a], aux.depth[b]) {
        (Some(za), Some(zb)) => {
            (za - zb).abs() > MAX_DEPTH_STEP_FOOTPRINTS * za.abs().max(zb.abs()) / focal
        }
        _ => false,
    };
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if x + 1 < w && jump(i, i + 1) {
                ok[i] = false;
                ok[i + 1] = false;
            }
            if y + 1 < h && jump(i, i + w) {
                ok[i] = false;
                ok[i + w] = false;
            }
        }
    }
    DrawableRegion {
        width: w,
        height: h,
        drawable: erode(&ok, w, h, margin_px.ceil() as usize),
    }
}

/// Keeps a pixel only if every pixel within Chebyshev distance `r` is kept (outside the
/// image counts as not kept). Separable: a running count along rows, then columns.
fn erode(ok: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    if r == 0 {
        return ok.to_vec();
    }
    let pass = |source: &[bool], along_rows: bool| -> Vec<bool> {
        let (lines, len) = if along_rows { (h, w) } else { (w, h) };
        let index = |line: usize, k: usize| {
            if along_rows {
                line * w + k
            } else {
                k * w + line
            }
        };
        let mut out = vec![false; w * h];
        for line in 0..lines {
            // Length of the run of kept pixels ending at each k, then the window test.
            let mut run = vec![0usize; len];
            for k in 0..len {
                run[k] = if source[index(line, k)] {
                    if k > 0 { run[k - 1] + 1 } else { 1 }
                } else {
                    0
                };
            }
            for k in 0..len {
                let (lo, hi) = (k.checked_sub(r), k + r);
                out[index(line, k)] = lo.is_some() && hi < len && run[hi] > 2 * r;
            }
        }
        out
    };
    pass(&pass(ok, true), false)
}

/// Points every `spacing` along a polyline (ends included, evenly spaced).
fn resample(line: &[DVec2], spacing: f64) -> Vec<DVec2> {
    let lengths: Vec<f64> = line.windows(2).map(|s| s[0].distance(s[1])).collect();
    let total: f64 = lengths.iter().sum();
    let n = (total / spacing).round().max(1.0) as usize;
    let step = total / n as f64;
    let mut out = Vec::with_capacity(n + 1);
    let (mut segment, mut start) = (0usize, 0.0);
    for k in 0..=n {
        let s = (k as f64 * step).min(total);
        while segment + 1 < lengths.len() && start + lengths[segment] < s {
            start += lengths[segment];
            segment += 1;
        }
        let Some(&length) = lengths.get(segment) else {
            return line.to_vec();
        };
        let t = if length > 0.0 {
            ((s - start) / length).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(line[segment].lerp(line[segment + 1], t));
    }
    out
}

fn polyline_length(points: &[DVec2]) -> f64 {
    points.windows(2).map(|s| s[0].distance(s[1])).sum()
}

/// Splits a run of vertices into even pieces no longer than `max_length_px` and keeps
/// those at least `min_length_px` long.
fn split(run: Vec<DVec2>, settings: &Annotations) -> Vec<Vec<DVec2>> {
    if run.len() < 2 {
        return Vec::new();
    }
    let length = polyline_length(&run);
    if length < settings.min_length_px.max(f64::MIN_POSITIVE) {
        return Vec::new();
    }
    let pieces = (length / settings.max_length_px).ceil().max(1.0) as usize;
    let per_piece = (run.len() - 1).div_ceil(pieces);
    let mut out = Vec::new();
    let mut start = 0;
    while start + 1 < run.len() {
        let end = (start + per_piece).min(run.len() - 1);
        let piece = run[start..=end].to_vec();
        if polyline_length(&piece) >= settings.min_length_px {
            out.push(piece);
        }
        start = end;
    }
    out
}

/// At most `n` pieces: the longest, then each time the one whose middle is farthest from
/// the middles already chosen (ties to the earlier piece).
fn choose(pieces: Vec<Vec<DVec2>>, n: usize) -> Vec<Vec<DVec2>> {
    let middle = |p: &Vec<DVec2>| p[p.len() / 2];
    let mut remaining: Vec<Option<Vec<DVec2>>> = pieces.into_iter().map(Some).collect();
    let mut nearest = vec![f64::INFINITY; remaining.len()];
    let mut chosen = Vec::new();
    let longest = remaining
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.as_ref().map(|p| (i, polyline_length(p))))
        .fold(None, |best: Option<(usize, f64)>, (i, l)| match best {
            Some((_, bl)) if bl >= l => best,
            _ => Some((i, l)),
        });
    let mut next = longest.map(|(i, _)| i);
    while let Some(i) = next {
        if chosen.len() >= n {
            break;
        }
        let Some(piece) = remaining[i].take() else {
            break;
        };
        let m = middle(&piece);
        chosen.push(piece);
        next = None;
        let mut farthest = -1.0;
        for (j, p) in remaining.iter().enumerate() {
            let Some(p) = p else { continue };
            nearest[j] = nearest[j].min(middle(p).distance(m));
            if nearest[j] > farthest {
                farthest = nearest[j];
                next = Some(j);
            }
        }
    }
    chosen
}

/// Applies the annotator's errors to the chosen vein strokes.
fn human_error(
    chosen: Vec<Vec<DVec2>>,
    settings: &Annotations,
    region: &DrawableRegion,
    random: &Random,
) -> Vec<SimulatedStroke> {
    let mut strokes: Vec<SimulatedStroke> = chosen
        .into_iter()
        .enumerate()
        .filter(|(j, _)| random.uniform(Stream::Drop, *j as u64) >= settings.drop_fraction)
        .map(|(j, points)| {
            let j = j as u64;
            let cut = random.uniform(Stream::Cut, 3 * j) < settings.cut_fraction;
            let points = if cut {
                let keep = 0.4 + 0.4 * random.uniform(Stream::Cut, 3 * j + 1);
                let count = ((points.len() as f64 * keep).round() as usize).clamp(2, points.len());
                let start = ((points.len() - count) as f64 * random.uniform(Stream::Cut, 3 * j + 2))
                    .floor() as usize;
                points[start..start + count].to_vec()
            } else {
                points
            };
            SimulatedStroke {
                points,
                kind: StrokeKind::Vein,
                cut,
            }
        })
        .collect();
    // The outliers: a share of all strokes, chosen by a seeded shuffle.
    let outliers = (settings.outlier_fraction * strokes.len() as f64).round() as usize;
    let mut order: Vec<usize> = (0..strokes.len()).collect();
    order.sort_by_key(|&j| random.bits(Stream::OutlierChoice, j as u64));
    for &j in order.iter().take(outliers) {
        if let Some(points) = wrong_stroke(&strokes[j].points, settings, region, random, j as u64) {
            strokes[j].points = points;
            strokes[j].kind = StrokeKind::Outlier;
        }
    }
    // Every vertex is placed with the annotator's jitter, and stays on the image.
    let (w, h) = (region.width as f64, region.height as f64);
    for (j, stroke) in strokes.iter_mut().enumerate() {
        for (k, p) in stroke.points.iter_mut().enumerate() {
            let index = ((j as u64) << 24) | k as u64;
            let offset = DVec2::new(
                random.normal(Stream::JitterX, index),
                random.normal(Stream::JitterY, index),
            ) * settings.jitter_px;
            *p = (*p + offset).clamp(DVec2::ZERO, DVec2::new(w, h));
        }
    }
    strokes
}

/// A straight stroke through the middle of `vein`, turned 30° to 90° from its chord, with
/// the same vertex spacing, kept to the drawable region; `None` if no such stroke of two
/// or more vertices fits after a few tries.
fn wrong_stroke(
    vein: &[DVec2],
    settings: &Annotations,
    region: &DrawableRegion,
    random: &Random,
    j: u64,
) -> Option<Vec<DVec2>> {
    let centre = vein[vein.len() / 2];
    let chord = (vein[vein.len() - 1] - vein[0]).normalize_or(DVec2::X);
    let half = vein.len() / 2;
    if !region.contains(centre) {
        return None;
    }
    for attempt in 0..8 {
        let u = random.uniform(Stream::OutlierAngle, 8 * j + attempt);
        // u ∈ (0, 1) → ±(30° … 90°).
        let magnitude = (30.0 + 120.0 * (u - 0.5).abs()).to_radians();
        let angle = if u < 0.5 { -magnitude } else { magnitude };
        let direction = DVec2::from_angle(angle).rotate(chord);
        let at = |k: isize| centre + direction * (k as f64 * settings.vertex_spacing_px);
        let reach = |sign: isize| {
            (1..=half as isize)
                .take_while(|&k| region.contains(at(sign * k)))
                .count() as isize
        };
        let (back, forward) = (reach(-1), reach(1));
        if back + forward >= 1 {
            return Some((-back..=forward).map(at).collect());
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erosion_keeps_pixels_a_margin_inside() {
        let (w, h) = (12, 9);
        // A 8 × 5 block of kept pixels at (2..10, 2..7).
        let ok: Vec<bool> = (0..w * h)
            .map(|i| (2..10).contains(&(i % w)) && (2..7).contains(&(i / w)))
            .collect();
        let eroded = erode(&ok, w, h, 2);
        let kept: Vec<(usize, usize)> = (0..w * h)
            .filter(|&i| eroded[i])
            .map(|i| (i % w, i / w))
            .collect();
        assert_eq!(kept, vec![(4, 4), (5, 4), (6, 4), (7, 4)]);
        assert_eq!(erode(&ok, w, h, 0), ok);
        // Pixels on the image border are never kept with a margin.
        assert!(!erode(&vec![true; w * h], w, h, 1)[0]);
    }

    #[test]
    fn resampling_spaces_vertices_evenly_and_keeps_the_ends() {
        let line = [DVec2::ZERO, DVec2::new(10.0, 0.0), DVec2::new(10.0, 10.0)];
        let points = resample(&line, 3.0);
        assert_eq!(points.len(), 8);
        assert_eq!(points[0], DVec2::ZERO);
        assert!(points[7].distance(DVec2::new(10.0, 10.0)) < 1e-12);
        assert!(points[1].distance(DVec2::new(20.0 / 7.0, 0.0)) < 1e-12);
    }

    #[test]
    fn long_runs_split_and_short_ones_drop() {
        let settings = Annotations {
            min_length_px: 10.0,
            max_length_px: 40.0,
            ..Annotations::default()
        };
        let run: Vec<DVec2> = (0..=100).map(|k| DVec2::new(k as f64, 0.0)).collect();
        let pieces = split(run.clone(), &settings);
        assert_eq!(pieces.len(), 3);
        assert!(pieces.iter().all(|p| polyline_length(p) <= 40.0));
        assert_eq!(pieces[0][0], run[0]);
        assert_eq!(*pieces[2].last().unwrap(), run[100]);
        assert!(split(run[..5].to_vec(), &settings).is_empty());
    }

    #[test]
    fn choice_spreads_over_the_image() {
        let piece = |x: f64, y: f64, len: f64| vec![DVec2::new(x, y), DVec2::new(x + len, y)];
        let pieces = vec![
            piece(0.0, 0.0, 10.0),
            piece(1.0, 1.0, 10.0),
            piece(100.0, 100.0, 10.0),
            piece(50.0, 0.0, 30.0),
        ];
        let chosen = choose(pieces, 3);
        assert_eq!(chosen.len(), 3);
        assert_eq!(chosen[0][0], DVec2::new(50.0, 0.0), "the longest first");
        assert_eq!(chosen[1][0], DVec2::new(100.0, 100.0), "then the farthest");
        assert_eq!(chosen[2][0], DVec2::new(0.0, 0.0));
    }
}
