//! The control-set reader, then the TCF of what it read at a few points: finite values.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(set) = tcf::tcf::ControlSet::from_json(&text, std::path::Path::new("fuzz.json")) else {
        return;
    };
    let tcf = tcf::tcf::Tcf::new(&set, tcf::texture::PatternParams::default());
    let mut scratch = tcf::tcf::Scratch::default();
    for p in [glam::DVec3::ZERO, glam::DVec3::new(1e6, -3.0, 0.5)] {
        let e = tcf.evaluate(p, &mut scratch);
        assert!(e.value.is_finite() && e.colour.iter().all(|c| c.is_finite()));
    }
});
