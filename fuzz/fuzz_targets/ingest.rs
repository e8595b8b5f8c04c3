#![no_main]
//! Any bytes as a log file through the whole ingest, with the shipped DBC and unit map: either a
//! run directory whose counts add up or an error, never a panic. Reaches what the reader targets
//! do not: the unit map, rolling counters, labels, run times and the table writers.
use guidance_ingest::{ingest_log, Database, IngestJob, UnitMap};
use libfuzzer_sys::fuzz_target;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

struct Shipped {
    dbc: PathBuf,
    map: PathBuf,
    db: Database,
    units: UnitMap,
}

fn shipped() -> &'static Shipped {
    static S: OnceLock<Shipped> = OnceLock::new();
    S.get_or_init(|| {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/can");
        let (dbc, map) = (data.join("guidance.dbc"), data.join("units.toml"));
        let db = Database::load(&dbc).expect("the shipped DBC loads");
        let units = UnitMap::load(&map, &db).expect("the shipped map loads");
        Shipped { dbc, map, db, units }
    })
}

fuzz_target!(|data: &[u8]| {
    let s = shipped();
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("fuzz.log");
    std::fs::write(&log, data).unwrap();
    let out = tmp.path().join("run");
    let job = IngestJob {
        log: &log,
        format: None,
        db: &s.db,
        dbc_input: &guidance_run::InputFile::hash(&s.dbc).unwrap(),
        map: Some((&s.units, &guidance_run::InputFile::hash(&s.map).unwrap())),
        unit_view_note: None,
        out: &out,
    };
    if let Ok(summary) = ingest_log(&job, &|_| {}) {
        let c = &summary.counts;
        assert_eq!(c.lines, c.frames + c.rejected + c.meta);
        assert_eq!(c.frames, c.decoded + c.undecoded.values().sum::<u64>());
        assert_eq!(c.rejected, c.rejects_by_reason.values().sum::<u64>());
        assert!(out.join("manifest.json").is_file());
    }
});
