//! Files at the boundary: every reader and writer of tcf lives here.

pub mod colmap;
pub mod image;
pub mod labelme;
pub mod obj;
pub mod ply;
pub mod points;

use std::io::{BufWriter, Write};
use std::path::Path;

use crate::error::{Error, InputError, Result};

/// Reads a whole file, naming it in the error.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| Error::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a whole text file, naming it in the error.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| Error::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses one JSON document into `T`; a failure names `file`, the JSON path of the bad
/// value (such as `control_points[2].scale`) and its line, and what was expected.
pub fn parse_json<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
) -> std::result::Result<T, crate::error::InputError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let inner = e.inner();
        let place = if e.path().to_string() == "." {
            format!("line {}", inner.line())
        } else {
            format!("{} (line {})", e.path(), inner.line())
        };
        InputError::new(file, place, inner.to_string())
    })?;
    de.end()
        .map_err(|e| InputError::new(file, format!("line {}", e.line()), e.to_string()))?;
    Ok(value)
}

/// Refuses an output folder that is the input folder itself, whose files (controls.json,
/// project.json, …) the outputs would overwrite: inputs are never written to.
pub fn check_output(input: &Path, output: &Path) -> Result<()> {
    let same = match (input.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(InputError::new(
            "command line",
            "-o",
            format!(
                "expected an output folder other than the input folder {} (its files are inputs)",
                input.display()
            ),
        )
        .into());
    }
    Ok(())
}

/// Reads a mesh by its extension: `.obj` (Wavefront) or `.ply`, case-insensitive.
pub fn read_mesh(path: &Path) -> Result<crate::geometry::mesh::Mesh> {
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("obj") => obj::read(path),
        Some("ply") => ply::read(path),
        _ => Err(crate::error::InputError::new(
            path,
            "file name",
            "expected a mesh ending in .obj or .ply",
        )
        .into()),
    }
}

/// Writes `path` whole or not at all: the content goes to a temporary file in the same
/// folder, which is renamed over `path` only once it is complete and flushed. An
/// interrupted write leaves the old file (or none) in place.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let write_error = |source| Error::Write {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(".tcf-").suffix(".partial");
    // A finished output is an ordinary file (0666 less the umask), not a private temporary.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let file = builder.tempfile_in(dir).map_err(write_error)?;
    let mut writer = BufWriter::new(file);
    write(&mut writer).map_err(write_error)?;
    let file = writer
        .into_inner()
        .map_err(|e| write_error(e.into_error()))?;
    file.as_file().sync_all().map_err(write_error)?;
    file.persist(path).map_err(|e| write_error(e.error))?;
    Ok(())
}

/// An image NAME from `file` (images.txt) as a relative path that stays inside the folder
/// it is joined to: no root, no `..`.
pub fn checked_relative(name: &str, file: &str) -> Result<std::path::PathBuf> {
    let relative = Path::new(name);
    if name.is_empty()
        || relative.is_absolute()
        || relative
            .components()
            .any(|c| !matches!(c, std::path::Component::Normal(_)))
    {
        return Err(crate::error::InputError::new(
            file,
            format!("image {name:?}"),
            "expected a relative NAME inside the dataset",
        )
        .into());
    }
    Ok(relative.to_path_buf())
}

/// Writes `text` to `path`, whole or not at all.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomically(path, |w| w.write_all(text.as_bytes()))
}

/// Writes `value` as pretty-printed JSON ending in a newline, whole or not at all.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    // Serialising plain numbers, strings and maps cannot fail.
    write_text(
        path,
        &(serde_json::to_string_pretty(value).unwrap_or_default() + "\n"),
    )
}

/// Creates a folder (and its parents) for outputs.
pub fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|source| Error::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        std::fs::write(&path, "old").unwrap();
        let e = write_atomically(&path, |w| {
            w.write_all(b"half of the n")?;
            Err(std::io::Error::other("stopped"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("out.json"), "{e}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        write_text(&path, "new").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
