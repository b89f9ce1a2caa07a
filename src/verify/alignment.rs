//! Whether the mesh and the poses line up with the photographs, measured where a
//! photograph has a mask (an image under `masks/` or a labelme `mask` polygon): the render's
//! object mask (the pixels whose centre ray meets the mesh) against the photograph's, as
//! their intersection over union and the median distance between their outlines. A wrong
//! pose, a mesh in other units or frame, or a mask of another photograph shows here before
//! any texture is judged.

use glam::DVec2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::dataset::Photo;
use crate::fit::Spread;

/// Below this intersection over union the render's object and the photograph's mask
/// disagree more than they agree (the union is less than twice the intersection): the
/// pose, the mesh or the mask is wrong. A mesh that bulges where the reconstruction had no
/// points stays well above it (0.79 on the real Alexander head).
pub const MIN_IOU: f64 = 0.5;

/// One photograph's alignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// Pixels of the render's object mask.
    pub render_pixels: usize,
    /// Pixels of the photograph's mask.
    pub mask_pixels: usize,
    /// Their intersection over union (`null` where both are empty).
    pub iou: Option<f64>,
    /// The median distance of every outline pixel of each mask from the other's outline,
    /// pixels (`null` where either has no outline).
    pub boundary_offset_px: Option<f64>,
    /// Whether `iou` is below [`MIN_IOU`] (or either mask is empty and the other not): pose,
    /// mesh or mask disagree.
    pub disagrees: bool,
}

/// The alignment over every photograph with a mask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlignmentOverall {
    /// Photographs measured.
    pub photographs: usize,
    /// Median and smallest intersection over union.
    pub median_iou: Option<f64>,
    /// The smallest.
    pub min_iou: Option<f64>,
    /// Median of the photographs' boundary offsets, pixels.
    pub median_boundary_offset_px: Option<f64>,
    /// [`MIN_IOU`].
    pub min_iou_expected: f64,
    /// The photographs whose render and mask disagree, by NAME.
    pub disagreeing: Vec<String>,
}

impl AlignmentOverall {
    /// Over `photos`: (NAME, alignment) of every photograph with a mask; `None` if none has.
    pub fn of<'a>(photos: impl IntoIterator<Item = (&'a str, &'a Alignment)>) -> Option<Self> {
        let photos: Vec<(&str, &Alignment)> = photos.into_iter().collect();
        if photos.is_empty() {
            return None;
        }
        let ious: Vec<f64> = photos.iter().filter_map(|(_, a)| a.iou).collect();
        let offsets: Vec<f64> = photos
            .iter()
            .filter_map(|(_, a)| a.boundary_offset_px)
            .collect();
        Some(Self {
            photographs: photos.len(),
            median_iou: Spread::of(&ious).median,
            min_iou: ious.iter().copied().reduce(f64::min),
            median_boundary_offset_px: Spread::of(&offsets).median,
            min_iou_expected: MIN_IOU,
            disagreeing: photos
                .iter()
                .filter(|(_, a)| a.disagrees)
                .map(|(name, _)| name.to_string())
                .collect(),
        })
    }
}

/// The photograph's mask at every pixel centre, row-major (`None` where it has none).
pub fn photo_mask(photo: &Photo) -> Option<Vec<bool>> {
    let (w, h) = (
        photo.camera.intrinsics.width as usize,
        photo.camera.intrinsics.height as usize,
    );
    photo.has_mask().then(|| {
        (0..w * h)
            .into_par_iter()
            .map(|i| photo.in_mask(DVec2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5)))
            .collect()
    })
}

/// The alignment of the render's object mask `render` with the photograph's mask `mask`,
/// both `width` × `height`, row-major.
pub fn measure(render: &[bool], mask: &[bool], width: usize, height: usize) -> Alignment {
    let (mut both, mut either, mut render_pixels, mut mask_pixels) = (0usize, 0, 0, 0);
    for (&r, &m) in render.iter().zip(mask) {
        both += usize::from(r && m);
        either += usize::from(r || m);
        render_pixels += usize::from(r);
        mask_pixels += usize::from(m);
    }
    let iou = (either > 0).then(|| both as f64 / either as f64);
    let (render_outline, mask_outline) =
        (outline(render, width, height), outline(mask, width, height));
    let boundary_offset_px = median_offset(&render_outline, &mask_outline, width, height);
    Alignment {
        render_pixels,
        mask_pixels,
        iou,
        boundary_offset_px,
        disagrees: iou.is_some_and(|v| v < MIN_IOU),
    }
}

/// The outline of `mask`: its pixels with a 4-neighbour outside it (the image's edge
/// counts as outside).
pub fn outline(mask: &[bool], width: usize, height: usize) -> Vec<bool> {
    (0..width * height)
        .into_par_iter()
        .map(|i| {
            let (x, y) = (i % width, i / width);
            mask[i]
                && (x == 0
                    || y == 0
                    || x + 1 == width
                    || y + 1 == height
                    || !mask[i - 1]
                    || !mask[i + 1]
                    || !mask[i - width]
                    || !mask[i + width])
        })
        .collect()
}

/// The median distance of every pixel of each outline from the other outline, pixels
/// (`None` where either is empty).
fn median_offset(a: &[bool], b: &[bool], width: usize, height: usize) -> Option<f64> {
    if !a.contains(&true) || !b.contains(&true) {
        return None;
    }
    let (to_a, to_b) = (
        squared_distances(a, width, height),
        squared_distances(b, width, height),
    );
    let distances: Vec<f64> = a
        .iter()
        .zip(&to_b)
        .chain(b.iter().zip(&to_a))
        .filter(|(on, _)| **on)
        .map(|(_, d2)| d2.sqrt())
        .collect();
    Spread::of(&distances).median
}

/// Per pixel, the squared Euclidean distance to the nearest pixel of `targets` (pixels
/// apart; infinite where there is none), exactly: Felzenszwalb and Huttenlocher's lower
/// envelope of parabolas, down the columns and then along the rows.
fn squared_distances(targets: &[bool], width: usize, height: usize) -> Vec<f64> {
    let mut grid: Vec<f64> = targets
        .iter()
        .map(|&t| if t { 0.0 } else { f64::INFINITY })
        .collect();
    // Columns: transposed, so both passes run over contiguous rows.
    let mut columns = vec![0.0; width * height];
    for (x, column) in columns.chunks_mut(height).enumerate() {
        for (y, v) in column.iter_mut().enumerate() {
            *v = grid[y * width + x];
        }
    }
    columns.par_chunks_mut(height).for_each(lower_envelope);
    for (x, column) in columns.chunks(height).enumerate() {
        for (y, v) in column.iter().enumerate() {
            grid[y * width + x] = *v;
        }
    }
    grid.par_chunks_mut(width).for_each(lower_envelope);
    grid
}

/// The 1-D squared distance transform of `f` in place: `min_q (p − q)² + f(q)`.
fn lower_envelope(f: &mut [f64]) {
    let n = f.len();
    let sampled: Vec<usize> = (0..n).filter(|&q| f[q].is_finite()).collect();
    if sampled.is_empty() {
        return;
    }
    // Parabolas of the lower envelope (their vertices) and where each takes over.
    let mut vertices: Vec<usize> = Vec::with_capacity(sampled.len());
    let mut starts: Vec<f64> = Vec::with_capacity(sampled.len());
    // Where the parabola of vertex q (> p) falls below that of p.
    let meet = |f: &[f64], q: usize, p: usize| -> f64 {
        let (qf, pf) = (q as f64, p as f64);
        ((f[q] + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf))
    };
    for &q in &sampled {
        let mut s = f64::NEG_INFINITY;
        while let Some(&p) = vertices.last() {
            s = meet(f, q, p);
            if s <= *starts.last().unwrap_or(&f64::NEG_INFINITY) {
                vertices.pop();
                starts.pop();
                s = f64::NEG_INFINITY;
            } else {
                break;
            }
        }
        vertices.push(q);
        starts.push(s);
    }
    let values: Vec<f64> = {
        let mut k = 0;
        (0..n)
            .map(|p| {
                while k + 1 < starts.len() && starts[k + 1] <= p as f64 {
                    k += 1;
                }
                let q = vertices[k];
                let d = p as f64 - q as f64;
                d * d + f[q]
            })
            .collect()
    };
    f.copy_from_slice(&values);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(width: usize, height: usize, cx: f64, cy: f64, r: f64) -> Vec<bool> {
        (0..width * height)
            .map(|i| {
                let (x, y) = ((i % width) as f64 + 0.5, (i / width) as f64 + 0.5);
                (x - cx).powi(2) + (y - cy).powi(2) <= r * r
            })
            .collect()
    }

    #[test]
    fn distances_are_exact_euclidean() {
        let (w, h) = (23, 17);
        let mut targets = vec![false; w * h];
        for &(x, y) in &[(3usize, 4usize), (20, 1), (11, 15)] {
            targets[y * w + x] = true;
        }
        let d2 = squared_distances(&targets, w, h);
        for y in 0..h {
            for x in 0..w {
                let brute = [(3.0, 4.0), (20.0, 1.0), (11.0, 15.0)]
                    .iter()
                    .map(|(tx, ty)| (x as f64 - tx).powi(2) + (y as f64 - ty).powi(2))
                    .fold(f64::INFINITY, f64::min);
                assert_eq!(d2[y * w + x], brute, "{x} {y}");
            }
        }
        assert!(
            squared_distances(&vec![false; w * h], w, h)
                .iter()
                .all(|d| d.is_infinite())
        );
    }

    #[test]
    fn a_shifted_object_shows_in_the_iou_and_the_outline_offset() {
        let (w, h) = (200, 150);
        let render = disc(w, h, 100.0, 75.0, 50.0);
        let same = measure(&render, &render, w, h);
        assert_eq!(same.iou, Some(1.0));
        assert_eq!(same.boundary_offset_px, Some(0.0));
        assert!(!same.disagrees);
        // Grown by 4 px all round: every outline pixel about 4 px from the other.
        let grown = measure(&render, &disc(w, h, 100.0, 75.0, 54.0), w, h);
        let offset = grown.boundary_offset_px.unwrap();
        assert!((offset - 4.0).abs() < 0.75, "{offset}");
        let expected = (50.0f64 / 54.0).powi(2);
        assert!(
            (grown.iou.unwrap() - expected).abs() < 0.02,
            "{:?}",
            grown.iou
        );
        assert!(!grown.disagrees);
        // Off the stone by most of its width: disagrees.
        let shifted = measure(&render, &disc(w, h, 170.0, 75.0, 50.0), w, h);
        assert!(shifted.iou.unwrap() < 0.2, "{:?}", shifted.iou);
        assert!(shifted.disagrees);
        // An empty mask against an object: IoU 0, no outline to measure.
        let empty = measure(&render, &vec![false; w * h], w, h);
        assert_eq!(empty.iou, Some(0.0));
        assert_eq!(empty.boundary_offset_px, None);
        assert!(empty.disagrees);
        let nothing = measure(&vec![false; w * h], &vec![false; w * h], w, h);
        assert_eq!(nothing.iou, None);
        assert!(!nothing.disagrees);

        let overall = AlignmentOverall::of([("a", &same), ("b", &shifted), ("c", &grown)]).unwrap();
        assert_eq!(overall.photographs, 3);
        assert_eq!(overall.disagreeing, ["b"]);
        assert_eq!(overall.median_iou, grown.iou);
        assert_eq!(overall.min_iou, shifted.iou);
        assert!(AlignmentOverall::of([]).is_none());
    }
}
