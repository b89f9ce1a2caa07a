//! The labelme reader: every stroke it returns has at least two finite points.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(a) = tcf::io::labelme::parse(&text, std::path::Path::new("fuzz.json"), "vein") {
        for stroke in &a.strokes {
            assert!(stroke.len() >= 2 && stroke.iter().all(|p| p.is_finite()));
        }
    }
});
