//! The COLMAP text readers: the input split at its first NUL into cameras.txt and
//! images.txt; every pose read back must be a rotation.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let (cameras, images) = text.split_once('\0').unwrap_or((&text, ""));
    let Ok(cameras) = tcf::io::colmap::parse_cameras(cameras, Path::new("cameras.txt")) else {
        return;
    };
    if let Ok(images) = tcf::io::colmap::parse_images(images, Path::new("images.txt"), &cameras) {
        for image in &images {
            let q = image.pose().rotation;
            assert!((q.length() - 1.0).abs() < 1e-9);
        }
    }
});
