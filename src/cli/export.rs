//! `tcf export`: the mesh with a control set's texture, for Blender, MeshLab or a browser.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::error::{InputError, Result};
use crate::export::{Atlas, ColouredMesh, MIN_CELL_PX};
use crate::geometry::mesh::Mesh;
use crate::io::{create_dir, read_mesh, write_atomically};
use crate::project::Project;
use crate::render::scene::find_mesh;
use crate::tcf::{ControlSet, Tcf};

/// Name of the glTF binary file written.
pub const GLB: &str = "textured.glb";

/// Name of the PLY file written.
pub const PLY: &str = "textured.ply";

/// The largest baked texture, texels a side (glTF viewers on phones stop at 8 192).
pub const MAX_TEXTURE_SIZE: u32 = 8192;

/// Arguments of `tcf export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The dataset or scene folder: its mesh (mesh.obj or mesh.ply) and project.json.
    #[arg(value_name = "DATASET")]
    pub dataset: PathBuf,
    /// The control set whose texture to put on the mesh (a fitted controls.json).
    #[arg(long, value_name = "C.json")]
    pub controls: PathBuf,
    /// Output folder: DIR/textured.glb and DIR/textured.ply.
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Also bake the texture into an N × N base-colour image in the .glb, each triangle in
    /// a cell of its own, so that the veins show however coarse the mesh (without it: the
    /// colour at the vertices, as fine as the mesh's vertex spacing).
    #[arg(long, value_name = "N")]
    pub texture_size: Option<u32>,
}

/// Writes `set`'s texture on `mesh` as DIR/textured.glb, with `atlas` (baked beforehand)
/// as its texture where given, and DIR/textured.ply with `with_ply`, each whole or not at
/// all.
pub fn export_to(
    mesh: &Mesh,
    tcf: &Tcf,
    atlas: Option<&Atlas>,
    output: &Path,
    with_ply: bool,
) -> Result<()> {
    let coloured = ColouredMesh::of(mesh, tcf);
    create_dir(output)?;
    write_atomically(&output.join(GLB), |w| w.write_all(&coloured.glb(atlas)))?;
    if with_ply {
        write_atomically(&output.join(PLY), |w| w.write_all(&coloured.ply()))?;
    }
    Ok(())
}

/// Runs `tcf export`.
pub fn run(args: &ExportArgs) -> Result<()> {
    crate::io::check_output(&args.dataset, &args.output)?;
    let project = Project::read_in(&args.dataset)?;
    let mesh = read_mesh(&find_mesh(&args.dataset)?)?;
    let set = ControlSet::read(&args.controls)?;
    let tcf = Tcf::new(&set, project.pattern);
    // Checked, as every input, before the work.
    let cells = args
        .texture_size
        .map(|n| {
            if n == 0 || n > MAX_TEXTURE_SIZE {
                return Err(InputError::new(
                    "command line",
                    "--texture-size",
                    format!("expected 1 to {MAX_TEXTURE_SIZE} texels, found {n}"),
                ));
            }
            let cell = Atlas::cell_px(n, mesh.triangles.len());
            if cell < MIN_CELL_PX {
                let needed = Atlas::bake_size(mesh.triangles.len());
                return Err(InputError::new(
                    "command line",
                    "--texture-size",
                    format!(
                        "expected a texture of at least {needed} texels a side for the mesh's \
                         {} triangles ({MIN_CELL_PX} a triangle), found {n}",
                        mesh.triangles.len()
                    ),
                ));
            }
            Ok(n)
        })
        .transpose()?;
    let atlas = cells.map(|n| Atlas::bake(&mesh, &tcf, n));
    export_to(&mesh, &tcf, atlas.as_ref(), &args.output, true)?;
    eprintln!(
        "wrote {} and {}",
        args.output.join(GLB).display(),
        args.output.join(PLY).display()
    );
    Ok(())
}
