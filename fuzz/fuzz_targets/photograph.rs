//! The photograph decoder (PNG and JPEG): a decoded image has the samples it says.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = tcf::io::image::decode_photograph(data, std::path::Path::new("fuzz.png")) {
        assert_eq!(p.srgb8.len(), 3 * p.width as usize * p.height as usize);
    }
});
