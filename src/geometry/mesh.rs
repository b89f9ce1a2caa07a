//! The triangle mesh every reader produces: positions in the file's own units (world
//! frame), triangles as vertex-index triples, and shading normals per triangle corner.

use glam::{DVec2, DVec3};

/// Texture coordinates of a mesh's triangle corners, as its file gives them.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureCoordinates {
    /// (u, v), with OBJ's convention: (0, 0) the image's bottom left, v upwards.
    pub uvs: Vec<DVec2>,
    /// Per triangle of the mesh, the index into `uvs` of each corner.
    pub triangles: Vec<[u32; 3]>,
}

/// A triangle mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions, mesh units.
    pub positions: Vec<DVec3>,
    /// Triangles as indices into `positions`, counter-clockwise seen from the front.
    pub triangles: Vec<[u32; 3]>,
    /// Unit shading normals (or zero where none is defined, e.g. a vertex used only by
    /// zero-area triangles: users of the mesh fall back to the geometric normal there).
    pub normals: Vec<DVec3>,
    /// Per triangle, the index into `normals` of each corner's shading normal.
    pub normal_triangles: Vec<[u32; 3]>,
    /// Where the file gives every corner one: texture coordinates.
    pub texture_coordinates: Option<TextureCoordinates>,
}

impl Mesh {
    /// A mesh with angle-weighted vertex normals computed from its triangles.
    pub fn with_computed_normals(positions: Vec<DVec3>, triangles: Vec<[u32; 3]>) -> Self {
        let normals = angle_weighted_normals(&positions, &triangles);
        let normal_triangles = triangles.clone();
        Self {
            positions,
            triangles,
            normals,
            normal_triangles,
            texture_coordinates: None,
        }
    }

    /// The geometric (face) normal of triangle `t`, unit, counter-clockwise winding; zero
    /// for a zero-area triangle.
    pub fn face_normal(&self, t: usize) -> DVec3 {
        let [a, b, c] = self.corners(t);
        (b - a).cross(c - a).normalize_or_zero()
    }

    /// The three corner positions of triangle `t`.
    pub fn corners(&self, t: usize) -> [DVec3; 3] {
        self.triangles[t].map(|i| self.positions[i as usize])
    }

    /// The axis-aligned bounds (min, max) of the vertices that triangles use.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for t in &self.triangles {
            for &i in t {
                let p = self.positions[i as usize];
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
        (lo, hi)
    }
}

/// Vertex normals weighted by each triangle's corner angle (Thürmer and Wüthrich), unit,
/// or zero for a vertex no triangle of non-zero area uses.
pub fn angle_weighted_normals(positions: &[DVec3], triangles: &[[u32; 3]]) -> Vec<DVec3> {
    let mut sums = vec![DVec3::ZERO; positions.len()];
    for t in triangles {
        let p = t.map(|i| positions[i as usize]);
        let face = (p[1] - p[0]).cross(p[2] - p[0]);
        let Some(face) = face.try_normalize() else {
            continue;
        };
        for corner in 0..3 {
            let e1 = p[(corner + 1) % 3] - p[corner];
            let e2 = p[(corner + 2) % 3] - p[corner];
            // atan2(|e1 × e2|, e1 · e2) is accurate for every angle, unlike acos.
            let angle = e1.cross(e2).length().atan2(e1.dot(e2));
            sums[t[corner] as usize] += face * angle;
        }
    }
    sums.into_iter().map(DVec3::normalize_or_zero).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normals_of_a_tetrahedron_corner() {
        // Three right triangles meeting at the origin: the corner normal is the
        // normalised (−1, −1, −1) direction, each face's angle there being 90°.
        let positions = vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z];
        let triangles = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2]];
        let mesh = Mesh::with_computed_normals(positions, triangles);
        assert!((mesh.normals[0] - DVec3::splat(-1.0).normalize()).length() < 1e-15);
        assert_eq!(mesh.face_normal(0), -DVec3::Z);
    }

    #[test]
    fn zero_area_triangles_contribute_nothing() {
        let positions = vec![DVec3::ZERO, DVec3::X, DVec3::X * 2.0, DVec3::Y];
        let mesh = Mesh::with_computed_normals(positions, vec![[0, 1, 2], [0, 1, 3]]);
        assert_eq!(mesh.face_normal(0), DVec3::ZERO);
        assert_eq!(mesh.normals[2], DVec3::ZERO);
        assert_eq!(mesh.normals[3], DVec3::Z);
        assert_eq!(mesh.bounds(), (DVec3::ZERO, DVec3::new(2.0, 1.0, 0.0)));
    }
}
