#![no_main]
//! Any bytes as one file of a measured run directory (first byte: 0 units.parquet,
//! 1 speed.parquet, 2 manifest.json; the others are the shipped sample's), read as compare
//! reads it: a run or an error naming the file, never a panic.
use libfuzzer_sys::fuzz_target;
use std::path::Path;

const FILES: [&str; 3] = ["units.parquet", "speed.parquet", "manifest.json"];

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let seed = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/run");
    let tmp = tempfile::tempdir().unwrap();
    for f in FILES {
        let _ = std::fs::copy(seed.join(f), tmp.path().join(f));
    }
    std::fs::write(tmp.path().join(FILES[which as usize % 3]), rest).unwrap();
    if let Err(e) = guidance_compare::run_data::RunData::load(tmp.path()) {
        assert!(e.to_string().contains(tmp.path().to_str().unwrap()), "{e}");
    }
});
