//! COLMAP's binary model, as its mapper writes it by default (`cameras.bin`, `images.bin`;
//! little-endian, COLMAP's `reconstruction_io`):
//! - `cameras.bin`: `u64` count, then per camera `u32 CAMERA_ID`, `i32 MODEL_ID`,
//!   `u64 WIDTH`, `u64 HEIGHT` and the model's `f64` parameters;
//! - `images.bin`: `u64` count, then per image `u32 IMAGE_ID`, `f64 QW QX QY QZ TX TY TZ`,
//!   `u32 CAMERA_ID`, `NAME` as bytes ending in a NUL, `u64` count of 2D points and per point
//!   `f64 X, Y` and `u64 POINT3D_ID` (skipped).
//!
//! The same checks as the text reader's, named by byte offset; a count the rest of the file
//! cannot hold, or bytes after the last record, are refused before anything is allocated.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::InputError;
use crate::geometry::camera::CameraModel;

use super::{Camera, Image, Model, check_image, checked_camera};

/// COLMAP's camera models tcf does not read, by `MODEL_ID`, to name them.
const OTHER_MODELS: [(i32, &str); 6] = [
    (5, "OPENCV_FISHEYE"),
    (6, "FULL_OPENCV"),
    (7, "FOV"),
    (8, "SIMPLE_RADIAL_FISHEYE"),
    (9, "RADIAL_FISHEYE"),
    (10, "THIN_PRISM_FISHEYE"),
];

/// Bytes of an image record besides its name and points: id, pose, camera id, the name's
/// NUL and the point count.
const IMAGE_FIXED_BYTES: usize = 4 + 7 * 8 + 4 + 1 + 8;

/// Bytes of one 2D point of an image.
const POINT_BYTES: u64 = 3 * 8;

/// A cursor over a binary file's bytes, naming its offset in every error.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    file: &'a Path,
}

impl<'a> Reader<'a> {
    fn error(&self, at: usize, expected: String) -> InputError {
        InputError::new(self.file, format!("byte {at}"), expected)
    }

    fn left(&self) -> usize {
        self.bytes.len() - self.at
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], InputError> {
        if self.left() < n {
            return Err(self.error(
                self.at,
                format!(
                    "expected {what} ({n} bytes), found the end of the file ({} bytes left)",
                    self.left()
                ),
            ));
        }
        let bytes = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], InputError> {
        let mut out = [0; N];
        out.copy_from_slice(self.take(N, what)?);
        Ok(out)
    }

    fn u32(&mut self, what: &str) -> Result<u32, InputError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn i32(&mut self, what: &str) -> Result<i32, InputError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    fn u64(&mut self, what: &str) -> Result<u64, InputError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    fn f64(&mut self, what: &str) -> Result<f64, InputError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    /// A record count, refused where the rest of the file cannot hold that many records of
    /// at least `min_bytes` each.
    fn count(&mut self, what: &str, min_bytes: usize) -> Result<usize, InputError> {
        let at = self.at;
        let n = self.u64(&format!("the number of {what}"))?;
        let fits = (self.left() / min_bytes.max(1)) as u64;
        if n > fits {
            return Err(self.error(
                at,
                format!(
                    "expected a number of {what} the file's {} remaining bytes can hold \
                     (at most {fits}), found {n}",
                    self.left()
                ),
            ));
        }
        Ok(n as usize)
    }

    /// The end of the file, where no bytes are left over.
    fn end(&self, what: &str) -> Result<(), InputError> {
        if self.left() > 0 {
            return Err(self.error(
                self.at,
                format!(
                    "expected the end of the file after the last {what}, found {} more bytes",
                    self.left()
                ),
            ));
        }
        Ok(())
    }
}

/// Parses `cameras.bin`.
pub fn parse_cameras(bytes: &[u8], file: &Path) -> Result<BTreeMap<u32, Camera>, InputError> {
    let mut r = Reader { bytes, at: 0, file };
    // CAMERA_ID, MODEL_ID, WIDTH, HEIGHT and at least three parameters.
    let n = r.count("cameras", 4 + 4 + 8 + 8 + 3 * 8)?;
    let mut cameras = BTreeMap::new();
    for _ in 0..n {
        let start = r.at;
        let id = r.u32("CAMERA_ID")?;
        let model_at = r.at;
        let model_id = r.i32("MODEL_ID")?;
        let model = CameraModel::from_colmap_id(model_id).ok_or_else(|| {
            let known: Vec<String> = CameraModel::ALL
                .iter()
                .map(|m| format!("{} ({})", m.name(), m.colmap_id()))
                .collect();
            let found = OTHER_MODELS
                .iter()
                .find(|(k, _)| *k == model_id)
                .map_or(format!("{model_id}"), |(_, name)| {
                    format!("{model_id} ({name})")
                });
            r.error(
                model_at,
                format!(
                    "expected a camera model id ({}), found {found}",
                    known.join(", ")
                ),
            )
        })?;
        let size_at = r.at;
        let (width, height) = (r.u64("WIDTH")?, r.u64("HEIGHT")?);
        let (Ok(width), Ok(height)) = (u32::try_from(width), u32::try_from(height)) else {
            return Err(r.error(
                size_at,
                format!("expected an image size below 2^32 pixels, found {width} × {height}"),
            ));
        };
        let params = (0..model.parameter_count())
            .map(|_| r.f64(&format!("the parameters of {}", model.name())))
            .collect::<Result<Vec<_>, _>>()?;
        let camera = checked_camera(id, model, width, height, params)
            .map_err(|e| r.error(start, format!("camera {id}: {e}")))?;
        if cameras.insert(id, camera).is_some() {
            return Err(r.error(start, format!("expected a new CAMERA_ID, found {id} again")));
        }
    }
    r.end("camera")?;
    if cameras.is_empty() {
        return Err(InputError::new(
            file,
            "cameras",
            "expected at least one camera, found none",
        ));
    }
    Ok(cameras)
}

/// Parses `images.bin` (its 2D points skipped); `cameras` are `cameras.bin`'s.
pub fn parse_images(
    bytes: &[u8],
    file: &Path,
    cameras: &BTreeMap<u32, Camera>,
) -> Result<Vec<Image>, InputError> {
    let mut r = Reader { bytes, at: 0, file };
    let n = r.count("images", IMAGE_FIXED_BYTES)?;
    let mut images: Vec<Image> = Vec::with_capacity(n);
    for _ in 0..n {
        let start = r.at;
        let id = r.u32("IMAGE_ID")?;
        let mut q = [0.0; 4];
        for (value, name) in q.iter_mut().zip(["QW", "QX", "QY", "QZ"]) {
            *value = r.f64(name)?;
        }
        let mut t = [0.0; 3];
        for (value, name) in t.iter_mut().zip(["TX", "TY", "TZ"]) {
            *value = r.f64(name)?;
        }
        let camera_id = r.u32("CAMERA_ID")?;
        let name_at = r.at;
        let Some(length) = r.bytes[r.at..].iter().position(|&b| b == 0) else {
            return Err(r.error(
                name_at,
                "expected NAME ending in a NUL byte, found the end of the file".into(),
            ));
        };
        let name = std::str::from_utf8(r.take(length, "NAME")?)
            .map_err(|_| r.error(name_at, "expected NAME in UTF-8".into()))?
            .to_owned();
        r.take(1, "the NUL ending NAME")?;
        let points_at = r.at;
        let points = r.u64("the number of 2D points")?;
        let left = r.left() as u64;
        if points > left / POINT_BYTES {
            return Err(r.error(
                points_at,
                format!(
                    "expected a number of 2D points the file's {left} remaining bytes can hold, \
                     found {points}"
                ),
            ));
        }
        r.take((points * POINT_BYTES) as usize, "the 2D points")?;
        let image = Image {
            id,
            quaternion_wxyz: q,
            translation: t,
            camera_id,
            name,
        };
        check_image(&image, cameras, "cameras.bin", &images)
            .map_err(|e| r.error(start, format!("image {id}: {e}")))?;
        images.push(image);
    }
    r.end("image")?;
    if images.is_empty() {
        return Err(InputError::new(
            file,
            "images",
            "expected at least one image, found none",
        ));
    }
    Ok(images)
}

/// `cameras.bin` and `images.bin` of `model` as COLMAP writes them, each image without 2D
/// points.
pub fn encode(model: &Model) -> (Vec<u8>, Vec<u8>) {
    let mut cameras = (model.cameras.len() as u64).to_le_bytes().to_vec();
    for c in model.cameras.values() {
        cameras.extend(c.id.to_le_bytes());
        cameras.extend(c.model.colmap_id().to_le_bytes());
        cameras.extend(u64::from(c.width).to_le_bytes());
        cameras.extend(u64::from(c.height).to_le_bytes());
        for p in &c.params {
            cameras.extend(p.to_le_bytes());
        }
    }
    let mut images = (model.images.len() as u64).to_le_bytes().to_vec();
    for i in &model.images {
        images.extend(i.id.to_le_bytes());
        for v in i.quaternion_wxyz.iter().chain(&i.translation) {
            images.extend(v.to_le_bytes());
        }
        images.extend(i.camera_id.to_le_bytes());
        images.extend(i.name.as_bytes());
        images.push(0);
        images.extend(0u64.to_le_bytes());
    }
    (cameras, images)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`encode`], with `points` 2D points for the first image.
    fn encode_with_points(model: &Model, points: u64) -> (Vec<u8>, Vec<u8>) {
        let (cameras, mut images) = encode(model);
        let count = 8 + IMAGE_FIXED_BYTES - 8 + model.images[0].name.len();
        images[count..count + 8].copy_from_slice(&points.to_le_bytes());
        let bytes: Vec<u8> = (0..points)
            .flat_map(|k| {
                [
                    (k as f64).to_le_bytes(),
                    (2.0 * k as f64).to_le_bytes(),
                    u64::MAX.to_le_bytes(),
                ]
            })
            .flatten()
            .collect();
        images.splice(count + 8..count + 8, bytes);
        (cameras, images)
    }

    fn model() -> Model {
        let text = crate::io::colmap::tests::CAMERAS;
        let cameras = crate::io::colmap::parse_cameras(text, Path::new("c")).unwrap();
        let images = crate::io::colmap::parse_images(
            crate::io::colmap::tests::IMAGES,
            Path::new("i"),
            &cameras,
        )
        .unwrap();
        Model { cameras, images }
    }

    #[test]
    fn binary_models_read_as_their_text() {
        let model = model();
        let (cameras, images) = encode_with_points(&model, 3);
        let read = parse_cameras(&cameras, Path::new("cameras.bin")).unwrap();
        assert_eq!(read, model.cameras);
        let read = parse_images(&images, Path::new("images.bin"), &read).unwrap();
        assert_eq!(read, model.images);
    }

    #[test]
    fn malformed_binary_models_name_the_byte() {
        let model = model();
        let (cameras, images) = encode_with_points(&model, 2);
        let error = |r: Result<BTreeMap<u32, Camera>, InputError>| r.unwrap_err().to_string();
        let c = Path::new("cameras.bin");
        // Cut short, anywhere.
        for cut in [0, 5, 8, 12, 30, cameras.len() - 1] {
            let e = error(parse_cameras(&cameras[..cut], c));
            assert!(e.contains("cameras.bin: byte "), "{cut}: {e}");
            assert!(e.contains("expected"), "{cut}: {e}");
        }
        // A count the file cannot hold: refused before reading on.
        let mut huge = cameras.clone();
        huge[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        let e = error(parse_cameras(&huge, c));
        assert!(e.contains("byte 0: expected a number of cameras"), "{e}");
        // Bytes after the last record.
        let mut longer = cameras.clone();
        longer.push(7);
        let e = error(parse_cameras(&longer, c));
        assert!(
            e.contains("expected the end of the file after the last camera, found 1 more bytes"),
            "{e}"
        );
        // A fisheye model, named.
        let mut fisheye = cameras.clone();
        fisheye[12..16].copy_from_slice(&5i32.to_le_bytes());
        let e = error(parse_cameras(&fisheye, c));
        assert!(
            e.contains("byte 12: expected a camera model id (SIMPLE_PINHOLE (0)"),
            "{e}"
        );
        assert!(e.contains("found 5 (OPENCV_FISHEYE)"), "{e}");
        // A negative focal length, at the camera's first byte.
        let mut negative = cameras.clone();
        negative[32..40].copy_from_slice(&(-1.0f64).to_le_bytes());
        let e = error(parse_cameras(&negative, c));
        assert!(
            e.contains("byte 8: camera 1: expected positive focal lengths"),
            "{e}"
        );

        let cams = parse_cameras(&cameras, c).unwrap();
        let i = Path::new("images.bin");
        for cut in [0, 9, 40, 70, images.len() - 1] {
            let e = parse_images(&images[..cut], i, &cams)
                .unwrap_err()
                .to_string();
            assert!(e.contains("images.bin: byte "), "{cut}: {e}");
        }
        // An unknown camera, a non-unit quaternion: the image's first byte.
        let mut unknown = images.clone();
        unknown[8 + 60..8 + 64].copy_from_slice(&9u32.to_le_bytes());
        let e = parse_images(&unknown, i, &cams).unwrap_err().to_string();
        assert!(
            e.contains("byte 8: image 1: expected a CAMERA_ID listed in cameras.bin, found 9"),
            "{e}"
        );
        let mut tilted = images.clone();
        tilted[12..20].copy_from_slice(&2.0f64.to_le_bytes());
        let e = parse_images(&tilted, i, &cams).unwrap_err().to_string();
        assert!(e.contains("expected a unit quaternion"), "{e}");
        // Points the file cannot hold.
        let name_end = 8 + 64 + "a.jpg".len() + 1;
        let mut points = images.clone();
        points[name_end..name_end + 8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
        let e = parse_images(&points, i, &cams).unwrap_err().to_string();
        assert!(
            e.contains(&format!("byte {name_end}: expected a number of 2D points")),
            "{e}"
        );
    }
}
