//! PLY meshes (ASCII, binary little- and big-endian): the `vertex` element's `x y z`
//! (and `nx ny nz`, and texture coordinates `u v`, `s t` or `texture_u texture_v`, when
//! present), `face` lists (`vertex_indices` or `vertex_index`,
//! fanned into triangles) and `tristrips` lists (strips split at −1, alternating winding).
//! Other elements and properties are read past. Errors name the header line, the body line
//! (ASCII) or the byte offset (binary).

use std::path::Path;

use glam::{DVec2, DVec3};

use crate::error::{InputError, Result};
use crate::geometry::mesh::{Mesh, TextureCoordinates};

/// Vertex property pairs read as texture coordinates (u, v), the first pair present:
/// MeshLab and Open3D write `s t` or `texture_u texture_v`, others `u v`.
const TEXTURE_COORDINATE_NAMES: [[&str; 2]; 3] =
    [["u", "v"], ["s", "t"], ["texture_u", "texture_v"]];

/// Reads a PLY file.
pub fn read(path: &Path) -> Result<Mesh> {
    Ok(parse(&crate::io::read_bytes(path)?, path)?)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    BinaryLittle,
    BinaryBig,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// Where the body's values come from.
struct Body<'a> {
    file: &'a Path,
    format: Format,
    bytes: &'a [u8],
    /// Byte offset of the next value (binary) or of the next unread text.
    offset: usize,
    /// Current body line, for ASCII errors (1-based file line).
    line: usize,
    tokens: std::vec::IntoIter<&'a str>,
}

impl<'a> Body<'a> {
    fn place(&self) -> String {
        match self.format {
            Format::Ascii => format!("line {}", self.line),
            _ => format!("byte {}", self.offset),
        }
    }

    fn error(&self, expected: impl Into<String>) -> InputError {
        InputError::new(self.file, self.place(), expected)
    }

    /// Moves to the next ASCII line holding values (one element instance per line).
    fn next_ascii_line(&mut self, what: &str) -> Result<(), InputError> {
        loop {
            if self.offset >= self.bytes.len() {
                return Err(self.error(format!("unexpected end of file, expected {what}")));
            }
            let rest = &self.bytes[self.offset..];
            let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            self.offset += end + 1;
            self.line += 1;
            let text = std::str::from_utf8(&rest[..end])
                .map_err(|_| self.error("expected text, found binary data"))?;
            let tokens: Vec<&'a str> = text.split_ascii_whitespace().collect();
            if !tokens.is_empty() {
                self.tokens = tokens.into_iter();
                return Ok(());
            }
        }
    }

    fn value(&mut self, kind: Scalar, what: &str) -> Result<f64, InputError> {
        if self.format == Format::Ascii {
            let token = self
                .tokens
                .next()
                .ok_or_else(|| self.error(format!("expected {what}, found the end of the line")))?;
            let v: f64 = token
                .parse()
                .map_err(|_| self.error(format!("expected {what} as a number, found {token:?}")))?;
            return Ok(v);
        }
        let size = kind.size();
        let Some(raw) = self.bytes.get(self.offset..self.offset + size) else {
            return Err(self.error(format!("unexpected end of file, expected {what}")));
        };
        self.offset += size;
        let mut b = [0u8; 8];
        b[..size].copy_from_slice(raw);
        if self.format == Format::BinaryBig {
            b[..size].reverse();
        }
        Ok(match kind {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F64 => f64::from_le_bytes(b),
        })
    }
}

/// Parses a PLY file's bytes; `file` names it in errors.
pub fn parse(bytes: &[u8], file: &Path) -> Result<Mesh, InputError> {
    let (format, elements, body_start, header_lines) = parse_header(bytes, file)?;
    let mut body = Body {
        file,
        format,
        bytes,
        offset: body_start,
        line: header_lines,
        tokens: Vec::new().into_iter(),
    };
    let mut positions: Vec<DVec3> = Vec::new();
    let mut normals: Vec<DVec3> = Vec::new();
    let mut has_normals = false;
    let mut uvs: Vec<DVec2> = Vec::new();
    let mut has_uvs = false;
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut list: Vec<i64> = Vec::new();
    for element in &elements {
        let is_vertex = element.name == "vertex";
        let position_slots = ["x", "y", "z"].map(|n| slot(element, n));
        let normal_slots = ["nx", "ny", "nz"].map(|n| slot(element, n));
        // Texture coordinates under any of the names tools write them with.
        let uv_slots = TEXTURE_COORDINATE_NAMES
            .iter()
            .map(|names| names.map(|n| slot(element, n)))
            .find(|slots| slots.iter().all(Option::is_some))
            .unwrap_or([None, None]);
        if is_vertex {
            if position_slots.iter().any(Option::is_none) {
                return Err(InputError::new(
                    file,
                    "header",
                    "expected vertex properties x, y and z",
                ));
            }
            has_normals = normal_slots.iter().all(Option::is_some);
            has_uvs = uv_slots.iter().all(Option::is_some);
            // Never trust a count beyond what the file could hold.
            positions.reserve(element.count.min(bytes.len()));
        }
        // A binary element without properties takes no bytes, whatever its count (which
        // would otherwise be counted through one by one, up to 2⁶⁴).
        if format != Format::Ascii && element.properties.is_empty() {
            continue;
        }
        for instance in 0..element.count {
            if format == Format::Ascii {
                body.next_ascii_line(&format!("{} {instance}", element.name))?;
            }
            let mut xyz = [0.0; 3];
            let mut nxyz = [0.0; 3];
            let mut uv = [0.0; 2];
            for (p, property) in element.properties.iter().enumerate() {
                match property {
                    Property::Scalar(name, kind) => {
                        let v = body.value(
                            *kind,
                            &format!("{} {instance} property {name}", element.name),
                        )?;
                        if is_vertex {
                            for c in 0..3 {
                                if position_slots[c] == Some(p) {
                                    if !v.is_finite() {
                                        return Err(body.error(format!("expected a finite {name} for vertex {instance}, found {v}")));
                                    }
                                    xyz[c] = v;
                                }
                                if normal_slots[c] == Some(p) {
                                    nxyz[c] = if v.is_finite() { v } else { 0.0 };
                                }
                            }
                            for c in 0..2 {
                                if uv_slots[c] == Some(p) {
                                    uv[c] = if v.is_finite() { v } else { 0.0 };
                                }
                            }
                        }
                    }
                    Property::List(name, count_kind, item_kind) => {
                        let what = format!("{} {instance} list {name}", element.name);
                        let count = body.value(*count_kind, &what)?;
                        if !(0.0..=1e9).contains(&count) || count.fract() != 0.0 {
                            return Err(body.error(format!(
                                "expected a list length for {what}, found {count}"
                            )));
                        }
                        list.clear();
                        for _ in 0..count as usize {
                            let v = body.value(*item_kind, &what)?;
                            if v.fract() != 0.0 {
                                return Err(body.error(format!(
                                    "expected integer indices in {what}, found {v}"
                                )));
                            }
                            list.push(v as i64);
                        }
                        let vertex_count = positions.len();
                        let check = |i: i64| {
                            if i < 0 || i as usize >= vertex_count {
                                Err(body.error(format!(
                                    "vertex index {i} in {what} is out of range (0 to {})",
                                    vertex_count.saturating_sub(1)
                                )))
                            } else {
                                Ok(i as u32)
                            }
                        };
                        let is_indices = name == "vertex_indices" || name == "vertex_index";
                        if element.name == "face" && is_indices {
                            if list.len() < 3 {
                                return Err(body.error(format!(
                                    "expected a face of at least 3 vertices in {what}, found {}",
                                    list.len()
                                )));
                            }
                            for k in 1..list.len() - 1 {
                                push_triangle(
                                    &mut triangles,
                                    [check(list[0])?, check(list[k])?, check(list[k + 1])?],
                                );
                            }
                        } else if element.name == "tristrips" && is_indices {
                            for strip in list.split(|&i| i < 0) {
                                for k in 2..strip.len() {
                                    let (a, b, c) = (
                                        check(strip[k - 2])?,
                                        check(strip[k - 1])?,
                                        check(strip[k])?,
                                    );
                                    // Every other triangle of a strip is wound the other way.
                                    push_triangle(
                                        &mut triangles,
                                        if k % 2 == 0 { [a, b, c] } else { [b, a, c] },
                                    );
                                }
                            }
                        }
                    }
                }
            }
            if is_vertex {
                positions.push(DVec3::from_array(xyz));
                if has_normals {
                    normals.push(DVec3::from_array(nxyz).normalize_or_zero());
                }
                if has_uvs {
                    uvs.push(DVec2::from_array(uv));
                }
            }
            if format == Format::Ascii && body.tokens.len() > 0 {
                return Err(body.error(format!(
                    "expected the end of {} {instance}, found more values",
                    element.name
                )));
            }
        }
    }
    if triangles.is_empty() {
        return Err(InputError::new(
            file,
            "faces",
            "expected at least one triangle, found none",
        ));
    }
    let texture_coordinates = has_uvs.then(|| TextureCoordinates {
        uvs,
        triangles: triangles.clone(),
    });
    if has_normals && normals.iter().all(|n| *n != DVec3::ZERO) {
        return Ok(Mesh {
            positions,
            normal_triangles: triangles.clone(),
            triangles,
            normals,
            texture_coordinates,
        });
    }
    Ok(Mesh {
        texture_coordinates,
        ..Mesh::with_computed_normals(positions, triangles)
    })
}

/// Adds a triangle unless two of its corners are the same vertex (no surface; strips use
/// such triangles to join).
fn push_triangle(triangles: &mut Vec<[u32; 3]>, t: [u32; 3]) {
    if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
        triangles.push(t);
    }
}

fn slot(element: &Element, name: &str) -> Option<usize> {
    element
        .properties
        .iter()
        .position(|p| matches!(p, Property::Scalar(n, _) if n == name))
}

type Header = (Format, Vec<Element>, usize, usize);

fn parse_header(bytes: &[u8], file: &Path) -> Result<Header, InputError> {
    let mut offset = 0;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut line_number = 0;
    loop {
        let rest = &bytes[offset.min(bytes.len())..];
        let Some(end) = rest.iter().position(|&b| b == b'\n') else {
            return Err(InputError::new(
                file,
                "header",
                "expected `end_header`, found the end of the file",
            ));
        };
        line_number += 1;
        offset += end + 1;
        let err = |expected: String| InputError::new(file, format!("line {line_number}"), expected);
        let line = std::str::from_utf8(&rest[..end])
            .map_err(|_| err("expected a PLY header line, found binary data".into()))?;
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        if line_number == 1 {
            if words != ["ply"] {
                return Err(err(format!("expected `ply` (a PLY file), found {line:?}")));
            }
            continue;
        }
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, "1.0"] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::BinaryLittle,
                    "binary_big_endian" => Format::BinaryBig,
                    other => {
                        return Err(err(format!(
                            "expected format ascii, binary_little_endian or binary_big_endian, found {other:?}"
                        )));
                    }
                })
            }
            ["element", name, count] => {
                let count = count
                    .parse()
                    .map_err(|_| err(format!("expected an element count, found {count:?}")))?;
                elements.push(Element {
                    name: (*name).to_owned(),
                    count,
                    properties: Vec::new(),
                });
            }
            ["property", "list", count_type, item_type, name] => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| err("expected `element` before `property`".into()))?;
                let scalar = |t: &str| {
                    Scalar::parse(t).ok_or_else(|| err(format!("expected a PLY type, found {t:?}")))
                };
                element.properties.push(Property::List(
                    (*name).to_owned(),
                    scalar(count_type)?,
                    scalar(item_type)?,
                ));
            }
            ["property", kind, name] => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| err("expected `element` before `property`".into()))?;
                let kind = Scalar::parse(kind)
                    .ok_or_else(|| err(format!("expected a PLY type, found {kind:?}")))?;
                element
                    .properties
                    .push(Property::Scalar((*name).to_owned(), kind));
            }
            ["end_header"] => break,
            _ => {
                return Err(err(format!(
                    "expected a PLY header statement, found {line:?}"
                )));
            }
        }
    }
    let format =
        format.ok_or_else(|| InputError::new(file, "header", "expected a `format` line"))?;
    Ok((format, elements, offset, line_number))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "ply\nformat FORMAT 1.0\ncomment a square\nelement vertex 4\nproperty float x\nproperty float y\nproperty double z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";

    fn binary(big: bool) -> Vec<u8> {
        let mut out = HEADER
            .replace(
                "FORMAT",
                if big {
                    "binary_big_endian"
                } else {
                    "binary_little_endian"
                },
            )
            .into_bytes();
        for (x, y) in [(0.0f32, 0.0f32), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] {
            let push4 = |out: &mut Vec<u8>, b: [u8; 4]| {
                out.extend(if big {
                    b.iter().rev().copied().collect::<Vec<_>>()
                } else {
                    b.to_vec()
                })
            };
            push4(&mut out, x.to_le_bytes());
            push4(&mut out, y.to_le_bytes());
            let z = 2.5f64.to_le_bytes();
            out.extend(if big {
                z.iter().rev().copied().collect::<Vec<_>>()
            } else {
                z.to_vec()
            });
            out.push(200);
        }
        out.push(4);
        for i in [0i32, 1, 2, 3] {
            out.extend(if big {
                i.to_be_bytes()
            } else {
                i.to_le_bytes()
            });
        }
        out
    }

    #[test]
    fn vertex_texture_coordinates_are_kept_under_any_of_their_names() {
        for (u, v) in [("u", "v"), ("s", "t"), ("texture_u", "texture_v")] {
            let text = format!(
                "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                 property float z\nproperty float {u}\nproperty float {v}\nelement face 1\n\
                 property list uchar int vertex_indices\nend_header\n\
                 0 0 0 0 0\n1 0 0 1 0\n0 1 0 0 0.5\n3 0 1 2\n"
            );
            let mesh = parse(text.as_bytes(), Path::new("m.ply")).unwrap();
            let uv = mesh.texture_coordinates.expect(u);
            assert_eq!(uv.uvs, [DVec2::ZERO, DVec2::X, DVec2::new(0.0, 0.5)]);
            assert_eq!(uv.triangles, mesh.triangles);
        }
        let bare = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                    property float z\nproperty float u\nelement face 1\n\
                    property list uchar int vertex_indices\nend_header\n0 0 0 0\n1 0 0 1\n0 1 0 0\n3 0 1 2\n";
        let mesh = parse(bare.as_bytes(), Path::new("m.ply")).unwrap();
        assert!(mesh.texture_coordinates.is_none());
    }

    #[test]
    fn ascii_and_both_binaries_agree() {
        let ascii = HEADER.replace("FORMAT", "ascii")
            + "0 0 2.5 200\n1 0 2.5 200\n1 1 2.5 200\n0 1 2.5 200\n4 0 1 2 3\n";
        let a = parse(ascii.as_bytes(), Path::new("a.ply")).unwrap();
        let le = parse(&binary(false), Path::new("le.ply")).unwrap();
        let be = parse(&binary(true), Path::new("be.ply")).unwrap();
        assert_eq!(a.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(a.positions[2], DVec3::new(1.0, 1.0, 2.5));
        assert_eq!(a, le);
        assert_eq!(a, be);
    }

    #[test]
    fn tristrips_alternate_and_restart() {
        let text = "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nelement tristrips 1\nproperty list int int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n2 2 0\n7 0 1 2 3 -1 3 4\n";
        let mesh = parse(text.as_bytes(), Path::new("s.ply")).unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [2, 1, 3]]);
        assert_eq!(mesh.face_normal(0), DVec3::Z);
        assert_eq!(mesh.face_normal(1), DVec3::Z);
    }

    #[test]
    fn an_element_without_properties_takes_no_time_whatever_its_count() {
        // Found by fuzzing: the count of an empty binary element was counted through.
        let mut bytes = binary(false);
        let at = bytes.windows(10).position(|w| w == b"end_header").unwrap();
        bytes.splice(
            at..at,
            b"element nothing 18446744073709551615\n".iter().copied(),
        );
        let mesh = parse(&bytes, Path::new("m.ply")).unwrap();
        assert_eq!(mesh.triangles.len(), 2);
    }

    #[test]
    fn broken_files_name_the_place() {
        let ascii = HEADER.replace("FORMAT", "ascii");
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (b"plx\n".to_vec(), "line 1: expected `ply`"),
            (
                b"ply\nformat ascii 1.0\n".to_vec(),
                "header: expected `end_header`",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n".to_vec(),
                "line 4: expected a PLY type",
            ),
            (
                b"ply\nelement vertex 0\nend_header\n".to_vec(),
                "expected a `format` line",
            ),
            (
                (ascii.clone() + "0 0 2.5 200\n1 0\n").into_bytes(),
                "line 13: expected vertex 1 property z",
            ),
            (
                (ascii.clone() + "0 0 2.5 200\n1 0 nan 1\n1 1 2.5 200\n0 1 2.5 200\n4 0 1 2 3\n")
                    .into_bytes(),
                "line 13: expected a finite z",
            ),
            (
                (ascii.clone() + "0 0 2.5 200\n1 0 2.5 200\n1 1 2.5 200\n0 1 2.5 200\n4 0 1 2 9\n")
                    .into_bytes(),
                "vertex index 9 in face 0 list vertex_indices is out of range",
            ),
            (
                (ascii.clone() + "0 0 2.5 200\n1 0 2.5 200\n1 1 2.5 200\n0 1 2.5 200\n2 0 1\n")
                    .into_bytes(),
                "expected a face of at least 3 vertices",
            ),
            (
                (ascii.clone() + "0 0 2.5 200 7\n").into_bytes(),
                "line 12: expected the end of vertex 0",
            ),
            (
                binary(false)[..binary(false).len() - 3].to_vec(),
                "unexpected end of file, expected face 0 list vertex_indices",
            ),
        ];
        for (bytes, expected) in cases {
            let e = parse(&bytes, Path::new("m.ply")).unwrap_err().to_string();
            assert!(
                e.starts_with("m.ply: ") && e.contains(expected),
                "{expected}: {e}"
            );
        }
        // Binary errors give the byte offset.
        let e = parse(
            &binary(false)[..binary(false).len() - 3],
            Path::new("m.ply"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(": byte "), "{e}");
    }
}
