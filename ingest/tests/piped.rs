//! A log read from a pipe (a FIFO here, as `/dev/stdin` or `<(zstdcat …)` are) reads as the
//! same file on disk: detection's first bytes are not lost, whatever the format, compression
//! or `--format`; the manifest hashes every byte that came through the pipe.
#![cfg(unix)]

mod common;

use common::compress;
use guidance_ingest::{ingest_log, Compression, Database, IngestError, IngestJob, LogFormat};
use std::io::Write;
use std::path::{Path, PathBuf};

fn peer(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/peers")
        .join(name)
}

/// A FIFO at `dir/name` fed `data` by a thread; the thread ends when the FIFO is read whole
/// or its reader closes it.
fn fifo_with(dir: &Path, name: &str, data: Vec<u8>) -> (PathBuf, std::thread::JoinHandle<()>) {
    let path = dir.join(name);
    let made = std::process::Command::new("mkfifo")
        .arg(&path)
        .status()
        .expect("mkfifo");
    assert!(made.success(), "mkfifo {path:?}");
    let p = path.clone();
    let writer = std::thread::spawn(move || {
        // A reader that stops early closes its end and the write fails: that is its business.
        let _ = std::fs::File::create(&p).and_then(|mut f| f.write_all(&data));
    });
    (path, writer)
}

/// The FIFO's writer joined, given a minute: one whose reader never came waits for ever.
fn join_within_a_minute(writer: std::thread::JoinHandle<()>) {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !writer.is_finished() {
        assert!(std::time::Instant::now() < until, "the FIFO was never read");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    writer.join().unwrap();
}

/// `log` ingested with peer.dbc into `<out>/run`, on a thread given a minute: a reader that
/// opens a FIFO again after its writer is gone waits for ever, which fails here instead.
fn ingest(
    log: &Path,
    format: Option<LogFormat>,
    out: &Path,
) -> Result<guidance_ingest::IngestSummary, IngestError> {
    let (log, out) = (log.to_path_buf(), out.join("run"));
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let dbc = peer("peer.dbc");
        let db = Database::load(&dbc).unwrap();
        let job = IngestJob {
            log: &log,
            format,
            db: &db,
            dbc_input: &guidance_run::InputFile::hash(&dbc).unwrap(),
            map: None,
            unit_view_note: None,
            out: &out,
        };
        let _ = tx.send(ingest_log(&job, &|_| {}));
    });
    rx.recv_timeout(std::time::Duration::from_secs(60))
        .expect("ingest of a pipe ends")
}

fn manifest(run: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(run.join("manifest.json")).unwrap()).unwrap()
}

/// `bytes` through a FIFO and from a file read alike: counts, frames and the log's hash, and
/// nothing rejected.
fn assert_piped_as_file(what: &str, bytes: Vec<u8>, format: Option<LogFormat>) {
    let rejects = piped_as_file(what, bytes, format);
    assert_eq!(rejects.height(), 0, "{what}: nothing lost to detection");
}

/// As [`assert_piped_as_file`], rejects allowed (the same as the file's, returned).
fn piped_as_file(
    what: &str,
    bytes: Vec<u8>,
    format: Option<LogFormat>,
) -> guidance_run::polars::prelude::DataFrame {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("log.bin");
    std::fs::write(&file, &bytes).unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let sa = ingest(&file, format, &a).unwrap();
    let (fifo, writer) = fifo_with(tmp.path(), "fifo", bytes.clone());
    let sb = ingest(&fifo, format, &b).unwrap();
    join_within_a_minute(writer);
    assert_eq!(sa.format, sb.format, "{what}");
    assert_eq!(
        format!("{:?}", sa.counts),
        format!("{:?}", sb.counts),
        "{what}"
    );
    let (fa, fb) = (
        guidance_run::read_table(&a.join("run/frames.parquet")).unwrap(),
        guidance_run::read_table(&b.join("run/frames.parquet")).unwrap(),
    );
    assert!(
        fa.height() > 0 && fa.equals_missing(&fb),
        "{what}: frames differ"
    );
    let log = &manifest(&b.join("run"))["inputs"][0];
    let want = guidance_run::InputFile::hash(&file).unwrap();
    assert_eq!(
        log["sha256"],
        want.sha256.as_str(),
        "{what}: every byte piped"
    );
    assert_eq!(log["bytes"], bytes.len() as u64, "{what}");
    // Compared as files: the same rows make the same bytes.
    let rejects = |run: &Path| std::fs::read(run.join("run/rejects.parquet")).unwrap();
    assert!(rejects(&a) == rejects(&b), "{what}: rejects differ");
    guidance_run::read_table(&b.join("run/rejects.parquet")).unwrap()
}

#[test]
fn a_piped_text_log_reads_as_its_file_detected_or_named() {
    let text = std::fs::read(peer("peer.log")).unwrap();
    assert_piped_as_file("candump", text.clone(), None);
    // Named by --format, where detection reads only the compression's magic bytes: those
    // 8 bytes were lost before, the first line a reject.
    assert_piped_as_file("candump --format", text, Some(LogFormat::Candump));
    assert_piped_as_file("asc", std::fs::read(peer("peer.asc")).unwrap(), None);
}

#[test]
fn a_piped_compressed_or_binary_log_reads_as_its_file() {
    let text = std::fs::read(peer("peer.log")).unwrap();
    // bzip2 gives nothing until a whole block is in: detection reads the pipe far past 8 KiB.
    let bz = compress(Compression::Bzip2, &text);
    assert!(bz.len() > 8192, "{} bytes", bz.len());
    assert_piped_as_file("candump.bz2", bz, None);
    let blf = std::fs::read(peer("peer.blf")).unwrap();
    assert_piped_as_file("blf", blf.clone(), None);
    assert_piped_as_file(
        "blf.gz --format",
        compress(Compression::Gzip, &blf),
        Some(LogFormat::Blf),
    );
    // Read with random access: held in memory, hashed as it came.
    let mf4 = std::fs::read(peer("peer.mf4")).unwrap();
    assert_piped_as_file("mf4", mf4.clone(), None);
    assert_piped_as_file("mf4 --format", mf4, Some(LogFormat::Mf4));
    assert_piped_as_file("mcap", std::fs::read(peer("peer.mcap")).unwrap(), None);
    assert_piped_as_file(
        "mcap.gz",
        compress(
            Compression::Gzip,
            &std::fs::read(peer("peer.mcap")).unwrap(),
        ),
        None,
    );
}

/// A cut .gz through a pipe: the frames before the cut and one reject naming the damage, as
/// from the file; the hash is of the cut bytes piped.
#[test]
fn a_cut_compressed_log_through_a_pipe_ends_as_its_file_does() {
    let text = std::fs::read(peer("peer.log")).unwrap();
    let z = compress(Compression::Gzip, &text);
    let cut = z[..z.len() * 2 / 3].to_vec();
    let rejects = piped_as_file("cut candump.gz", cut, None);
    // The line the cut ends in, then the damage.
    assert_eq!(rejects.height(), 2);
    let detail = rejects.column("detail").unwrap().str().unwrap();
    let last = detail.get(1).unwrap();
    assert!(last.contains("gzip stream is damaged or cut"), "{last}");
}

#[test]
fn an_empty_pipe_is_an_empty_log() {
    let tmp = tempfile::tempdir().unwrap();
    let (fifo, writer) = fifo_with(tmp.path(), "fifo", Vec::new());
    let e = ingest(&fifo, None, tmp.path()).unwrap_err();
    join_within_a_minute(writer);
    assert!(matches!(e, IngestError::Empty { .. }), "{e}");
    assert!(e.to_string().contains("fifo: empty file"), "{e}");
}
