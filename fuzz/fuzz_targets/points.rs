//! The point rows of `tcf eval`: a row read is three finite coordinates.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    for line in text.lines() {
        if let Ok(p) = tcf::io::points::parse_row(line) {
            assert!(p.is_finite());
        }
    }
});
