//! Files at the boundary: every reader and writer of tcf lives here.

pub mod colmap;
pub mod image;
pub mod labelme;
pub mod mask;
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
///
/// Every record of the document must be a JSON object: serde would also read a struct
/// from an array of its fields in order (`[1, "vein", ["rotation"]]` as a project), which
/// no file SPEC describes is, so the document and every value `T` writes back as an
/// object must have been given as one.
pub fn parse_json<T: serde::de::DeserializeOwned + serde::Serialize>(
    text: &str,
    file: &Path,
) -> std::result::Result<T, crate::error::InputError> {
    // Malformed JSON is reported by the typed parse below, with the path it reached.
    let document: Option<serde_json::Value> = serde_json::from_str(text).ok();
    if let Some(found) = document.as_ref().filter(|d| !d.is_object()) {
        return Err(InputError::new(
            file,
            "line 1",
            format!("expected a JSON object {{ … }}, found {}", json_kind(found)),
        ));
    }
    let document = document.unwrap_or_default();
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let inner = e.inner();
        let place = if e.path().to_string() == "." {
            format!("line {}", inner.line())
        } else {
            format!("{} (line {})", e.path(), inner.line())
        };
        // A record given as an array fails on its length or its first field's type,
        // in serde's words for the type: say it in the file's.
        let given = at_path(&document, e.path());
        match given {
            Some(found @ serde_json::Value::Array(_))
                if inner.to_string().contains("expected struct") =>
            {
                InputError::new(
                    file,
                    place,
                    format!("expected a JSON object {{ … }}, found {}", json_kind(found)),
                )
            }
            _ => InputError::new(file, place, inner.to_string()),
        }
    })?;
    de.end()
        .map_err(|e| InputError::new(file, format!("line {}", e.line()), e.to_string()))?;
    let written = serde_json::to_value(&value).unwrap_or(serde_json::Value::Null);
    if let Some(place) = array_for_object(&written, &document, String::new()) {
        return Err(InputError::new(
            file,
            place,
            "expected a JSON object { … }, found an array",
        ));
    }
    Ok(value)
}

/// What a JSON value is, for messages: "an array", "a string", ….
fn json_kind(value: &serde_json::Value) -> &'static str {
    match value {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// The value at a deserializer's path in `document`, if it is there.
fn at_path<'a>(
    document: &'a serde_json::Value,
    path: &serde_path_to_error::Path,
) -> Option<&'a serde_json::Value> {
    use serde_path_to_error::Segment;
    path.iter()
        .try_fold(document, |value, segment| match segment {
            Segment::Seq { index } => value.get(*index),
            Segment::Map { key } => value.get(key),
            Segment::Enum { .. } | Segment::Unknown => Some(value),
        })
}

/// The JSON path (`control_points[0]`) of the first value that `written` (the parsed
/// record written back) has as an object and `given` (the document) as an array.
fn array_for_object(
    written: &serde_json::Value,
    given: &serde_json::Value,
    place: String,
) -> Option<String> {
    use serde_json::Value;
    let place_or_root = |place: String| if place.is_empty() { ".".into() } else { place };
    match (written, given) {
        (Value::Object(_), Value::Array(_)) => Some(place_or_root(place)),
        (Value::Object(w), Value::Object(g)) => w.iter().find_map(|(key, w)| {
            let inner = if place.is_empty() {
                key.clone()
            } else {
                format!("{place}.{key}")
            };
            g.get(key).and_then(|g| array_for_object(w, g, inner))
        }),
        (Value::Array(w), Value::Array(g)) => w
            .iter()
            .zip(g)
            .enumerate()
            .find_map(|(i, (w, g))| array_for_object(w, g, format!("{place}[{i}]"))),
        _ => None,
    }
}

/// Checks an output folder before any work: it must not be the input folder itself, whose
/// files (controls.json, project.json, …) the outputs would overwrite; it must be a folder
/// (or not exist yet) and writable, or under a writable folder where it does not exist.
/// Usage errors (exit status 2), found before anything is computed or written. The
/// temporary files of an earlier run that was killed ([`TEMPORARY_PREFIX`]…
/// [`TEMPORARY_SUFFIX`]) are removed from it.
pub fn check_output(input: &Path, output: &Path) -> Result<()> {
    let usage =
        |expected: String| -> Error { InputError::new("command line", "-o", expected).into() };
    let same = match (input.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(usage(format!(
            "expected an output folder other than the input folder {} (its files are inputs)",
            input.display()
        )));
    }
    if output.exists() && !output.is_dir() {
        return Err(usage(format!(
            "expected an output folder, found the file {}",
            output.display()
        )));
    }
    // The folder itself, or the nearest folder above it that exists, where it would be
    // created.
    let existing = output
        .ancestors()
        .map(|a| {
            if a.as_os_str().is_empty() {
                Path::new(".")
            } else {
                a
            }
        })
        .find(|a| a.exists())
        .unwrap_or(Path::new("."));
    if !existing.is_dir() {
        return Err(usage(format!(
            "expected an output folder, but {} is a file",
            existing.display()
        )));
    }
    temporary_in(existing).map_err(|e| {
        usage(format!(
            "expected an output folder tcf can write in: {}: {e}",
            existing.display()
        ))
    })?;
    if output.is_dir() {
        remove_temporaries(output);
    }
    Ok(())
}

/// Names of the temporary files outputs are written to before they are renamed into
/// place: `.tcf-XXXXXX.partial`.
pub const TEMPORARY_PREFIX: &str = ".tcf-";

/// See [`TEMPORARY_PREFIX`].
pub const TEMPORARY_SUFFIX: &str = ".partial";

/// A new temporary file in `dir`, removed when dropped.
fn temporary_in(dir: &Path) -> std::io::Result<tempfile::NamedTempFile> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(TEMPORARY_PREFIX).suffix(TEMPORARY_SUFFIX);
    // A finished output is an ordinary file (0666 less the umask), not a private temporary.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir)
}

/// Removes the temporary files a killed run left in `dir` (best effort: one that cannot
/// be removed is left, and is never mistaken for an output).
fn remove_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(TEMPORARY_PREFIX)
            && name.ends_with(TEMPORARY_SUFFIX)
            && entry.file_type().is_ok_and(|t| t.is_file())
        {
            let _ = std::fs::remove_file(entry.path());
        }
    }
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
    let file = temporary_in(dir).map_err(write_error)?;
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
