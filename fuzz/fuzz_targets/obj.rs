//! The OBJ reader, then a hierarchy over what it read and a ray through it.
#![no_main]
use libfuzzer_sys::fuzz_target;

#[path = "mesh_check.rs"]
mod mesh_check;

fuzz_target!(|data: &[u8]| {
    if let Ok(mesh) = tcf::io::obj::parse(data, std::path::Path::new("fuzz.obj")) {
        mesh_check::check(&mesh);
    }
});
