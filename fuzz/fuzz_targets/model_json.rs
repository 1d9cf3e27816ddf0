//! The model-file reader on arbitrary text; what validates is made ready for the hot path.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(m) = jointwatch_detect::model_file::ModelFile::from_json(&text, "fuzz.json") {
        let _ = jointwatch_detect::engine::InferenceModel::new(&m, [0; 32], "fuzz.json");
    }
});
