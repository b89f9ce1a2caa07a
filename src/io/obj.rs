//! Wavefront OBJ meshes: `v` positions, `vn` normals, `vt` texture coordinates, `f`
//! polygons (fanned into triangles) with `v`, `v/vt`, `v//vn` and `v/vt/vn` corners and
//! negative (relative) indices. Other statements (`o`, `g`, `s`, `usemtl`, `mtllib`, `l`,
//! …) are ignored. Corners without `vn` get angle-weighted vertex normals computed from the
//! triangles; texture coordinates are kept where every corner has one.

use std::path::Path;

use glam::{DVec2, DVec3};

use crate::error::{InputError, Result};
use crate::geometry::mesh::{Mesh, TextureCoordinates, angle_weighted_normals};

/// Reads an OBJ file.
pub fn read(path: &Path) -> Result<Mesh> {
    Ok(parse(&crate::io::read_bytes(path)?, path)?)
}

/// A corner's reference to a normal: explicit (`vn` index) or the vertex's computed one.
#[derive(Clone, Copy)]
enum CornerNormal {
    Explicit(u32),
    Computed,
}

/// Parses OBJ text; `file` names it in errors.
pub fn parse(bytes: &[u8], file: &Path) -> Result<Mesh, InputError> {
    let mut positions: Vec<DVec3> = Vec::new();
    let mut normals: Vec<DVec3> = Vec::new();
    let mut uvs: Vec<DVec2> = Vec::new();
    let mut uv_triangles: Vec<[Option<u32>; 3]> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut corner_normals: Vec<[CornerNormal; 3]> = Vec::new();
    let mut any_explicit = false;
    let mut corners: Vec<(u32, CornerNormal, Option<u32>)> = Vec::new();
    for (index, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_number = index + 1;
        let err = |expected: String| InputError::new(file, format!("line {line_number}"), expected);
        let line = std::str::from_utf8(raw)
            .map_err(|_| err("expected text (UTF-8), found binary data".into()))?;
        let line = line.split('#').next().unwrap_or("").trim();
        let mut fields = line.split_ascii_whitespace();
        let Some(keyword) = fields.next() else {
            continue;
        };
        match keyword {
            "v" | "vn" => {
                let mut xyz = [0.0; 3];
                for (c, value) in xyz.iter_mut().enumerate() {
                    let field = fields.next().ok_or_else(|| {
                        err(format!(
                            "expected 3 coordinates after `{keyword}`, found {c}"
                        ))
                    })?;
                    *value = field
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| err(format!("expected a finite number, found {field:?}")))?;
                }
                if keyword == "v" {
                    positions.push(DVec3::from_array(xyz));
                } else {
                    normals.push(DVec3::from_array(xyz).normalize_or_zero());
                }
            }
            "vt" => {
                let mut uv = [0.0; 2];
                for (c, value) in uv.iter_mut().enumerate() {
                    let field = fields.next().ok_or_else(|| {
                        err(format!("expected 2 coordinates after `vt`, found {c}"))
                    })?;
                    *value = field
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| err(format!("expected a finite number, found {field:?}")))?;
                }
                uvs.push(DVec2::from_array(uv));
            }
            "f" => {
                corners.clear();
                for field in fields {
                    let mut parts = field.split('/');
                    let vertex = resolve(parts.next().unwrap_or(""), positions.len(), "vertex")
                        .map_err(|e| err(format!("{e} in face corner {field:?}")))?;
                    let texture = match parts.next() {
                        Some(t) if !t.is_empty() => Some(
                            resolve(t, uvs.len(), "texture coordinate")
                                .map_err(|e| err(format!("{e} in face corner {field:?}")))?,
                        ),
                        _ => None,
                    };
                    let normal = match parts.next() {
                        Some(n) if !n.is_empty() => {
                            any_explicit = true;
                            CornerNormal::Explicit(
                                resolve(n, normals.len(), "normal")
                                    .map_err(|e| err(format!("{e} in face corner {field:?}")))?,
                            )
                        }
                        _ => CornerNormal::Computed,
                    };
                    corners.push((vertex, normal, texture));
                }
                if corners.len() < 3 {
                    return Err(err(format!(
                        "expected a face of at least 3 corners, found {}",
                        corners.len()
                    )));
                }
                for k in 1..corners.len() - 1 {
                    let (a, b, c) = (corners[0], corners[k], corners[k + 1]);
                    // Repeated vertices make no surface (a fan of a polygon with a repeated corner).
                    if a.0 == b.0 || b.0 == c.0 || a.0 == c.0 {
                        continue;
                    }
                    triangles.push([a.0, b.0, c.0]);
                    corner_normals.push([a.1, b.1, c.1]);
                    uv_triangles.push([a.2, b.2, c.2]);
                }
            }
            _ => {}
        }
    }
    if triangles.is_empty() {
        return Err(InputError::new(
            file,
            "faces",
            "expected at least one triangle, found none",
        ));
    }
    let texture_coordinates = uv_triangles
        .iter()
        .map(|corners| {
            let [a, b, c] = *corners;
            Some([a?, b?, c?])
        })
        .collect::<Option<Vec<[u32; 3]>>>()
        .map(|triangles| TextureCoordinates { uvs, triangles });
    let computed = angle_weighted_normals(&positions, &triangles);
    if !any_explicit {
        return Ok(Mesh {
            positions,
            normal_triangles: triangles.clone(),
            triangles,
            normals: computed,
            texture_coordinates,
        });
    }
    // Explicit normals first, then the computed vertex normals after them.
    let offset = normals.len() as u32;
    normals.extend(computed);
    let normal_triangles = triangles
        .iter()
        .zip(&corner_normals)
        .map(|(t, cn)| {
            [0, 1, 2].map(|k| match cn[k] {
                CornerNormal::Explicit(n) => n,
                CornerNormal::Computed => offset + t[k],
            })
        })
        .collect();
    Ok(Mesh {
        positions,
        triangles,
        normals,
        normal_triangles,
        texture_coordinates,
    })
}

/// A 1-based (or negative, relative) OBJ index into a list of `count` items → 0-based.
fn resolve(text: &str, count: usize, what: &str) -> std::result::Result<u32, String> {
    let i: i64 = text
        .parse()
        .map_err(|_| format!("expected a {what} index, found {text:?}"))?;
    let resolved = if i > 0 { i - 1 } else { count as i64 + i };
    if i == 0 || resolved < 0 || resolved >= count as i64 {
        return Err(format!(
            "{what} index {i} is out of range (1 to {count} defined so far)"
        ));
    }
    u32::try_from(resolved).map_err(|_| format!("{what} index {i} is too large"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(text: &str) -> Result<Mesh, InputError> {
        parse(text.as_bytes(), Path::new("m.obj"))
    }

    #[test]
    fn quads_are_fanned_and_indices_resolved() {
        let mesh = parse_str(
            "# a square\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 -1/1\n",
        )
        .unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(mesh.normals[0], DVec3::Z);
        assert_eq!(mesh.normal_triangles, mesh.triangles);
        // Every corner has a texture coordinate: kept, fanned as the vertices are.
        let uv = mesh.texture_coordinates.unwrap();
        assert_eq!(uv.triangles, vec![[0, 0, 0], [0, 0, 0]]);
        assert_eq!(uv.uvs, vec![glam::DVec2::ZERO]);
    }

    #[test]
    fn explicit_normals_are_kept_per_corner() {
        let mesh =
            parse_str("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 2\nvn 1 0 0\nf 1//1 2//2 3\n").unwrap();
        assert_eq!(mesh.normals[0], DVec3::Z);
        assert_eq!(mesh.normals[1], DVec3::X);
        let [a, b, c] = mesh.normal_triangles[0];
        assert_eq!((a, b), (0, 1));
        assert_eq!(mesh.normals[c as usize], DVec3::Z); // computed for vertex 3
    }

    #[test]
    fn malformed_files_name_the_line() {
        let cases = [
            ("v 0 0 0\nv 1 0\n", "line 2: expected 3 coordinates"),
            ("v 0 0 0\nv 1 x 0\n", "line 2: expected a finite number"),
            ("v 0 0 nan\n", "line 1: expected a finite number"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
                "line 4: vertex index 4 is out of range",
            ),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n",
                "vertex index 0 is out of range",
            ),
            (
                "v 0 0 0\nv 1 0 0\nf 1 2\n",
                "line 3: expected a face of at least 3 corners",
            ),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2 3\n",
                "normal index 1 is out of range",
            ),
            ("vt 0 x\n", "line 1: expected a finite number"),
            (
                "vt 0\n",
                "line 1: expected 2 coordinates after `vt`, found 1",
            ),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n",
                "line 5: texture coordinate index 2 is out of range",
            ),
            ("v 0 0 0\n", "faces: expected at least one triangle"),
            ("", "expected at least one triangle"),
        ];
        for (text, expected) in cases {
            let e = parse_str(text).unwrap_err().to_string();
            assert!(
                e.starts_with("m.obj: ") && e.contains(expected),
                "{text:?}: {e}"
            );
        }
        let e = parse(b"v 0 0 0\n\xff\xfe\x00\n", Path::new("m.obj"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2: expected text"), "{e}");
    }

    #[test]
    fn degenerate_corners_are_dropped_and_zero_area_kept() {
        let mesh =
            parse_str("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 1 2\nf 1 2 3\nf 1 2 4\n").unwrap();
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 1, 3]]);
    }
}
