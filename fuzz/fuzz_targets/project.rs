//! The project.json reader.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = tcf::project::Project::from_json(&text, std::path::Path::new("project.json"));
});
