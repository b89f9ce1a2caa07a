//! Object masks as images (SPEC §5): `masks/<image stem>.png` (or `.jpg`, `.jpeg`), the
//! photograph's size, a pixel of the object wherever any colour channel is non-zero, as
//! photogrammetry tools write them. Held one bit a pixel.

use std::path::Path;

use glam::DVec2;

use crate::error::{InputError, Result};
use crate::io::image::{decode_photograph, photograph_size};

/// An object mask: which pixels of a photograph show the object.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RasterMask {
    width: u32,
    height: u32,
    /// Row-major from the top left, bit `i % 64` of word `i / 64` for pixel `i`.
    bits: Vec<u64>,
}

impl RasterMask {
    /// The mask of a `width` × `height` image whose pixel `(x, y)` is object where
    /// `object(x, y)`.
    pub fn from_fn(width: u32, height: u32, object: impl Fn(u32, u32) -> bool) -> Self {
        let n = width as usize * height as usize;
        let mut bits = vec![0u64; n.div_ceil(64)];
        for y in 0..height {
            for x in 0..width {
                if object(x, y) {
                    let i = y as usize * width as usize + x as usize;
                    bits[i / 64] |= 1 << (i % 64);
                }
            }
        }
        Self {
            width,
            height,
            bits,
        }
    }

    /// Reads the mask image at `path`, which must be `width` × `height` (the photograph's
    /// camera; checked from the header before any pixel is decoded) and decode whole.
    pub fn read(path: &Path, width: u32, height: u32) -> Result<Self> {
        let bytes = crate::io::read_bytes(path)?;
        let size = photograph_size(&bytes, path)?;
        if size != (width, height) {
            return Err(InputError::new(
                path,
                "image size",
                format!(
                    "expected a mask of its photograph's {width} × {height}, found {} × {}",
                    size.0, size.1
                ),
            )
            .into());
        }
        let image = decode_photograph(&bytes, path)?;
        let rgb = &image.srgb8;
        Ok(Self::from_fn(width, height, |x, y| {
            let i = 3 * (y as usize * width as usize + x as usize);
            rgb[i] | rgb[i + 1] | rgb[i + 2] != 0
        }))
    }

    /// Whether pixel `(x, y)` is object (outside the image: no).
    pub fn at(&self, x: u32, y: u32) -> bool {
        if x >= self.width || y >= self.height {
            return false;
        }
        let i = y as usize * self.width as usize + x as usize;
        self.bits[i / 64] >> (i % 64) & 1 == 1
    }

    /// Whether the image point `pixel` (COLMAP's convention: pixel `(x, y)` covers
    /// `[x, x + 1) × [y, y + 1)`) lies on the object.
    pub fn contains(&self, pixel: DVec2) -> bool {
        pixel.x >= 0.0
            && pixel.y >= 0.0
            && pixel.x < f64::from(self.width)
            && pixel.y < f64::from(self.height)
            && self.at(pixel.x as u32, pixel.y as u32)
    }

    /// Pixels of the object.
    pub fn count(&self) -> usize {
        self.bits.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Width and height, pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mask_image_reads_as_its_non_zero_pixels() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (37u32, 5u32);
        // Grey 0 background, one pixel only blue, a disc of white.
        let mut samples = vec![0u8; 3 * (w * h) as usize];
        let object = |x: u32, y: u32| (x as i32 - 20).pow(2) + (y as i32 - 2).pow(2) <= 4;
        for y in 0..h {
            for x in 0..w {
                let i = 3 * (y * w + x) as usize;
                if object(x, y) {
                    samples[i..i + 3].copy_from_slice(&[255, 255, 255]);
                }
            }
        }
        samples[3 * 2 + 2] = 1;
        let path = dir.path().join("m.png");
        crate::io::image::write_rgb8_png(&path, w, h, &samples).unwrap();
        let mask = RasterMask::read(&path, w, h).unwrap();
        for y in 0..h {
            for x in 0..w {
                assert_eq!(mask.at(x, y), object(x, y) || (x, y) == (2, 0), "{x} {y}");
            }
        }
        assert_eq!(mask.count(), 13 + 1);
        assert!(mask.contains(DVec2::new(20.99, 2.5)));
        assert!(!mask.contains(DVec2::new(23.0, 2.5)));
        assert!(!mask.contains(DVec2::new(-0.5, 0.5)));
        assert!(!mask.contains(DVec2::new(2.5, f64::from(h))));
        assert!(!mask.contains(DVec2::new(f64::NAN, 1.0)));
        // Another size than its photograph's: refused from the header, named.
        let e = RasterMask::read(&path, w, h + 1).unwrap_err().to_string();
        assert!(
            e.contains(
                "m.png: image size: expected a mask of its photograph's 37 × 6, found 37 × 5"
            ),
            "{e}"
        );
    }
}
