//! Inputs that crashed the `run_dir` fuzz target once: each must now be an error naming the
//! file, never a panic.

use guidance_compare::RunData;
use std::path::Path;

/// A run directory of the fuzz fixture with `file` replaced by the case's bytes must be
/// refused with an error naming that file and saying `what`.
fn refused(file: &str, case: &str, what: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fixture = root.join("../fuzz/fixtures/run");
    let dir = tempfile::tempdir().unwrap();
    for f in ["units.parquet", "speed.parquet", "manifest.json"] {
        std::fs::copy(fixture.join(f), dir.path().join(f)).unwrap();
    }
    std::fs::copy(
        root.join("tests/data/fuzz").join(case),
        dir.path().join(file),
    )
    .unwrap();
    let e = RunData::load(dir.path())
        .err()
        .expect("refused")
        .to_string();
    let path = dir.path().join(file);
    assert!(e.contains(path.to_str().unwrap()), "{e}");
    assert!(e.contains(what), "{e}");
}

/// 2026-12-15: a units.parquet whose footer places a column chunk past the file's end made
/// polars slice out of bounds (`range end index 53442 out of range for slice of length
/// 42884`) on one of its threads.
#[test]
fn a_column_chunk_past_the_end_of_the_file_is_an_error() {
    refused(
        "units.parquet",
        "units-chunk-past-the-end.parquet",
        "past the file's 42884 bytes",
    );
}

/// 2026-12-15: a speed.parquet whose footer's thrift holds a malformed bool made polars'
/// metadata decoder panic (`thrift bool field`).
#[test]
fn a_footer_polars_cannot_decode_is_an_error() {
    refused(
        "speed.parquet",
        "speed-footer-bad-thrift-bool.parquet",
        "corrupt Parquet data",
    );
}

/// The fixture itself reads: the case above fails for its bytes, not for the fixture.
#[test]
fn the_fixture_run_reads() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let run = RunData::load(&root.join("../fuzz/fixtures/run")).unwrap();
    assert!(!run.units.is_empty());
}
