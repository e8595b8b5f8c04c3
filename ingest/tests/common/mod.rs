//! Helpers the ingest integration tests share.
#![allow(dead_code)]

use guidance_ingest::{ingest_log, Database, IngestJob};
use std::io::Write;
use std::path::Path;

/// `log` ingested with `dbc` (no unit map) into a fresh run directory `<tmp>/run`.
pub fn ingest_with(log: &Path, dbc: &Path) -> (tempfile::TempDir, guidance_ingest::IngestSummary) {
    let db = Database::load(dbc).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let job = IngestJob {
        log,
        format: None,
        db: &db,
        dbc_input: &guidance_run::InputFile::hash(dbc).unwrap(),
        map: None,
        unit_view_note: None,
        out: &out,
    };
    let s = ingest_log(&job, &|_| {}).unwrap();
    (tmp, s)
}

/// `log` ingested with `dbc` and the unit map `map` into a fresh run directory `<tmp>/run`.
pub fn ingest_with_map(
    log: &Path,
    dbc: &Path,
    map: &Path,
) -> (tempfile::TempDir, guidance_ingest::IngestSummary) {
    let db = Database::load(dbc).unwrap();
    let units = guidance_ingest::UnitMap::load(map, &db).unwrap();
    let map_input = guidance_run::InputFile::hash(map).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let job = IngestJob {
        log,
        format: None,
        db: &db,
        dbc_input: &guidance_run::InputFile::hash(dbc).unwrap(),
        map: Some((&units, &map_input)),
        unit_view_note: None,
        out: &out,
    };
    let s = ingest_log(&job, &|_| {}).unwrap();
    (tmp, s)
}

/// One decoded signal, read back from the per-message tables.
pub struct Cell {
    pub line: u64,
    pub t: f64,
    pub message: String,
    pub signal: String,
    pub value: f64,
    pub label: Option<String>,
}

/// Every non-null signal of `run/signals/*.parquet` in frame order (by `line`), and within a
/// frame in DBC order (the column order): the order cantools decodes in.
pub fn signal_cells(run: &Path) -> Vec<Cell> {
    let mut cells = Vec::new();
    let mut files: Vec<_> = std::fs::read_dir(run.join("signals"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    for f in files {
        let message = f.file_stem().unwrap().to_str().unwrap().to_string();
        let df = guidance_run::read_table(&f).unwrap();
        let names: Vec<String> = df
            .get_column_names()
            .iter()
            .map(|n| n.to_string())
            .collect();
        assert_eq!(names[0], "t_s", "{f:?}: t_s first");
        assert_eq!(&names[names.len() - 2..], ["bus", "line"], "{f:?}");
        let t = df.column("t_s").unwrap().f64().unwrap().clone();
        let line = df.column("line").unwrap().u64().unwrap().clone();
        for (k, name) in names.iter().enumerate() {
            if k == 0 || name == "bus" || name == "line" || name.ends_with("_label") {
                continue;
            }
            let v = df.column(name).unwrap().f64().unwrap().clone();
            let label_col = format!("{name}_label");
            let labels = names
                .contains(&label_col)
                .then(|| guidance_run::str_values(&df, &label_col).unwrap());
            for i in 0..df.height() {
                if let Some(value) = v.get(i) {
                    cells.push((
                        (line.get(i).unwrap(), k),
                        Cell {
                            line: line.get(i).unwrap(),
                            t: t.get(i).unwrap(),
                            message: message.clone(),
                            signal: name.clone(),
                            value,
                            label: labels.as_ref().and_then(|l| l[i].clone()),
                        },
                    ));
                }
            }
        }
    }
    cells.sort_by_key(|c| c.0);
    cells.into_iter().map(|c| c.1).collect()
}

/// `data` compressed with each tool's own encoder (the crates ingest decodes with).
pub fn compress(c: guidance_ingest::Compression, data: &[u8]) -> Vec<u8> {
    match c {
        guidance_ingest::Compression::Gzip => {
            let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
            e.write_all(data).unwrap();
            e.finish().unwrap()
        }
        guidance_ingest::Compression::Zstd => zstd::encode_all(data, 3).unwrap(),
        guidance_ingest::Compression::Xz => {
            let mut e = xz2::write::XzEncoder::new(Vec::new(), 6);
            e.write_all(data).unwrap();
            e.finish().unwrap()
        }
        guidance_ingest::Compression::Bzip2 => {
            let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::default());
            e.write_all(data).unwrap();
            e.finish().unwrap()
        }
    }
}
