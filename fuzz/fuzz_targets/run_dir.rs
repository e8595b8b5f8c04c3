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
    // polars panics on some corrupt footers; the table reader catches it and answers with the
    // file's error. libFuzzer's panic hook would abort before the catch, so it is silenced
    // around the load only: what is checked is the answer.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let r = guidance_compare::run_data::RunData::load(tmp.path());
    std::panic::set_hook(hook);
    if let Err(e) = r {
        assert!(e.to_string().contains(tmp.path().to_str().unwrap()), "{e}");
    }
});
