//! Image files: photographs and renders written as 8-bit sRGB PNG or JPEG, grey auxiliary
//! images (8 or 16 bits), and photographs read back into linear RGB. Every write is whole
//! or not at all.

use std::path::Path;

use image::codecs::jpeg::JpegEncoder;
use image::{ImageEncoder, codecs::png::PngEncoder};
use rayon::prelude::*;

use crate::colour::{Rgb, linear_to_srgb8};
use crate::error::{InputError, Result};
use crate::io::{create_dir, write_atomically};

/// JPEG quality of written photographs (the 0–100 scale of libjpeg).
pub const JPEG_QUALITY: u8 = 95;

/// The image formats tcf writes, chosen by a file's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `.png`: lossless.
    Png,
    /// `.jpg` or `.jpeg`: baseline JPEG at [`JPEG_QUALITY`].
    Jpeg,
}

impl Format {
    /// The format named by `path`'s extension (case-insensitive).
    pub fn of(path: &Path) -> Result<Self> {
        let extension = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match extension.as_deref() {
            Some("png") => Ok(Self::Png),
            Some("jpg" | "jpeg") => Ok(Self::Jpeg),
            _ => Err(InputError::new(
                path,
                "file name",
                "expected an image name ending in .png, .jpg or .jpeg",
            )
            .into()),
        }
    }
}

/// Encodes 8-bit RGB samples as `format` into `w` (`quality` only for JPEG).
fn encode_into(
    w: impl std::io::Write,
    format: Format,
    quality: u8,
    width: u32,
    height: u32,
    samples: &[u8],
) -> std::io::Result<()> {
    match format {
        Format::Png => {
            PngEncoder::new(w).write_image(samples, width, height, image::ExtendedColorType::Rgb8)
        }
        Format::Jpeg => JpegEncoder::new_with_quality(w, quality).write_image(
            samples,
            width,
            height,
            image::ExtendedColorType::Rgb8,
        ),
    }
    .map_err(std::io::Error::other)
}

/// Encodes 8-bit RGB samples as `format` in memory (`quality` only for JPEG).
pub fn encode_rgb8(
    format: Format,
    quality: u8,
    width: u32,
    height: u32,
    samples: &[u8],
) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    encode_into(&mut bytes, format, quality, width, height, samples).map_err(|e| {
        crate::error::Error::Failed(format!("encoding a {width} × {height} image: {e}"))
    })?;
    Ok(bytes)
}

/// Writes linear colours as an 8-bit sRGB image in the format `path` names, creating its
/// folder.
pub fn write_srgb8(path: &Path, width: u32, height: u32, linear: &[Rgb]) -> Result<()> {
    let format = Format::of(path)?;
    if let Some(parent) = path.parent() {
        create_dir(parent)?;
    }
    let pixels: Vec<u8> = linear
        .par_iter()
        .flat_map_iter(|c| c.map(linear_to_srgb8))
        .collect();
    write_atomically(path, |w| {
        encode_into(w, format, JPEG_QUALITY, width, height, &pixels)
    })
}

/// Writes an 8-bit RGB PNG of already encoded samples, creating its folder if need be.
pub fn write_rgb8_png(path: &Path, width: u32, height: u32, samples: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent() {
        create_dir(parent)?;
    }
    write_atomically(path, |w| {
        encode_into(w, Format::Png, JPEG_QUALITY, width, height, samples)
    })
}

/// Writes a grey PNG of 8 or 16 bits per sample (the encoder takes 16-bit samples in
/// native byte order).
pub fn write_grey_png(
    path: &Path,
    width: u32,
    height: u32,
    samples: &[u16],
    sixteen: bool,
) -> Result<()> {
    let (bytes, kind): (Vec<u8>, _) = if sixteen {
        (
            samples.iter().flat_map(|v| v.to_ne_bytes()).collect(),
            image::ExtendedColorType::L16,
        )
    } else {
        (
            samples.iter().map(|&v| v.min(255) as u8).collect(),
            image::ExtendedColorType::L8,
        )
    };
    write_atomically(path, |w| {
        PngEncoder::new(w)
            .write_image(&bytes, width, height, kind)
            .map_err(std::io::Error::other)
    })
}

/// An 8-bit sRGB photograph, as read.
#[derive(Debug, Clone, PartialEq)]
pub struct Photograph {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Samples r, g, b per pixel, row-major from the top left.
    pub srgb8: Vec<u8>,
}

impl Photograph {
    /// The linear colour of pixel `(x, y)`.
    pub fn linear(&self, x: u32, y: u32) -> Rgb {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [0, 1, 2].map(|c| crate::colour::srgb8_to_linear(self.srgb8[i + c]))
    }
}

/// Reads a PNG or JPEG photograph (any bit depth or channel layout, converted to 8-bit RGB),
/// naming the file in errors.
pub fn read_photograph(path: &Path) -> Result<Photograph> {
    Ok(decode_photograph(&crate::io::read_bytes(path)?, path)?)
}

/// The width and height of a PNG or JPEG photograph from its header alone (no pixels are
/// decoded, so a decompression bomb costs nothing here).
pub fn photograph_size(bytes: &[u8], path: &Path) -> std::result::Result<(u32, u32), InputError> {
    image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| InputError::new(path, "image data", e.to_string()))?
        .into_dimensions()
        .map_err(|e| {
            InputError::new(
                path,
                "image header",
                format!("expected a PNG or JPEG image ({e})"),
            )
        })
}

/// Whether JPEG `bytes` end their last scan with the end-of-image marker (`FF D9`): the
/// entropy-coded data stuffs every `FF` byte, so neither marker occurs inside it, and an
/// embedded thumbnail's end comes before the image's scans.
fn jpeg_has_end(bytes: &[u8]) -> bool {
    let last = |marker: u8| bytes.windows(2).rposition(|w| w == [0xFF, marker]);
    matches!((last(0xDA), last(0xD9)), (Some(scan), Some(end)) if end > scan)
}

/// Decodes the bytes of a PNG or JPEG photograph read from `path` (named in errors). A
/// photograph must decode whole: the image crate's JPEG decoder fills a stream that ends
/// early with grey and carries on, so a JPEG must end its last scan with the end-of-image
/// marker and decode in strict mode, where a short or corrupt entropy-coded stream is an
/// error (PNG's decoder is strict already).
pub fn decode_photograph(bytes: &[u8], path: &Path) -> std::result::Result<Photograph, InputError> {
    if image::guess_format(bytes).ok() == Some(image::ImageFormat::Jpeg) {
        if !jpeg_has_end(bytes) {
            return Err(InputError::new(
                path,
                "image data",
                "expected a JPEG image that decodes whole, found no end-of-image marker after \
                 its last scan (the file is cut short)",
            ));
        }
        let options = zune_core::options::DecoderOptions::default()
            .set_strict_mode(true)
            .set_max_width(usize::MAX)
            .set_max_height(usize::MAX);
        zune_jpeg::JpegDecoder::new_with_options(
            zune_core::bytestream::ZCursor::new(bytes),
            options,
        )
        .decode()
        .map_err(|e| {
            InputError::new(
                path,
                "image data",
                format!("expected a JPEG image that decodes whole ({e})"),
            )
        })?;
    }
    let decoded = image::load_from_memory(bytes).map_err(|e| {
        InputError::new(
            path,
            "image data",
            format!("expected a PNG or JPEG image ({e})"),
        )
    })?;
    let rgb = decoded.to_rgb8();
    Ok(Photograph {
        width: rgb.width(),
        height: rgb.height(),
        srgb8: rgb.into_raw(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn photographs_round_trip_in_both_formats() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (8u32, 4u32);
        let linear: Vec<Rgb> = (0..w * h)
            .map(|i| {
                let v = f64::from(i) / f64::from(w * h);
                [v, 1.0 - v, 0.5]
            })
            .collect();
        let png = dir.path().join("a/b.png");
        write_srgb8(&png, w, h, &linear).unwrap();
        let back = read_photograph(&png).unwrap();
        assert_eq!((back.width, back.height), (w, h));
        for (i, c) in linear.iter().enumerate() {
            let x = back.linear(i as u32 % w, i as u32 / w);
            for k in 0..3 {
                assert_eq!(
                    crate::colour::linear_to_srgb8(x[k]),
                    crate::colour::linear_to_srgb8(c[k])
                );
            }
        }
        let jpeg = dir.path().join("c.JPG");
        write_srgb8(&jpeg, w, h, &linear).unwrap();
        let back = read_photograph(&jpeg).unwrap();
        assert_eq!((back.width, back.height), (w, h));
        assert!(write_srgb8(&dir.path().join("d.tif"), w, h, &linear).is_err());
    }

    #[test]
    fn a_photograph_cut_short_is_refused_in_both_formats() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (64u32, 48u32);
        let linear: Vec<Rgb> = (0..w * h)
            .map(|i| {
                let (x, y) = (f64::from(i % w), f64::from(i / w));
                [(0.3 * x).sin().abs(), (0.2 * y).cos().abs(), 0.5]
            })
            .collect();
        for name in ["whole.png", "whole.jpg"] {
            let path = dir.path().join(name);
            write_srgb8(&path, w, h, &linear).unwrap();
            let bytes = std::fs::read(&path).unwrap();
            assert!(decode_photograph(&bytes, &path).is_ok(), "{name}");
            assert_eq!(photograph_size(&bytes, &path).unwrap(), (w, h));
            // The header survives each cut; the pixels do not.
            for keep in [bytes.len() / 2, 3 * bytes.len() / 4, bytes.len() - 16] {
                let e = decode_photograph(&bytes[..keep], &path)
                    .map(|_| ())
                    .expect_err(&format!("{name} cut to {keep} bytes"));
                assert!(e.to_string().contains(name), "{e}");
                assert_eq!(photograph_size(&bytes[..keep], &path).unwrap(), (w, h));
            }
        }
    }

    #[test]
    fn a_broken_image_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("broken.png");
        std::fs::write(&path, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let e = read_photograph(&path).unwrap_err().to_string();
        assert!(
            e.contains("broken.png") && e.contains("expected a PNG or JPEG"),
            "{e}"
        );
    }
}
