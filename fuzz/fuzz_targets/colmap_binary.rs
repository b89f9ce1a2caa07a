//! The COLMAP binary readers: the input's first four bytes (little-endian) give the length
//! of its cameras.bin, the rest is images.bin; every pose read back must be a rotation and
//! every camera one the text reader accepts.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Some((length, rest)) = data.split_first_chunk::<4>() else {
        return;
    };
    let split = (u32::from_le_bytes(*length) as usize).min(rest.len());
    let (cameras, images) = rest.split_at(split);
    let binary = tcf::io::colmap::binary::parse_cameras;
    let Ok(cameras) = binary(cameras, Path::new("cameras.bin")) else {
        return;
    };
    let model = tcf::io::colmap::Model {
        cameras: cameras.clone(),
        images: Vec::new(),
    };
    let text = tcf::io::colmap::cameras_text(&model);
    let again = tcf::io::colmap::parse_cameras(&text, Path::new("cameras.txt"));
    assert_eq!(again.ok().as_ref(), Some(&cameras));
    let images = tcf::io::colmap::binary::parse_images(images, Path::new("images.bin"), &cameras);
    if let Ok(images) = images {
        for image in &images {
            let q = image.pose().rotation;
            assert!((q.length() - 1.0).abs() < 1e-9);
        }
    }
});
