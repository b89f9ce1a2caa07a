//! A dataset folder (SPEC §5) loaded for fitting and verification: the mesh and its
//! hierarchy, the cameras, per photograph its annotations, the starting control set and,
//! for synthetic data, the truth.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::DVec2;
use rayon::prelude::*;
use serde::Serialize;

use crate::error::{InputError, Result};
use crate::geometry::bvh::Bvh;
use crate::geometry::camera::PosedCamera;
use crate::geometry::mesh::Mesh;
use crate::io::image::{Photograph, decode_photograph, photograph_size};
use crate::io::mask::RasterMask;
use crate::io::{colmap, labelme, read_mesh};
use crate::project::Project;
use crate::render::scene::find_mesh;
use crate::tcf::ControlSet;

/// One photograph with what was drawn on it.
#[derive(Debug, Clone)]
pub struct Photo {
    /// The image NAME of images.txt.
    pub name: String,
    /// Its camera.
    pub camera: PosedCamera,
    /// The photograph file.
    pub image_path: PathBuf,
    /// The labelme file, if there is one.
    pub annotation_path: Option<PathBuf>,
    /// Vein strokes, pixels.
    pub strokes: Vec<Vec<DVec2>>,
    /// Labels of the lines in its labelme file not read as vein strokes.
    pub other_line_labels: Vec<String>,
    /// Object-outline polygons, pixels (none: the whole image).
    pub masks: Vec<Vec<DVec2>>,
    /// The object mask image under `masks/`, if there is one.
    pub mask_path: Option<PathBuf>,
    /// Its pixels.
    pub raster_mask: Option<Arc<RasterMask>>,
}

impl Photo {
    /// Reads the photograph, checking its size against its camera (from the header, before
    /// any pixel is decoded) and that it decodes whole.
    pub fn read_image(&self) -> Result<Photograph> {
        let bytes = crate::io::read_bytes(&self.image_path)?;
        let (width, height) = photograph_size(&bytes, &self.image_path)?;
        let (w, h) = (self.camera.intrinsics.width, self.camera.intrinsics.height);
        if (width, height) != (w, h) {
            return Err(InputError::new(
                &self.image_path,
                "image size",
                format!("expected {w} × {h} as in cameras.txt, found {width} × {height}"),
            )
            .into());
        }
        Ok(decode_photograph(&bytes, &self.image_path)?)
    }

    /// Whether `pixel` lies on the object as the masks say: inside the mask image, where
    /// there is one, and inside one of the outline polygons, where any is drawn (everywhere
    /// when there is neither).
    pub fn in_mask(&self, pixel: DVec2) -> bool {
        self.raster_mask.as_ref().is_none_or(|m| m.contains(pixel))
            && (self.masks.is_empty() || self.masks.iter().any(|m| inside_polygon(m, pixel)))
    }

    /// Whether the photograph has a mask of either kind.
    pub fn has_mask(&self) -> bool {
        self.raster_mask.is_some() || !self.masks.is_empty()
    }
}

/// Even–odd point-in-polygon test.
pub fn inside_polygon(polygon: &[DVec2], p: DVec2) -> bool {
    let mut inside = false;
    let n = polygon.len();
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// A loaded dataset.
pub struct Dataset {
    /// The folder.
    pub dir: PathBuf,
    /// Its settings.
    pub project: Project,
    /// The mesh.
    pub mesh: Mesh,
    /// Its hierarchy.
    pub bvh: Bvh,
    /// The photographs, in images.txt order.
    pub photos: Vec<Photo>,
    /// `controls.json`, the start of a fit, if present.
    pub start: Option<ControlSet>,
    /// `truth.json`, if present (synthetic data).
    pub truth: Option<ControlSet>,
    /// What the folder holds that no photograph uses.
    pub left_out: LeftOut,
}

impl Dataset {
    /// Vein strokes over all photographs.
    pub fn strokes(&self) -> usize {
        self.photos.iter().map(|p| p.strokes.len()).sum()
    }

    /// What the user is told where no photograph has a vein stroke: what was looked for
    /// and found; `None` where there are strokes.
    pub fn no_strokes_found(&self) -> Option<String> {
        if self.strokes() > 0 {
            return None;
        }
        let files = self
            .photos
            .iter()
            .filter(|p| p.annotation_path.is_some())
            .count();
        let mut labels: Vec<&str> = Vec::new();
        for label in self.photos.iter().flat_map(|p| &p.other_line_labels) {
            if !labels.contains(&label.as_str()) {
                labels.push(label);
            }
        }
        let vein = &self.project.vein_label;
        let found = if files == 0 {
            "no labelme file under annotations/ belongs to a posed photograph".to_owned()
        } else if labels.is_empty() {
            format!(
                "the {files} labelme files under annotations/ hold no line strip labelled {vein:?}"
            )
        } else {
            format!(
                "the {files} labelme files under annotations/ hold no line strip labelled \
                 {vein:?} (project.json → vein_label), only lines labelled {}",
                labels
                    .iter()
                    .map(|l| format!("{l:?}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        Some(format!("no vein strokes: {found}"))
    }
}

/// Files a dataset holds that the work leaves out, named so the user can tell.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct LeftOut {
    /// Photographs under `images/` the model does not pose (names relative to `images/`):
    /// the photogrammetry tool did not register them.
    pub unposed_photographs: Vec<String>,
    /// Labelme files under `annotations/` that belong to no posed photograph (relative to
    /// `annotations/`).
    pub annotations_without_photograph: Vec<String>,
    /// Mask images under `masks/` that belong to no posed photograph (relative to
    /// `masks/`).
    pub masks_without_photograph: Vec<String>,
}

/// Files under `root` (recursively) whose extension, lower-cased, is one of `extensions`,
/// relative to `root`, sorted; none when `root` is not a folder.
fn files_under(root: &Path, extensions: &[&str]) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, extensions: &[&str], out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(root, &path, extensions, out);
            } else if path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| extensions.contains(&e.to_ascii_lowercase().as_str()))
                && let Ok(relative) = path.strip_prefix(root)
            {
                out.push(relative.to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, extensions, &mut out);
    out.sort();
    out
}

/// Extensions of photographs and mask images.
const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// The labelme file of image `name`: `annotations/<name>` with the extension `.json`, and
/// the image's path relative to that file's folder.
pub fn annotation_paths(name: &str) -> (PathBuf, String) {
    let relative = Path::new("annotations").join(Path::new(name).with_extension("json"));
    let depth = Path::new(name).components().count();
    let image_path = format!("{}images/{name}", "../".repeat(depth));
    (relative, image_path)
}

/// The labelme file of image `name` in `dir`: `annotations/<name>.json` (the name's folders
/// kept), else `annotations/<file stem>.json`.
fn annotation_file(dir: &Path, name: &str) -> Option<PathBuf> {
    let (mirrored, _) = annotation_paths(name);
    let stem = Path::new(name)
        .file_stem()
        .map(|s| Path::new("annotations").join(Path::new(s).with_extension("json")));
    [Some(mirrored), stem]
        .into_iter()
        .flatten()
        .map(|p| dir.join(p))
        .find(|p| p.is_file())
}

/// The object mask image of image `name` in `dir`: `masks/<name>` with the extension `.png`,
/// `.jpg` or `.jpeg` (either case; the name's folders kept), else `masks/<file stem>.png`
/// and so on.
fn mask_file(dir: &Path, name: &str) -> Option<PathBuf> {
    let name = Path::new(name);
    let mirrored = Path::new("masks").join(name.with_extension(""));
    let stem = name.file_stem().map(|s| Path::new("masks").join(s));
    [Some(mirrored), stem]
        .into_iter()
        .flatten()
        .flat_map(|base| {
            IMAGE_EXTENSIONS
                .iter()
                .flat_map(|e| [e.to_string(), e.to_ascii_uppercase()])
                .map(move |e| dir.join(&base).with_extension(e))
        })
        .find(|p| p.is_file())
}

impl Dataset {
    /// Loads `dir`, checking every annotation file against its camera and decoding every
    /// photograph whole (each is read again where its pixels are needed).
    pub fn load(dir: &Path) -> Result<Self> {
        let project = Project::read_in(dir)?;
        let (model, model_files) = colmap::read_in(dir)?;
        let mesh = read_mesh(&find_mesh(dir)?)?;
        let bvh = Bvh::new(&mesh);
        let read_set = |name: &str| -> Result<Option<ControlSet>> {
            let path = dir.join(name);
            path.is_file().then(|| ControlSet::read(&path)).transpose()
        };
        let start = read_set("controls.json")?;
        let truth = read_set("truth.json")?;
        let mut photos = Vec::new();
        for image in &model.images {
            let Some(camera) = model.posed_camera(image) else {
                continue;
            };
            let relative =
                crate::io::checked_relative(&image.name, &model_files.images.to_string_lossy())?;
            let image_path = dir.join("images").join(&relative);
            if !image_path.is_file() {
                return Err(InputError::new(
                    &model_files.images,
                    format!("IMAGE_ID {}", image.id),
                    format!(
                        "expected the photograph {} that NAME names, found no such file",
                        image_path.display()
                    ),
                )
                .into());
            }
            let annotation_path = annotation_file(dir, &image.name);
            let (strokes, masks, other_line_labels) = match &annotation_path {
                Some(path) => {
                    let a = labelme::read(path, &project.vein_label)?;
                    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
                    if let (Some(aw), Some(ah)) = (a.width, a.height)
                        && (aw, ah) != (w, h)
                    {
                        return Err(InputError::new(
                            path,
                            "imageWidth, imageHeight",
                            format!(
                                "expected the {w} × {h} of camera {} in {}, found {aw} × {ah}",
                                image.camera_id,
                                model_files.cameras.display()
                            ),
                        )
                        .into());
                    }
                    (a.strokes, a.masks, a.other_line_labels)
                }
                None => (Vec::new(), Vec::new(), Vec::new()),
            };
            photos.push(Photo {
                name: image.name.clone(),
                mask_path: mask_file(dir, &image.name),
                camera,
                image_path,
                annotation_path,
                strokes,
                other_line_labels,
                masks,
                raster_mask: None,
            });
        }
        // Every photograph checked whole now, and every mask image read, before any work:
        // in order, so the first bad one is the one named.
        let raster_masks = photos
            .par_iter()
            .map(|photo| {
                photo.read_image()?;
                let (w, h) = (
                    photo.camera.intrinsics.width,
                    photo.camera.intrinsics.height,
                );
                photo
                    .mask_path
                    .as_ref()
                    .map(|path| RasterMask::read(path, w, h).map(Arc::new))
                    .transpose()
            })
            .collect::<Vec<Result<_>>>()
            .into_iter()
            .collect::<Result<Vec<_>>>()?;
        for (photo, mask) in photos.iter_mut().zip(raster_masks) {
            photo.raster_mask = mask;
        }
        let left_out = left_out(dir, &photos);
        Ok(Self {
            dir: dir.to_path_buf(),
            project,
            mesh,
            bvh,
            photos,
            start,
            truth,
            left_out,
        })
    }
}

/// The photographs, labelme files and mask images in `dir` that none of `photos` uses.
fn left_out(dir: &Path, photos: &[Photo]) -> LeftOut {
    let unused = |folder: &str, extensions: &[&str], used: &dyn Fn(&Photo) -> Option<PathBuf>| {
        let root = dir.join(folder);
        let used: Vec<PathBuf> = photos.iter().filter_map(used).collect();
        files_under(&root, extensions)
            .into_iter()
            .filter(|f| !used.contains(&root.join(f)))
            .map(|f| f.to_string_lossy().into_owned())
            .collect()
    };
    LeftOut {
        unposed_photographs: unused("images", &IMAGE_EXTENSIONS, &|p| Some(p.image_path.clone())),
        annotations_without_photograph: unused("annotations", &["json"], &|p| {
            p.annotation_path.clone()
        }),
        masks_without_photograph: unused("masks", &IMAGE_EXTENSIONS, &|p| p.mask_path.clone()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn annotation_files_mirror_image_names() {
        assert_eq!(
            annotation_paths("img_000.png"),
            (
                PathBuf::from("annotations/img_000.json"),
                "../images/img_000.png".into()
            )
        );
        assert_eq!(
            annotation_paths("north/a.b.jpg"),
            (
                PathBuf::from("annotations/north/a.b.json"),
                "../../images/north/a.b.jpg".into()
            )
        );
    }

    #[test]
    fn polygons_contain_their_inside() {
        let square = [
            DVec2::ZERO,
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 4.0),
            DVec2::new(0.0, 4.0),
        ];
        assert!(inside_polygon(&square, DVec2::new(1.0, 2.0)));
        assert!(!inside_polygon(&square, DVec2::new(5.0, 2.0)));
        assert!(!inside_polygon(&square, DVec2::new(-0.1, 2.0)));
    }
}
