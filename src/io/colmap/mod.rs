//! COLMAP's model (SPEC §5): `cameras.txt` and `images.txt`, or the binary `cameras.bin` and
//! `images.bin` COLMAP writes by default ([`binary`]); `points3D` is not needed. Where both
//! are in one folder the text is read and the binary must agree with it. Images are matched
//! to photographs by their `NAME`. The writer prints every number in its shortest
//! round-trip form, so a model written and read back is unchanged.

pub mod binary;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};

use crate::error::{InputError, Result};
use crate::geometry::camera::{CameraModel, Intrinsics, Pose, PosedCamera};

/// Largest accepted deviation of a quaternion's norm from 1 (COLMAP writes six
/// significant digits, so real files are off by ~1e-6); within it the quaternion is
/// normalised, beyond it the file is rejected.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// One line of `cameras.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// `CAMERA_ID`.
    pub id: u32,
    /// `MODEL`.
    pub model: CameraModel,
    /// `WIDTH`, pixels.
    pub width: u32,
    /// `HEIGHT`, pixels.
    pub height: u32,
    /// `PARAMS[]`, as many as the model has.
    pub params: Vec<f64>,
}

impl Camera {
    /// The camera's intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics::from_colmap(self.model, self.width, self.height, &self.params)
    }
}

/// The first line of an image's pair in `images.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// `IMAGE_ID`.
    pub id: u32,
    /// `QW QX QY QZ` as written (norm within 1e-3 of 1; [`Image::pose`] normalises).
    pub quaternion_wxyz: [f64; 4],
    /// `TX TY TZ`, mesh units.
    pub translation: [f64; 3],
    /// `CAMERA_ID`.
    pub camera_id: u32,
    /// `NAME`: the photograph's file name under `images/`.
    pub name: String,
}

impl Image {
    /// The world-to-camera pose, with the quaternion normalised.
    pub fn pose(&self) -> Pose {
        let [w, x, y, z] = self.quaternion_wxyz;
        Pose {
            rotation: DQuat::from_xyzw(x, y, z, w).normalize(),
            translation: DVec3::from_array(self.translation),
        }
    }
}

/// A COLMAP text model.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Model {
    /// Cameras by id.
    pub cameras: BTreeMap<u32, Camera>,
    /// Images in file order.
    pub images: Vec<Image>,
}

impl Model {
    /// The posed camera of an image (its camera exists: the reader checks).
    pub fn posed_camera(&self, image: &Image) -> Option<PosedCamera> {
        let camera = self.cameras.get(&image.camera_id)?;
        Some(PosedCamera {
            intrinsics: camera.intrinsics(),
            pose: image.pose(),
        })
    }

    /// The image with file name `name`.
    pub fn image(&self, name: &str) -> Option<&Image> {
        self.images.iter().find(|i| i.name == name)
    }
}

/// The folders a dataset's COLMAP model may be in, in order: the dataset itself, `sparse/`,
/// `sparse/0/`.
fn model_dirs(dataset: &Path) -> [PathBuf; 3] {
    [
        dataset.to_path_buf(),
        dataset.join("sparse"),
        dataset.join("sparse/0"),
    ]
}

/// Whether `dir` holds `cameras.EXT` and `images.EXT`.
fn has_model(dir: &Path, ext: &str) -> bool {
    dir.join(format!("cameras.{ext}")).is_file() && dir.join(format!("images.{ext}")).is_file()
}

/// The folder of the model [`read_in`] reads: the first of the dataset, `sparse/` and
/// `sparse/0/` with `cameras.txt` and `images.txt`, else the first with `cameras.bin` and
/// `images.bin`.
pub fn find_model_dir(dataset: &Path) -> Result<PathBuf> {
    let dirs = model_dirs(dataset);
    if let Some(dir) = ["txt", "bin"]
        .into_iter()
        .find_map(|ext| dirs.iter().find(|d| has_model(d, ext)))
    {
        return Ok(dir.clone());
    }
    // Name what was found of a model, if anything.
    let found: Vec<String> = dirs
        .iter()
        .flat_map(|d| {
            ["cameras.txt", "images.txt", "cameras.bin", "images.bin"]
                .into_iter()
                .map(move |f| d.join(f))
        })
        .filter(|f| f.is_file())
        .map(|f| f.strip_prefix(dataset).unwrap_or(&f).display().to_string())
        .collect();
    let found = if found.is_empty() {
        "found none".to_owned()
    } else {
        format!("found only {}", found.join(", "))
    };
    Err(InputError::new(
        dataset,
        "cameras, images",
        format!(
            "expected a COLMAP model, text (cameras.txt and images.txt) or binary (cameras.bin \
             and images.bin), in the folder, sparse/ or sparse/0/; {found}"
        ),
    )
    .into())
}

/// The files a dataset's model was read from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelFiles {
    /// `cameras.txt` or `cameras.bin`.
    pub cameras: PathBuf,
    /// `images.txt` or `images.bin`.
    pub images: PathBuf,
}

/// Reads a dataset's model ([`find_model_dir`]), with the files it was read from; where
/// it is text and a binary model is also in one of those folders, the two must agree.
pub fn read_in(dataset: &Path) -> Result<(Model, ModelFiles)> {
    let dir = find_model_dir(dataset)?;
    let binary = model_dirs(dataset)
        .into_iter()
        .find(|d| has_model(d, "bin"));
    let text = has_model(&dir, "txt");
    let model = match &binary {
        Some(binary) if text => read_checked(&dir, binary)?,
        Some(binary) => read_binary(binary)?,
        None => read_text(&dir)?,
    };
    let ext = if text { "txt" } else { "bin" };
    let files = ModelFiles {
        cameras: dir.join(format!("cameras.{ext}")),
        images: dir.join(format!("images.{ext}")),
    };
    Ok((model, files))
}

/// Reads the model in `dir`: `cameras.txt` and `images.txt` where they are (and then
/// `cameras.bin` and `images.bin` beside them, if there, must agree), else `cameras.bin` and
/// `images.bin`.
pub fn read(dir: &Path) -> Result<Model> {
    match (has_model(dir, "txt"), has_model(dir, "bin")) {
        (true, true) => read_checked(dir, dir),
        (false, true) => read_binary(dir),
        _ => read_text(dir),
    }
}

/// Reads `cameras.txt` and `images.txt` from `dir`.
fn read_text(dir: &Path) -> Result<Model> {
    let (cameras_path, images_path) = (dir.join("cameras.txt"), dir.join("images.txt"));
    let (cameras_text, images_text) = (
        crate::io::read_text(&cameras_path)?,
        crate::io::read_text(&images_path)?,
    );
    let cameras = parse_cameras(&cameras_text, &cameras_path)?;
    let images = parse_images(&images_text, &images_path, &cameras)?;
    Ok(Model { cameras, images })
}

/// Reads the text model in `text` and checks the binary one in `binary` against it.
fn read_checked(text: &Path, binary: &Path) -> Result<Model> {
    let model = read_text(text)?;
    let other = read_binary(binary)?;
    if let Some((kind, place, difference)) = disagreement(&model, &other) {
        let beside = if text == binary {
            format!("{kind}.bin beside it")
        } else {
            binary.join(format!("{kind}.bin")).display().to_string()
        };
        return Err(InputError::new(
            text.join(format!("{kind}.txt")),
            place,
            format!(
                "expected the model {beside} holds (where both are, the text is read and \
                 both must agree: remove the one that is out of date), found {difference}"
            ),
        )
        .into());
    }
    Ok(model)
}

/// Reads `cameras.bin` and `images.bin` from `dir`.
fn read_binary(dir: &Path) -> Result<Model> {
    let (cameras_path, images_path) = (dir.join("cameras.bin"), dir.join("images.bin"));
    let read = |path: &Path| {
        std::fs::read(path).map_err(|source| crate::error::Error::Read {
            path: path.to_path_buf(),
            source,
        })
    };
    let cameras = binary::parse_cameras(&read(&cameras_path)?, &cameras_path)?;
    let images = binary::parse_images(&read(&images_path)?, &images_path, &cameras)?;
    Ok(Model { cameras, images })
}

/// Relative agreement of a text model's numbers with the binary's: COLMAP writes its text
/// with 17 significant digits (exact), other tools with fewer.
const AGREEMENT: f64 = 1e-6;

/// Where the text model `text` and the binary `binary` differ, if anywhere: which files
/// (`cameras` or `images`), the place in the text and what differs.
fn disagreement(text: &Model, binary: &Model) -> Option<(&'static str, String, String)> {
    let close = |a: f64, b: f64| (a - b).abs() <= AGREEMENT * a.abs().max(b.abs()).max(1.0);
    let cameras = |place: String, what: String| Some(("cameras", place, what));
    for (id, c) in &text.cameras {
        let Some(b) = binary.cameras.get(id) else {
            return cameras(format!("camera {id}"), "a camera it does not have".into());
        };
        if c.model != b.model || (c.width, c.height) != (b.width, b.height) {
            return cameras(
                format!("camera {id}"),
                format!(
                    "{} {} × {} against its {} {} × {}",
                    c.model.name(),
                    c.width,
                    c.height,
                    b.model.name(),
                    b.width,
                    b.height
                ),
            );
        }
        if !c.params.iter().zip(&b.params).all(|(x, y)| close(*x, *y)) {
            return cameras(
                format!("camera {id}"),
                format!("parameters {:?} against its {:?}", c.params, b.params),
            );
        }
    }
    if let Some(id) = binary
        .cameras
        .keys()
        .find(|id| !text.cameras.contains_key(id))
    {
        return cameras("cameras".into(), format!("no camera {id}, which it has"));
    }
    let images = |place: String, what: String| Some(("images", place, what));
    for i in &text.images {
        let Some(b) = binary.image(&i.name) else {
            return images(
                format!("image {:?}", i.name),
                "an image it does not pose".into(),
            );
        };
        let pose = i.quaternion_wxyz.iter().chain(&i.translation);
        let other = b.quaternion_wxyz.iter().chain(&b.translation);
        if i.id != b.id
            || i.camera_id != b.camera_id
            || !pose.zip(other).all(|(x, y)| close(*x, *y))
        {
            return images(
                format!("image {:?}", i.name),
                format!(
                    "IMAGE_ID {}, pose {:?} {:?}, CAMERA_ID {} against its {}, {:?} {:?}, {}",
                    i.id,
                    i.quaternion_wxyz,
                    i.translation,
                    i.camera_id,
                    b.id,
                    b.quaternion_wxyz,
                    b.translation,
                    b.camera_id
                ),
            );
        }
    }
    if let Some(b) = binary.images.iter().find(|b| text.image(&b.name).is_none()) {
        return images(
            "images".into(),
            format!("no image {:?}, which it poses", b.name),
        );
    }
    None
}

/// Lines that are not comments or blank, with their 1-based numbers.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

fn number<T: std::str::FromStr>(
    field: Option<&str>,
    file: &Path,
    line: usize,
    what: &str,
) -> Result<T, InputError> {
    let field = field.ok_or_else(|| {
        InputError::new(
            file,
            format!("line {line}"),
            format!("expected {what}, found the end of the line"),
        )
    })?;
    field.parse().map_err(|_| {
        InputError::new(
            file,
            format!("line {line}"),
            format!("expected {what}, found {field:?}"),
        )
    })
}

/// The camera of these fields, or what was expected of them.
fn checked_camera(
    id: u32,
    model: CameraModel,
    width: u32,
    height: u32,
    params: Vec<f64>,
) -> Result<Camera, String> {
    if params.len() != model.parameter_count() {
        return Err(format!(
            "expected {} parameters for {}, found {}",
            model.parameter_count(),
            model.name(),
            params.len()
        ));
    }
    if width == 0 || height == 0 {
        return Err(format!(
            "expected a positive image size, found {width} × {height}"
        ));
    }
    if let Some(bad) = params.iter().find(|p| !p.is_finite()) {
        return Err(format!("expected finite parameters, found {bad}"));
    }
    let k = Intrinsics::from_colmap(model, width, height, &params);
    if !(k.fx > 0.0 && k.fy > 0.0) {
        return Err(format!(
            "expected positive focal lengths, found {} and {}",
            k.fx, k.fy
        ));
    }
    Ok(Camera {
        id,
        model,
        width,
        height,
        params,
    })
}

/// What was expected of `image` where it is not a valid image of the model: `cameras` are
/// the model's, read from `cameras_file`, `before` the images read before it.
fn check_image(
    image: &Image,
    cameras: &BTreeMap<u32, Camera>,
    cameras_file: &str,
    before: &[Image],
) -> Result<(), String> {
    let (q, t) = (image.quaternion_wxyz, image.translation);
    if image.name.is_empty() {
        return Err("expected NAME after CAMERA_ID, found none".into());
    }
    if q.iter().chain(&t).any(|v| !v.is_finite()) {
        return Err("expected finite QW QX QY QZ TX TY TZ".into());
    }
    let norm = DQuat::from_xyzw(q[1], q[2], q[3], q[0]).length();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(format!(
            "expected a unit quaternion QW QX QY QZ, found one of norm {norm}"
        ));
    }
    if !cameras.contains_key(&image.camera_id) {
        return Err(format!(
            "expected a CAMERA_ID listed in {cameras_file}, found {}",
            image.camera_id
        ));
    }
    if before
        .iter()
        .any(|i| i.id == image.id || i.name == image.name)
    {
        return Err(format!(
            "expected a new IMAGE_ID and NAME, found {} {:?} again",
            image.id, image.name
        ));
    }
    Ok(())
}

/// Parses `cameras.txt`.
pub fn parse_cameras(text: &str, file: &Path) -> Result<BTreeMap<u32, Camera>, InputError> {
    let mut cameras = BTreeMap::new();
    for (line, content) in data_lines(text) {
        let mut fields = content.split_ascii_whitespace();
        let id: u32 = number(fields.next(), file, line, "CAMERA_ID (an integer)")?;
        let model_name = fields.next().unwrap_or("");
        let model = CameraModel::from_name(model_name).ok_or_else(|| {
            let known: Vec<&str> = CameraModel::ALL.iter().map(|m| m.name()).collect();
            InputError::new(
                file,
                format!("line {line}"),
                format!(
                    "expected a camera model ({}), found {model_name:?}",
                    known.join(", ")
                ),
            )
        })?;
        let width: u32 = number(fields.next(), file, line, "WIDTH (pixels)")?;
        let height: u32 = number(fields.next(), file, line, "HEIGHT (pixels)")?;
        let params: Vec<f64> = fields
            .map(|f| number(Some(f), file, line, "a camera parameter"))
            .collect::<Result<_, _>>()?;
        let err = |expected: String| InputError::new(file, format!("line {line}"), expected);
        let camera = checked_camera(id, model, width, height, params).map_err(err)?;
        if cameras.insert(id, camera).is_some() {
            return Err(err(format!("expected a new CAMERA_ID, found {id} again")));
        }
    }
    if cameras.is_empty() {
        return Err(InputError::new(
            file,
            "cameras",
            "expected at least one camera, found none",
        ));
    }
    Ok(cameras)
}

/// Parses `images.txt`: pairs of lines, the image line and its (ignored) 2D points line.
/// The points line of the last image may be missing.
pub fn parse_images(
    text: &str,
    file: &Path,
    cameras: &BTreeMap<u32, Camera>,
) -> Result<Vec<Image>, InputError> {
    let mut images: Vec<Image> = Vec::new();
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.starts_with('#'))
        .collect();
    let mut k = 0;
    while k < lines.len() {
        let (line, content) = lines[k];
        if content.is_empty() {
            // A blank line where an image line is expected: tolerated (trailing blank lines).
            k += 1;
            continue;
        }
        k += 2; // the image line and its points line
        let mut fields = content.split_ascii_whitespace();
        let err = |expected: String| InputError::new(file, format!("line {line}"), expected);
        let id: u32 = number(fields.next(), file, line, "IMAGE_ID (an integer)")?;
        let mut q = [0.0f64; 4];
        for (value, name) in q.iter_mut().zip(["QW", "QX", "QY", "QZ"]) {
            *value = number(fields.next(), file, line, name)?;
        }
        let mut t = [0.0f64; 3];
        for (value, name) in t.iter_mut().zip(["TX", "TY", "TZ"]) {
            *value = number(fields.next(), file, line, name)?;
        }
        let camera_id: u32 = number(fields.next(), file, line, "CAMERA_ID (an integer)")?;
        let name = fields.collect::<Vec<_>>().join(" ");
        if name.is_empty() {
            return Err(err(
                "expected NAME after CAMERA_ID, found the end of the line".into(),
            ));
        }
        let image = Image {
            id,
            quaternion_wxyz: q,
            translation: t,
            camera_id,
            name,
        };
        check_image(&image, cameras, "cameras.txt", &images).map_err(err)?;
        images.push(image);
    }
    if images.is_empty() {
        return Err(InputError::new(
            file,
            "images",
            "expected at least one image, found none",
        ));
    }
    Ok(images)
}

/// `cameras.txt` for a model.
pub fn cameras_text(model: &Model) -> String {
    let mut out = String::from(
        "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    );
    let _ = writeln!(out, "# Number of cameras: {}", model.cameras.len());
    for c in model.cameras.values() {
        let _ = write!(out, "{} {} {} {}", c.id, c.model.name(), c.width, c.height);
        for p in &c.params {
            let _ = write!(out, " {p}");
        }
        out.push('\n');
    }
    out
}

/// `images.txt` for a model (with empty 2D point lines).
pub fn images_text(model: &Model) -> String {
    let mut out = String::from(
        "# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    let _ = writeln!(
        out,
        "# Number of images: {}, mean observations per image: 0",
        model.images.len()
    );
    for i in &model.images {
        let ([qw, qx, qy, qz], [tx, ty, tz]) = (i.quaternion_wxyz, i.translation);
        let _ = writeln!(
            out,
            "{} {qw} {qx} {qy} {qz} {tx} {ty} {tz} {} {}\n",
            i.id, i.camera_id, i.name
        );
    }
    out
}

/// Writes `cameras.txt` and `images.txt` into `dir`, each whole or not at all.
pub fn write(model: &Model, dir: &Path) -> Result<()> {
    crate::io::write_text(&dir.join("cameras.txt"), &cameras_text(model))?;
    crate::io::write_text(&dir.join("images.txt"), &images_text(model))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) const CAMERAS: &str = "# comment\n1 SIMPLE_RADIAL 800 1200 2395.65 400 600 -0.684122\n2 OPENCV 640 480 700 705 318 243 -0.28 0.07 0.001 -0.0005\n";
    pub(crate) const IMAGES: &str = "# comment\n1 0.842381 0.215061 0.44459 -0.215599 -2.67344 3.07749 0.697147 1 a.jpg\n213.271 57.3046 -1 210.994 70.689 5\n2 1 0 0 0 0 0 1 2 sub dir/b 2.png\n\n";

    #[test]
    fn reads_cameras_and_images() {
        let cameras = parse_cameras(CAMERAS, Path::new("cameras.txt")).unwrap();
        assert_eq!(cameras[&1].model, CameraModel::SimpleRadial);
        assert_eq!(cameras[&2].params.len(), 8);
        let images = parse_images(IMAGES, Path::new("images.txt"), &cameras).unwrap();
        assert_eq!(images.len(), 2);
        assert_eq!(images[1].name, "sub dir/b 2.png");
        assert!((images[0].pose().rotation.length() - 1.0).abs() < 1e-15);
        assert_eq!(images[1].pose().translation, DVec3::Z);
    }

    #[test]
    fn written_models_read_back_unchanged() {
        let cameras = parse_cameras(CAMERAS, Path::new("c")).unwrap();
        let images = parse_images(IMAGES, Path::new("i"), &cameras).unwrap();
        let model = Model { cameras, images };
        let cameras = parse_cameras(&cameras_text(&model), Path::new("c")).unwrap();
        let images = parse_images(&images_text(&model), Path::new("i"), &cameras).unwrap();
        assert_eq!(Model { cameras, images }, model);
    }

    #[test]
    fn a_binary_model_is_found_and_must_agree_with_the_text_beside_it() {
        let cameras = parse_cameras(CAMERAS, Path::new("c")).unwrap();
        let images = parse_images(IMAGES, Path::new("i"), &cameras).unwrap();
        let model = Model { cameras, images };
        let dir = tempfile::tempdir().unwrap();
        let sparse = dir.path().join("sparse");
        std::fs::create_dir(&sparse).unwrap();
        let (cameras_bin, images_bin) = binary::encode(&model);
        std::fs::write(sparse.join("cameras.bin"), &cameras_bin).unwrap();
        // Half a model: named.
        let e = find_model_dir(dir.path()).unwrap_err().to_string();
        assert!(e.contains("expected a COLMAP model, text"), "{e}");
        assert!(e.contains("found only sparse/cameras.bin"), "{e}");
        std::fs::write(sparse.join("images.bin"), &images_bin).unwrap();
        assert_eq!(find_model_dir(dir.path()).unwrap(), sparse);
        assert_eq!(read(&sparse).unwrap(), model);
        // Text beside it, agreeing: read; disagreeing: refused, the difference named.
        write(&model, &sparse).unwrap();
        assert_eq!(read(&sparse).unwrap(), model);
        let mut other = model.clone();
        other.cameras.get_mut(&2).unwrap().params[0] = 701.0;
        write(&other, &sparse).unwrap();
        let e = read(&sparse).unwrap_err().to_string();
        assert!(
            e.contains("cameras.txt: camera 2: expected the model cameras.bin"),
            "{e}"
        );
        assert!(e.contains("parameters [701.0"), "{e}");
        let mut fewer = model.clone();
        fewer.images.pop();
        write(&fewer, &sparse).unwrap();
        let e = read(&sparse).unwrap_err().to_string();
        assert!(
            e.contains("found no image \"sub dir/b 2.png\", which it poses"),
            "{e}"
        );
    }

    #[test]
    fn malformed_models_name_the_line() {
        let e = parse_cameras("1 FISHEYE 10 10 1 2 3\n", Path::new("cameras.txt"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cameras.txt: line 1: expected a camera model (SIMPLE_PINHOLE"),
            "{e}"
        );
        let e = parse_cameras("# x\n1 PINHOLE 10 10 1 2 3\n", Path::new("c"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2: expected 4 parameters for PINHOLE, found 3"),
            "{e}"
        );
        let e = parse_cameras("1 PINHOLE 10 ten 1 2 3 4\n", Path::new("c"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected HEIGHT"), "{e}");
        let e = parse_cameras("1 PINHOLE 10 10 -1 2 3 4\n", Path::new("c"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected positive focal lengths"), "{e}");
        let e = parse_cameras("# nothing\n", Path::new("c"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected at least one camera"), "{e}");
        let cameras = parse_cameras(CAMERAS, Path::new("c")).unwrap();
        let e = parse_images(
            "1 0.5 0.5 0.5 0.1 0 0 0 1 a.jpg\n\n",
            Path::new("images.txt"),
            &cameras,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("images.txt: line 1: expected a unit quaternion"),
            "{e}"
        );
        let e = parse_images("1 1 0 0 0 0 0 0 9 a.jpg\n\n", Path::new("i"), &cameras)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("expected a CAMERA_ID listed in cameras.txt, found 9"),
            "{e}"
        );
        let e = parse_images("1 1 0 0 0 0 0 0 1\n\n", Path::new("i"), &cameras)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected NAME"), "{e}");
        let e = parse_images("1 1 0 0 0 0 0\n", Path::new("i"), &cameras)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1: expected TZ"), "{e}");
        let e = parse_images(
            "1 1 0 0 0 0 0 0 1 a\n\n1 1 0 0 0 0 0 0 1 a\n",
            Path::new("i"),
            &cameras,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("line 3: expected a new IMAGE_ID"), "{e}");
    }
}
