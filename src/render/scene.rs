//! A scene folder (SPEC §5): the mesh, the COLMAP model of the cameras, the control set and
//! `project.json`, loaded and checked before any rendering starts.

use std::path::{Path, PathBuf};

use crate::error::{InputError, Result};
use crate::geometry::bvh::Bvh;
use crate::geometry::mesh::Mesh;
use crate::io::{colmap, read_mesh};
use crate::project::Project;
use crate::tcf::{ControlSet, Tcf};

use super::{Effects, Renderer};

/// A loaded scene.
pub struct Scene {
    /// The folder.
    pub dir: PathBuf,
    /// The mesh.
    pub mesh: Mesh,
    /// Its hierarchy.
    pub bvh: Bvh,
    /// The control set as read.
    pub controls: ControlSet,
    /// The compiled texture.
    pub tcf: Tcf,
    /// The cameras.
    pub model: colmap::Model,
    /// The settings.
    pub project: Project,
    /// The render effects.
    pub effects: Effects,
}

/// The mesh file of a dataset or scene folder: `mesh.obj` or `mesh.ply`.
pub fn find_mesh(dir: &Path) -> Result<PathBuf> {
    let candidates: Vec<PathBuf> = ["mesh.obj", "mesh.ply"]
        .iter()
        .map(|n| dir.join(n))
        .filter(|p| p.is_file())
        .collect();
    match candidates.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(InputError::new(
            dir,
            "mesh.obj, mesh.ply",
            "expected a mesh file in the folder, found none",
        )
        .into()),
        _ => Err(InputError::new(
            dir,
            "mesh.obj, mesh.ply",
            "expected one mesh file, found both",
        )
        .into()),
    }
}

impl Scene {
    /// Loads a scene folder with its control set (`controls.json`, or `controls` if given).
    pub fn load(dir: &Path, controls: Option<&Path>) -> Result<Self> {
        let project = Project::read_in(dir)?;
        let controls_path = controls.map_or_else(|| dir.join("controls.json"), Path::to_path_buf);
        let controls = ControlSet::read(&controls_path)?;
        let (model, _) = colmap::read_in(dir)?;
        let mesh = read_mesh(&find_mesh(dir)?)?;
        let bvh = Bvh::new(&mesh);
        let tcf = Tcf::new(&controls, project.pattern);
        let effects = Effects::from_photos(&project.photos);
        Ok(Self {
            dir: dir.to_path_buf(),
            mesh,
            bvh,
            controls,
            tcf,
            model,
            project,
            effects,
        })
    }

    /// The renderer of this scene.
    pub fn renderer(&self) -> Renderer<'_> {
        Renderer::new(&self.mesh, &self.bvh, &self.tcf, &self.effects)
    }
}
