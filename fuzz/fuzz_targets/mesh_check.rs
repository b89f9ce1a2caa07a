//! What the mesh targets check of a mesh a reader accepted: a hierarchy builds over it,
//! and a ray through it hits (if at all) at a finite distance on one of its triangles.

pub fn check(mesh: &tcf::geometry::mesh::Mesh) {
    let bvh = tcf::geometry::bvh::Bvh::new(mesh);
    let ray = tcf::geometry::bvh::Ray {
        origin: glam::DVec3::new(0.1, 0.2, -10.0),
        direction: glam::DVec3::new(0.01, -0.02, 1.0),
        t_min: 0.0,
        t_max: f64::INFINITY,
    };
    if let Some(hit) = bvh.first_hit(&ray) {
        assert!(hit.t.is_finite() && (hit.triangle as usize) < mesh.triangles.len());
    }
}
