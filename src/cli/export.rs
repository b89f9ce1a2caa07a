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

/// The largest baked texture, texels a side.
pub const MAX_TEXTURE_SIZE: u32 = 8192;

/// The texture baked over a mesh's own texture coordinates unless `--texture-size` says
/// otherwise, texels a side.
pub const DEFAULT_UV_TEXTURE_SIZE: u32 = 2048;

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
    /// Bake the texture into an N × N base-colour image in the .glb: over the mesh's own
    /// texture coordinates where its file has them (OBJ `vt`, PLY `u v`, `s t` or
    /// `texture_u texture_v`; N 2048 unless given), else
    /// each triangle in a cell of its own, so that the veins show however coarse the mesh
    /// (without either: the colour at the vertices, as fine as the mesh's vertex spacing).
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
    let size_error = |expected: String| InputError::new("command line", "--texture-size", expected);
    if let Some(n) = args.texture_size
        && !(1..=MAX_TEXTURE_SIZE).contains(&n)
    {
        return Err(size_error(format!(
            "expected 1 to {MAX_TEXTURE_SIZE} texels, found {n}"
        ))
        .into());
    }
    let atlas = if mesh.texture_coordinates.is_some() {
        // The mesh's own layout: baked at the size asked for, or the default.
        Atlas::bake_uv(
            &mesh,
            &tcf,
            args.texture_size.unwrap_or(DEFAULT_UV_TEXTURE_SIZE),
        )
    } else if let Some(n) = args.texture_size {
        if Atlas::cell_px(n, mesh.triangles.len()) < MIN_CELL_PX {
            return Err(size_error(format!(
                "expected a texture of at least {} texels a side for the mesh's {} triangles \
                 ({MIN_CELL_PX} a triangle), found {n}",
                Atlas::bake_size(mesh.triangles.len()),
                mesh.triangles.len()
            ))
            .into());
        }
        Some(Atlas::bake(&mesh, &tcf, n))
    } else {
        None
    };
    export_to(&mesh, &tcf, atlas.as_ref(), &args.output, true)?;
    eprintln!(
        "wrote {} and {}",
        args.output.join(GLB).display(),
        args.output.join(PLY).display()
    );
    Ok(())
}
