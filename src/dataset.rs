//! A dataset folder (SPEC §5) loaded for fitting and verification: the mesh and its
//! hierarchy, the cameras, per photograph its annotations, the starting control set and,
//! for synthetic data, the truth.

use std::path::{Path, PathBuf};

use glam::DVec2;
use rayon::prelude::*;

use crate::error::{InputError, Result};
use crate::geometry::bvh::Bvh;
use crate::geometry::camera::PosedCamera;
use crate::geometry::mesh::Mesh;
use crate::io::image::{Photograph, decode_photograph, photograph_size};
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
    /// Object-outline polygons, pixels (none: the whole image).
    pub masks: Vec<Vec<DVec2>>,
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

    /// Whether `pixel` lies inside the object outline (everywhere when no mask is drawn).
    pub fn in_mask(&self, pixel: DVec2) -> bool {
        self.masks.is_empty() || self.masks.iter().any(|m| inside_polygon(m, pixel))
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
}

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

impl Dataset {
    /// Loads `dir`, checking every annotation file against its camera and decoding every
    /// photograph whole (each is read again where its pixels are needed).
    pub fn load(dir: &Path) -> Result<Self> {
        let project = Project::read_in(dir)?;
        let model_dir = colmap::find_model_dir(dir)?;
        let model = colmap::read(&model_dir)?;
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
            let relative = crate::io::checked_relative(&image.name, "images.txt")?;
            let image_path = dir.join("images").join(&relative);
            if !image_path.is_file() {
                return Err(InputError::new(
                    model_dir.join("images.txt"),
                    format!("IMAGE_ID {}", image.id),
                    format!(
                        "expected the photograph {} that NAME names, found no such file",
                        image_path.display()
                    ),
                )
                .into());
            }
            let annotation_path = annotation_file(dir, &image.name);
            let (strokes, masks) = match &annotation_path {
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
                                "expected the {w} × {h} of camera {} in cameras.txt, found {aw} × {ah}",
                                image.camera_id
                            ),
                        )
                        .into());
                    }
                    (a.strokes, a.masks)
                }
                None => (Vec::new(), Vec::new()),
            };
            photos.push(Photo {
                name: image.name.clone(),
                camera,
                image_path,
                annotation_path,
                strokes,
                masks,
            });
        }
        // Every photograph checked whole now, before any work: in order, so the first bad
        // one is the one named.
        photos
            .par_iter()
            .map(|photo| photo.read_image().map(drop))
            .collect::<Vec<Result<()>>>()
            .into_iter()
            .collect::<Result<()>>()?;
        Ok(Self {
            dir: dir.to_path_buf(),
            project,
            mesh,
            bvh,
            photos,
            start,
            truth,
        })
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
