//! Compressed logs read as the plain ones: gzip, zstd, xz and bzip2 around candump, BLF
//! (streamed), MCAP and MF4 (decompressed into memory), known by their magic bytes under a name
//! that tells nothing; the manifest hashes the file as given.

mod common;

use common::compress;
use guidance_ingest::Compression;
use std::path::{Path, PathBuf};

fn peer(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/peers")
        .join(name)
}

const ALL: [Compression; 4] = [
    Compression::Gzip,
    Compression::Zstd,
    Compression::Xz,
    Compression::Bzip2,
];

fn frames(run: &Path) -> guidance_run::polars::prelude::DataFrame {
    guidance_run::read_table(&run.join("frames.parquet")).unwrap()
}

fn manifest(run: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(run.join("manifest.json")).unwrap()).unwrap()
}

fn assert_same_as_plain(name: &str, c: Compression) {
    let plain = peer(name);
    let (a, sa) = common::ingest_with(&plain, &peer("peer.dbc"));
    let tmp = tempfile::tempdir().unwrap();
    // A name that tells nothing: the magic bytes decide.
    let packed = tmp.path().join("log.bin");
    std::fs::write(&packed, compress(c, &std::fs::read(&plain).unwrap())).unwrap();
    let (b, sb) = common::ingest_with(&packed, &peer("peer.dbc"));
    assert_eq!(sa.format, sb.format, "{name} {c:?}");
    assert_eq!(
        format!("{:?}", sa.counts),
        format!("{:?}", sb.counts),
        "{name} {c:?}"
    );
    assert_eq!(sa.start_unix_ns, sb.start_unix_ns, "{name} {c:?}");
    let (ra, rb) = (a.path().join("run"), b.path().join("run"));
    let (fa, fb) = (frames(&ra), frames(&rb));
    assert!(
        fa.height() > 0 && fa.equals_missing(&fb),
        "{name} {c:?}: frames differ"
    );
    let m = manifest(&rb);
    let log = &m["inputs"][0];
    let want = guidance_run::InputFile::hash(&packed).unwrap();
    assert_eq!(
        log["sha256"],
        want.sha256.as_str(),
        "{name} {c:?}: the file as given"
    );
    assert_eq!(log["bytes"], want.bytes, "{name} {c:?}");
    assert_eq!(m["details"]["compression"], c.name(), "{name}");
    assert!(manifest(&ra)["details"].get("compression").is_none());
}

#[test]
fn each_compression_around_candump_gives_the_plain_logs_frames() {
    for c in ALL {
        assert_same_as_plain("peer.log", c);
    }
}

#[test]
fn compressed_asc_blf_mcap_and_mf4_give_the_plain_logs_frames() {
    assert_same_as_plain("peer.asc", Compression::Xz);
    assert_same_as_plain("peer.blf", Compression::Gzip);
    assert_same_as_plain("kinds.blf", Compression::Bzip2);
    assert_same_as_plain("peer.mcap", Compression::Zstd);
    assert_same_as_plain("peer.mf4", Compression::Gzip);
}

/// A cut .gz keeps the frames before the cut and ends with one reject naming the damage; the
/// counts still add up and the hash is the cut file's.
#[test]
fn a_cut_compressed_log_ends_with_a_reject() {
    let text = std::fs::read(peer("peer.log")).unwrap();
    let z = compress(Compression::Gzip, &text);
    let tmp = tempfile::tempdir().unwrap();
    let cut = tmp.path().join("cut.log.gz");
    std::fs::write(&cut, &z[..z.len() / 2]).unwrap();
    let (run, s) = common::ingest_with(&cut, &peer("peer.dbc"));
    let c = &s.counts;
    assert_eq!(c.lines, c.frames + c.rejected + c.meta);
    assert!(c.frames > 100, "{c:?}");
    assert!(c.rejects_by_reason["bad_record"] == 1, "{c:?}");
    let rejects = guidance_run::read_table(&run.path().join("run/rejects.parquet")).unwrap();
    let detail = guidance_run::str_values(&rejects, "detail").unwrap();
    let last = detail.last().unwrap().clone().unwrap();
    assert!(last.contains("gzip stream is damaged or cut"), "{last}");
    let log = &manifest(&run.path().join("run"))["inputs"][0];
    assert_eq!(
        log["sha256"],
        guidance_run::InputFile::hash(&cut).unwrap().sha256.as_str()
    );
}

/// A compressed file that is not a readable stream from its start, or a compressed MCAP
/// (read whole) that is cut, is an error naming the file and the compression.
#[test]
fn a_damaged_compressed_log_is_an_error_naming_the_compression() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.zst");
    std::fs::write(
        &bad,
        [0x28, 0xb5, 0x2f, 0xfd, 0xff, 0xff, 0xff, 0xff, 0, 0, 0],
    )
    .unwrap();
    let mcap = compress(
        Compression::Gzip,
        &std::fs::read(peer("peer.mcap")).unwrap(),
    );
    let cut = tmp.path().join("cut.mcap.gz");
    std::fs::write(&cut, &mcap[..mcap.len() / 2]).unwrap();
    let db = guidance_ingest::Database::load(&peer("peer.dbc")).unwrap();
    for (log, name) in [(&bad, "zstd"), (&cut, "gzip")] {
        let out = tmp.path().join("run");
        let job = guidance_ingest::IngestJob {
            log,
            format: None,
            db: &db,
            dbc_input: &guidance_run::InputFile::hash(&peer("peer.dbc")).unwrap(),
            map: None,
            unit_view_note: None,
            out: &out,
        };
        let e = guidance_ingest::ingest_log(&job, &|_| {}).unwrap_err();
        let msg = e.to_string();
        let file = log.file_name().unwrap().to_str().unwrap();
        assert!(msg.contains(file) && msg.contains(name), "{msg}");
        assert!(!out.exists());
    }
}
