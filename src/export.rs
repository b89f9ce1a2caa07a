//! The fitted stone for the tools people open (`tcf export`): the mesh as given, with the
//! TCF's colour at every vertex, as glTF 2.0 binary (`.glb`: Blender, three.js,
//! `<model-viewer>`, any browser viewer) and as binary PLY with vertex colours (MeshLab).
//!
//! Both keep the mesh's own frame and units (glTF's "metres, Y up" is not imposed: the
//! COLMAP frame a dataset comes in has Y down). Vertex normals are the mesh's
//! angle-weighted ones. The colour is the texture's own, unlit: glTF's `COLOR_0` in
//! linear RGB (its convention), PLY's `red green blue` 8-bit sRGB (MeshLab's). Positions and
//! normals are stored as 32-bit floats, as both formats expect.
//!
//! Vertex colours show the veins only as finely as the mesh is tessellated. A baked
//! texture (`--texture-size N`, [`Atlas`]) does not depend on it: every triangle gets its
//! own cell of an N × N base-colour image, filled with the TCF's colour at the surface point
//! under each texel.

use glam::DVec3;
use rayon::prelude::*;
use serde_json::json;

use crate::colour::{Rgb, linear_to_srgb8};
use crate::geometry::mesh::{Mesh, angle_weighted_normals};
use crate::io::image::{Format, encode_rgb8};
use crate::tcf::{Scratch, Tcf};

/// Texels between a triangle's corner and its cell's edge, so that linear filtering at an
/// edge reads the triangle's own colours.
const GUTTER_PX: f64 = 1.5;

/// The smallest cell of a triangle in an atlas, texels.
pub const MIN_CELL_PX: u32 = 6;

/// A base-colour texture baked from the TCF: triangle `t` in the lower-left half of cell
/// `t` of a square grid (row-major from the top left), inset by [`GUTTER_PX`]; every texel
/// of the cell (the gutter and the other half too) holds the colour at the nearest point
/// of its triangle.
#[derive(Debug, Clone, PartialEq)]
pub struct Atlas {
    /// Width and height, texels.
    pub size: u32,
    /// 8-bit sRGB, row-major from the top left.
    pub srgb8: Vec<u8>,
    /// Per triangle, its corners' texture coordinates (glTF's: (0, 0) the image's top left,
    /// (1, 1) its bottom right).
    pub uvs: Vec<[[f32; 2]; 3]>,
}

impl Atlas {
    /// Cells per side of the square grid holding `triangles`, one each.
    fn cells_per_side(triangles: usize) -> u32 {
        ((triangles.max(1) as f64).sqrt().ceil() as u32).max(1)
    }

    /// The texels per side of a triangle's cell in an atlas of `size` for `triangles`.
    pub fn cell_px(size: u32, triangles: usize) -> u32 {
        size / Self::cells_per_side(triangles)
    }

    /// The smallest atlas whose cells are [`MIN_CELL_PX`] for `triangles`, texels a side.
    pub fn bake_size(triangles: usize) -> u32 {
        Self::cells_per_side(triangles) * MIN_CELL_PX
    }

    /// Bakes `tcf`'s colour on `mesh` into a `size` × `size` atlas, whose cells must be
    /// at least [`MIN_CELL_PX`] ([`Atlas::cell_px`]; smaller sizes are raised to
    /// [`Atlas::bake_size`]).
    pub fn bake(mesh: &Mesh, tcf: &Tcf, size: u32) -> Self {
        let triangles = mesh.triangles.len();
        let size = size.max(Self::bake_size(triangles));
        let cells = Self::cells_per_side(triangles);
        let cell = Self::cell_px(size, triangles);
        let (g, c) = (GUTTER_PX, f64::from(cell));
        // A triangle's corners in its cell, texels from the cell's top left.
        let local = [
            glam::DVec2::new(g, g),
            glam::DVec2::new(c - g, g),
            glam::DVec2::new(g, c - g),
        ];
        let origin = |t: usize| {
            let t = t as u32;
            glam::DVec2::new(f64::from(t % cells * cell), f64::from(t / cells * cell))
        };
        let uvs = (0..triangles)
            .map(|t| local.map(|l| ((origin(t) + l) / f64::from(size)).as_vec2().to_array()))
            .collect();
        let mut srgb8 = vec![0u8; 3 * size as usize * size as usize];
        srgb8
            .par_chunks_mut(3 * size as usize)
            .enumerate()
            .for_each_init(Scratch::default, |scratch, (y, row)| {
                let cell_row = y as u32 / cell;
                for x in 0..size {
                    let t = (cell_row * cells + x / cell) as usize;
                    if x / cell >= cells || t >= triangles {
                        continue;
                    }
                    let texel = glam::DVec2::new(f64::from(x) + 0.5, y as f64 + 0.5) - origin(t);
                    // Barycentric coordinates in the right triangle `local`, clamped onto
                    // it: the nearest point for texels beyond its legs.
                    let (u, v) = ((texel.x - g) / (c - 2.0 * g), (texel.y - g) / (c - 2.0 * g));
                    let (u, v) = (u.clamp(0.0, 1.0), v.clamp(0.0, 1.0));
                    let (u, v) = if u + v > 1.0 {
                        let excess = 0.5 * (u + v - 1.0);
                        ((u - excess).clamp(0.0, 1.0), (v - excess).clamp(0.0, 1.0))
                    } else {
                        (u, v)
                    };
                    let [a, b, d] = mesh.triangles[t].map(|i| mesh.positions[i as usize]);
                    let p = a + (b - a) * u + (d - a) * v;
                    let colour = tcf.evaluate(p, scratch).colour;
                    let at = 3 * x as usize;
                    row[at..at + 3].copy_from_slice(&colour.map(|v| {
                        linear_to_srgb8(if v.is_finite() {
                            v.clamp(0.0, 1.0)
                        } else {
                            0.0
                        })
                    }));
                }
            });
        Self { size, srgb8, uvs }
    }
}

/// Passes of the gutter grown around the texels a mesh's own UV layout covers, so that
/// linear filtering at a chart's edge reads its own colours.
const UV_GUTTER_PASSES: usize = 4;

impl Atlas {
    /// Bakes `tcf`'s colour into a `size` × `size` image over the mesh's own texture
    /// coordinates (`None` where it has none): every texel whose centre lies in a
    /// triangle's UV image holds the colour at the surface point it maps to (where charts
    /// overlap, the later triangle's), and a gutter of [`UV_GUTTER_PASSES`] texels around
    /// them copies their nearest colour. Texels of no triangle are left black.
    pub fn bake_uv(mesh: &Mesh, tcf: &Tcf, size: u32) -> Option<Self> {
        let coordinates = mesh.texture_coordinates.as_ref()?;
        let n = size as usize;
        // OBJ's (u, v), v up, to glTF's, v down.
        let flip = |k: u32| {
            let uv = coordinates.uvs[k as usize];
            glam::DVec2::new(uv.x, 1.0 - uv.y)
        };
        let uvs: Vec<[[f32; 2]; 3]> = coordinates
            .triangles
            .iter()
            .map(|t| t.map(|k| flip(k).as_vec2().to_array()))
            .collect();
        // Per texel, the triangle and barycentric coordinates whose surface point it shows.
        let mut owner: Vec<Option<(u32, f64, f64)>> = vec![None; n * n];
        for (t, corners) in coordinates.triangles.iter().enumerate() {
            let [a, b, c] = corners.map(|k| flip(k) * f64::from(size));
            let (e1, e2) = (b - a, c - a);
            let det = e1.x * e2.y - e1.y * e2.x;
            if det.is_nan() || det.abs() <= 1e-12 {
                continue;
            }
            let lo = a.min(b).min(c).floor().max(glam::DVec2::ZERO);
            let hi = a
                .max(b)
                .max(c)
                .ceil()
                .min(glam::DVec2::splat(f64::from(size)));
            for y in lo.y as usize..hi.y as usize {
                for x in lo.x as usize..hi.x as usize {
                    let d = glam::DVec2::new(x as f64 + 0.5, y as f64 + 0.5) - a;
                    let s = (d.x * e2.y - d.y * e2.x) / det;
                    let r = (e1.x * d.y - e1.y * d.x) / det;
                    if s >= -1e-9 && r >= -1e-9 && s + r <= 1.0 + 1e-9 {
                        owner[y * n + x] = Some((t as u32, s, r));
                    }
                }
            }
        }
        let mut colours: Vec<Option<[u8; 3]>> = owner
            .par_iter()
            .map_init(Scratch::default, |scratch, o| {
                o.map(|(t, s, r)| {
                    let [a, b, c] = mesh.triangles[t as usize].map(|i| mesh.positions[i as usize]);
                    let p = a + (b - a) * s + (c - a) * r;
                    tcf.evaluate(p, scratch).colour.map(|v| {
                        linear_to_srgb8(if v.is_finite() {
                            v.clamp(0.0, 1.0)
                        } else {
                            0.0
                        })
                    })
                })
            })
            .collect();
        for _ in 0..UV_GUTTER_PASSES {
            let grown: Vec<Option<[u8; 3]>> = (0..n * n)
                .into_par_iter()
                .map(|i| {
                    colours[i].or_else(|| {
                        let (x, y) = (i % n, i / n);
                        [
                            (x.wrapping_sub(1), y),
                            (x + 1, y),
                            (x, y.wrapping_sub(1)),
                            (x, y + 1),
                        ]
                        .into_iter()
                        .filter(|&(x, y)| x < n && y < n)
                        .find_map(|(x, y)| colours[y * n + x])
                    })
                })
                .collect();
            colours = grown;
        }
        let srgb8 = colours
            .into_iter()
            .flat_map(|c| c.unwrap_or([0, 0, 0]))
            .collect();
        Some(Self { size, srgb8, uvs })
    }
}

/// A mesh with a colour at every vertex.
#[derive(Debug, Clone, PartialEq)]
pub struct ColouredMesh {
    /// Vertex positions, mesh units.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals (+Z where no triangle of non-zero area meets the vertex).
    pub normals: Vec<[f32; 3]>,
    /// Linear RGB in [0, 1] per vertex.
    pub colours: Vec<Rgb>,
    /// Triangles, counter-clockwise seen from the front.
    pub triangles: Vec<[u32; 3]>,
}

impl ColouredMesh {
    /// `mesh` with the colour of `tcf` at every vertex.
    pub fn of(mesh: &Mesh, tcf: &Tcf) -> Self {
        let colours = mesh
            .positions
            .par_iter()
            .map_init(Scratch::default, |scratch, p| {
                tcf.evaluate(*p, scratch).colour.map(|c| {
                    if c.is_finite() {
                        c.clamp(0.0, 1.0)
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        let normals = angle_weighted_normals(&mesh.positions, &mesh.triangles)
            .into_iter()
            .map(|n| if n == DVec3::ZERO { DVec3::Z } else { n })
            .map(|n| n.as_vec3().to_array())
            .collect();
        Self {
            positions: mesh
                .positions
                .iter()
                .map(|p| p.as_vec3().to_array())
                .collect(),
            normals,
            colours,
            triangles: mesh.triangles.clone(),
        }
    }

    /// The glTF 2.0 binary file: one mesh of one primitive in one node, with a rough
    /// dielectric material. Without `atlas`: POSITION, NORMAL and COLOR_0 (which the white
    /// base colour multiplies) per vertex, and indices; with it: POSITION, NORMAL and
    /// TEXCOORD_0 per triangle corner (each triangle has its own place in the atlas) and the
    /// atlas, as PNG, the base-colour texture.
    pub fn glb(&self, atlas: Option<&Atlas>) -> Vec<u8> {
        let floats = |rows: &mut dyn Iterator<Item = &[f32]>| -> Vec<u8> {
            rows.flat_map(|r| r.iter().flat_map(|v| v.to_le_bytes()))
                .collect()
        };
        let corners = |rows: &[[f32; 3]]| -> Vec<[f32; 3]> {
            self.triangles
                .iter()
                .flat_map(|t| t.map(|i| rows[i as usize]))
                .collect()
        };
        let (positions, normals) = match atlas {
            Some(_) => (corners(&self.positions), corners(&self.normals)),
            None => (self.positions.clone(), self.normals.clone()),
        };
        // (bytes, buffer view target: vertex attributes 34962, indices 34963, image none)
        let mut views: Vec<(Vec<u8>, Option<u32>)> = vec![
            (floats(&mut positions.iter().map(|r| &r[..])), Some(34962)),
            (floats(&mut normals.iter().map(|r| &r[..])), Some(34962)),
        ];
        let (lo, hi) = positions.iter().fold(
            ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
            |(lo, hi), p| {
                (
                    [0, 1, 2].map(|k| lo[k].min(p[k])),
                    [0, 1, 2].map(|k| hi[k].max(p[k])),
                )
            },
        );
        let count = positions.len();
        let mut accessors = vec![
            json!({"bufferView": 0, "componentType": 5126, "count": count, "type": "VEC3",
                   "min": lo, "max": hi}),
            json!({"bufferView": 1, "componentType": 5126, "count": count, "type": "VEC3"}),
        ];
        let mut attributes = json!({"POSITION": 0, "NORMAL": 1});
        let mut primitive = json!({"material": 0, "mode": 4});
        let mut material = json!({
            "name": "fitted texture",
            "pbrMetallicRoughness": {
                "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 0.6,
            },
        });
        let mut extra = serde_json::Map::new();
        match atlas {
            None => {
                let colours: Vec<[f32; 3]> =
                    self.colours.iter().map(|c| c.map(|v| v as f32)).collect();
                views.push((floats(&mut colours.iter().map(|r| &r[..])), Some(34962)));
                accessors.push(
                    json!({"bufferView": 2, "componentType": 5126, "count": count,
                                      "type": "VEC3"}),
                );
                attributes["COLOR_0"] = json!(2);
                let indices: Vec<u8> = self
                    .triangles
                    .iter()
                    .flat_map(|t| t.iter().flat_map(|i| i.to_le_bytes()))
                    .collect();
                views.push((indices, Some(34963)));
                accessors.push(json!({"bufferView": 3, "componentType": 5125,
                                      "count": 3 * self.triangles.len(), "type": "SCALAR"}));
                primitive["indices"] = json!(3);
            }
            Some(atlas) => {
                let uvs: Vec<[f32; 2]> = atlas.uvs.iter().flatten().copied().collect();
                views.push((floats(&mut uvs.iter().map(|r| &r[..])), Some(34962)));
                accessors.push(
                    json!({"bufferView": 2, "componentType": 5126, "count": count,
                                      "type": "VEC2"}),
                );
                attributes["TEXCOORD_0"] = json!(2);
                // Encoding an in-memory RGB image as PNG cannot fail.
                let png = encode_rgb8(Format::Png, 0, atlas.size, atlas.size, &atlas.srgb8)
                    .unwrap_or_default();
                views.push((png, None));
                material["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0});
                extra.insert(
                    "images".into(),
                    json!([{"bufferView": 3, "mimeType": "image/png"}]),
                );
                // Linear filtering without mipmaps: a mipmap would blend neighbouring cells.
                extra.insert(
                    "samplers".into(),
                    json!([{"magFilter": 9729, "minFilter": 9729, "wrapS": 33071, "wrapT": 33071}]),
                );
                extra.insert("textures".into(), json!([{"sampler": 0, "source": 0}]));
            }
        }
        primitive["attributes"] = attributes;
        let mut buffer = Vec::new();
        let mut buffer_views = Vec::new();
        for (bytes, target) in &views {
            let mut view = json!({
                "buffer": 0,
                "byteOffset": buffer.len(),
                "byteLength": bytes.len(),
            });
            if let Some(target) = target {
                view["target"] = json!(target);
            }
            buffer_views.push(view);
            buffer.extend_from_slice(bytes);
            buffer.resize(buffer.len().next_multiple_of(4), 0);
        }
        let mut document = json!({
            "asset": {"version": "2.0", "generator": concat!("tcf ", env!("CARGO_PKG_VERSION"))},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "name": "stone"}],
            "meshes": [{"name": "stone", "primitives": [primitive]}],
            "materials": [material],
            "accessors": accessors,
            "bufferViews": buffer_views,
            "buffers": [{"byteLength": buffer.len()}],
        });
        for (key, value) in extra {
            document[key] = value;
        }
        // Serialising plain numbers and strings cannot fail.
        let mut text = serde_json::to_vec(&document).unwrap_or_default();
        text.resize(text.len().next_multiple_of(4), b' ');
        let length = 12 + 8 + text.len() + 8 + buffer.len();
        let mut out = Vec::with_capacity(length);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(length as u32).to_le_bytes());
        for (chunk, kind) in [(&text, b"JSON"), (&buffer, b"BIN\0")] {
            out.extend_from_slice(&(chunk.len() as u32).to_le_bytes());
            out.extend_from_slice(kind);
            out.extend_from_slice(chunk);
        }
        out
    }

    /// The binary little-endian PLY file: `float x y z nx ny nz`, `uchar red green blue`
    /// (sRGB), faces as `uchar` counts and `uint` indices.
    pub fn ply(&self) -> Vec<u8> {
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment tcf {}: the fitted texture's colour at every vertex\n\
             element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\n\
             element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
            env!("CARGO_PKG_VERSION"),
            self.positions.len(),
            self.triangles.len()
        );
        let mut out = header.into_bytes();
        for ((p, n), c) in self.positions.iter().zip(&self.normals).zip(&self.colours) {
            for v in p.iter().chain(n) {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend(c.map(linear_to_srgb8));
        }
        for t in &self.triangles {
            out.push(3);
            for i in t {
                out.extend_from_slice(&i.to_le_bytes());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tcf::ControlSet;

    fn coloured() -> ColouredMesh {
        let mesh = Mesh::with_computed_normals(
            vec![
                DVec3::ZERO,
                DVec3::X,
                DVec3::Y,
                DVec3::new(1.0, 1.0, 0.2),
                DVec3::new(5.0, 5.0, 5.0),
            ],
            vec![[0, 1, 2], [1, 3, 2]],
        );
        ColouredMesh::of(&mesh, &sine(0.3))
    }

    /// One sine control point at the origin, `scale_x` across its veins.
    fn sine(scale_x: f64) -> Tcf {
        let set = ControlSet::from_json(
            &format!(
                r#"{{"version": 1, "control_points": [{{"position": [0, 0, 0], "texture": "sine",
                    "scale": [{scale_x}, 1, 1], "colour1": [0.9, 0.8, 0.7], "colour2": [0.1, 0.2, 0.3]}}]}}"#
            ),
            std::path::Path::new("set"),
        )
        .unwrap();
        Tcf::new(&set, crate::texture::PatternParams::default())
    }

    #[test]
    fn a_glb_holds_its_chunks_and_the_vertex_colours() {
        let m = coloured();
        // The unused vertex gets +Z, the others unit normals; every colour a blend.
        assert_eq!(m.normals[4], [0.0, 0.0, 1.0]);
        for n in &m.normals {
            let length = n.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((length - 1.0).abs() < 1e-6);
        }
        let glb = m.glb(None);
        assert_eq!(&glb[..4], b"glTF");
        assert_eq!(u32::from_le_bytes(glb[4..8].try_into().unwrap()), 2);
        assert_eq!(
            u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize,
            glb.len()
        );
        let json_length = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
        assert_eq!(&glb[16..20], b"JSON");
        assert_eq!(json_length % 4, 0);
        let document: serde_json::Value =
            serde_json::from_slice(&glb[20..20 + json_length]).unwrap();
        let bin = &glb[20 + json_length..];
        let bin_length = u32::from_le_bytes(bin[..4].try_into().unwrap()) as usize;
        assert_eq!(&bin[4..8], b"BIN\0");
        assert_eq!(document["buffers"][0]["byteLength"], bin_length);
        assert_eq!(document["accessors"][0]["max"], json!([5.0, 5.0, 5.0]));
        assert_eq!(document["accessors"][3]["count"], 6);
        // The colours read back from the buffer are the vertices' own.
        let view = &document["bufferViews"][2];
        let offset = view["byteOffset"].as_u64().unwrap() as usize;
        let data = &bin[8 + offset..];
        for (k, c) in m.colours.iter().enumerate() {
            for (channel, expected) in c.iter().enumerate() {
                let at = 4 * (3 * k + channel);
                let v = f32::from_le_bytes(data[at..at + 4].try_into().unwrap());
                assert_eq!(v, *expected as f32);
            }
        }
    }

    #[test]
    fn an_atlas_holds_each_triangle_s_colours_at_its_texels() {
        let mesh = Mesh::with_computed_normals(
            vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::new(1.0, 1.0, 0.2)],
            vec![[0, 1, 2], [1, 3, 2]],
        );
        let tcf = sine(0.1);
        // Two triangles: a 2 × 2 grid of 32-texel cells.
        let atlas = Atlas::bake(&mesh, &tcf, 64);
        assert_eq!(Atlas::cell_px(64, 2), 32);
        let mut scratch = Scratch::default();
        for (t, uvs) in atlas.uvs.iter().enumerate() {
            // At texels inside the triangle, the colour of the surface point with the
            // texel centre's barycentric coordinates.
            let uv = |k: usize| glam::DVec2::from_array(uvs[k].map(f64::from)) * 64.0;
            let (e1, e2) = (uv(1) - uv(0), uv(2) - uv(0));
            for (wb, wc) in [(0.2, 0.2), (0.5, 0.3), (0.1, 0.7)] {
                let at = uv(0) + e1 * wb + e2 * wc;
                let (x, y) = (at.x.floor(), at.y.floor());
                let centre = glam::DVec2::new(x + 0.5, y + 0.5) - uv(0);
                let det = e1.x * e2.y - e1.y * e2.x;
                let s = (centre.x * e2.y - centre.y * e2.x) / det;
                let r = (e1.x * centre.y - e1.y * centre.x) / det;
                let (x, y) = (x as usize, y as usize);
                let texel = &atlas.srgb8[3 * (y * 64 + x)..3 * (y * 64 + x) + 3];
                let [a, b, c] = mesh.triangles[t].map(|i| mesh.positions[i as usize]);
                let p = a + (b - a) * s + (c - a) * r;
                let expected = tcf.evaluate(p, &mut scratch).colour.map(linear_to_srgb8);
                assert_eq!(texel, expected, "triangle {t} at {at}");
            }
        }
        // Too small an atlas is raised to the smallest that serves.
        assert_eq!(Atlas::bake(&mesh, &tcf, 4).size, Atlas::bake_size(2));
        // The .glb with it: TEXCOORD_0 and an embedded PNG, no vertex colours.
        let glb = ColouredMesh::of(&mesh, &tcf).glb(Some(&atlas));
        let json_length = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
        let document: serde_json::Value =
            serde_json::from_slice(&glb[20..20 + json_length]).unwrap();
        let attributes = &document["meshes"][0]["primitives"][0]["attributes"];
        assert_eq!(attributes["TEXCOORD_0"], 2);
        assert!(attributes.get("COLOR_0").is_none());
        assert_eq!(document["images"][0]["mimeType"], "image/png");
        assert_eq!(document["accessors"][0]["count"], 6);
        let view = &document["bufferViews"][3];
        let offset = 20 + json_length + 8 + view["byteOffset"].as_u64().unwrap() as usize;
        assert_eq!(&glb[offset..offset + 4], b"\x89PNG");
    }

    #[test]
    fn a_mesh_s_own_uvs_are_baked_where_they_point() {
        // A square of two triangles over the whole UV square, read from OBJ.
        let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
                   f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n";
        let mesh = crate::io::obj::parse(obj.as_bytes(), std::path::Path::new("m.obj")).unwrap();
        assert!(mesh.texture_coordinates.is_some());
        let tcf = sine(0.25);
        let atlas = Atlas::bake_uv(&mesh, &tcf, 32).unwrap();
        let mut scratch = Scratch::default();
        // Texel (x, y) shows the surface point (u, 1 − v) of its centre: here (x, 1 − y).
        for (x, y) in [(0usize, 0usize), (5, 20), (31, 31), (16, 3)] {
            let p = DVec3::new((x as f64 + 0.5) / 32.0, 1.0 - (y as f64 + 0.5) / 32.0, 0.0);
            let expected = tcf.evaluate(p, &mut scratch).colour.map(linear_to_srgb8);
            assert_eq!(
                atlas.srgb8[3 * (y * 32 + x)..3 * (y * 32 + x) + 3],
                expected,
                "{x} {y}"
            );
        }
        assert_eq!(atlas.uvs[0], [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]);
        // No coordinates, no bake; some corners without: none kept.
        let bare = "v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nf 1/1 2 3\n";
        let mesh = crate::io::obj::parse(bare.as_bytes(), std::path::Path::new("m.obj")).unwrap();
        assert!(mesh.texture_coordinates.is_none());
        assert!(Atlas::bake_uv(&mesh, &tcf, 32).is_none());
    }

    #[test]
    fn a_ply_reads_back_as_the_mesh() {
        let m = coloured();
        let bytes = m.ply();
        let back = crate::io::ply::parse(&bytes, std::path::Path::new("textured.ply")).unwrap();
        assert_eq!(back.triangles, m.triangles);
        for (p, q) in back.positions.iter().zip(&m.positions) {
            assert_eq!(p.as_vec3().to_array(), *q);
        }
        let text = String::from_utf8_lossy(&bytes[..400]);
        assert!(text.contains("property uchar red"), "{text}");
    }
}
