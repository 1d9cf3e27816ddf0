//! The commissioned-baseline reader on arbitrary text.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = jointwatch_detect::baseline::Baseline::from_json(&text, "fuzz.json");
});
