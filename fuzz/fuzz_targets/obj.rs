//! The OBJ reader, then a hierarchy over what it read and a ray through it.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(mesh) = tcf::io::obj::parse(data, std::path::Path::new("fuzz.obj")) {
        tcf_fuzz_check_mesh(&mesh);
    }
});

fn tcf_fuzz_check_mesh(mesh: &tcf::geometry::mesh::Mesh) {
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
