//! Ingest must agree with cantools on every decoded value, from candump, ASC and MCAP.

use guidance_ingest::{ingest_log, Database, IngestJob};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/peers")
        .join(name)
}

struct Expected {
    t: f64,
    message: String,
    signal: String,
    value: f64,
}

fn expected(name: &str) -> Vec<Expected> {
    let text = std::fs::read_to_string(data(name)).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Expected {
                t: f[0].parse().unwrap(),
                message: f[1].into(),
                signal: f[2].into(),
                value: f[3].parse().unwrap(),
            }
        })
        .collect()
}

fn ingest(log: &str) -> (tempfile::TempDir, guidance_ingest::IngestSummary) {
    let dbc = data("peer.dbc");
    let db = Database::load(&dbc).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let job = IngestJob {
        log: &data(log),
        format: None,
        db: &db,
        dbc_input: &guidance_run::InputFile::hash(&dbc).unwrap(),
        map: None,
        unit_view_note: None,
        out: &out,
    };
    let s = ingest_log(&job, &|_| {}).unwrap();
    (tmp, s)
}

fn assert_matches_peer(log: &str, expected_csv: &str) {
    let (tmp, summary) = ingest(log);
    let df = guidance_run::read_table(&tmp.path().join("run/signals.parquet")).unwrap();
    let t = df.column("t_s").unwrap().f64().unwrap().clone();
    let msg = guidance_run::str_values(&df, "message").unwrap();
    let sig = guidance_run::str_values(&df, "signal").unwrap();
    let val = df.column("value").unwrap().f64().unwrap().clone();
    let exp = expected(expected_csv);
    assert_eq!(df.height(), exp.len(), "{log}: signal count");
    for (i, e) in exp.iter().enumerate() {
        let (ti, mi, si, vi) = (
            t.get(i).unwrap(),
            msg[i].as_deref().unwrap(),
            sig[i].as_deref().unwrap(),
            val.get(i).unwrap(),
        );
        assert_eq!(
            (mi, si),
            (e.message.as_str(), e.signal.as_str()),
            "{log} row {i}"
        );
        assert!(
            (ti - e.t).abs() < 1.5e-6,
            "{log} row {i}: t {ti} vs {}",
            e.t
        );
        let tol = 1e-9 * e.value.abs().max(1e-300);
        assert!(
            (vi - e.value).abs() <= tol,
            "{log} row {i} {mi}.{si}: {vi} vs cantools {}",
            e.value
        );
    }
    let c = &summary.counts;
    assert_eq!(
        c.lines,
        c.frames + c.rejected + c.meta,
        "{log}: every line is a frame, a reject or a header"
    );
    assert_eq!(
        c.frames,
        c.decoded + c.undecoded.values().sum::<u64>(),
        "{log}: every frame decodes or is counted"
    );
}

#[test]
fn candump_decodes_as_cantools_does() {
    assert_matches_peer("peer.log", "peer.expected.csv");
}

#[test]
fn asc_decodes_as_cantools_does() {
    assert_matches_peer("peer.asc", "peer.expected.csv");
}

#[test]
fn ros2_mcap_decodes_as_cantools_does() {
    assert_matches_peer("peer.mcap", "peer.mcap.expected.csv");
}

/// The `label` column against cantools' `decode_choices=True` (peer.labels.csv, written by
/// make_labels.py): the value table's name where the raw value has one, null elsewhere.
fn assert_labels_match_peer(log: &str) {
    let (tmp, _) = ingest(log);
    let df = guidance_run::read_table(&tmp.path().join("run/signals.parquet")).unwrap();
    let sig = guidance_run::str_values(&df, "signal").unwrap();
    let label = guidance_run::str_values(&df, "label").unwrap();
    let text = std::fs::read_to_string(data("peer.labels.csv")).unwrap();
    let peer: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(df.height(), peer.len(), "{log}: signal count");
    let mut labelled = 0;
    for (i, p) in peer.iter().enumerate() {
        assert_eq!(sig[i].as_deref(), Some(p[1]), "{log} row {i}");
        let want = (!p[2].is_empty()).then_some(p[2]);
        assert_eq!(label[i].as_deref(), want, "{log} row {i} {}: label", p[1]);
        labelled += usize::from(want.is_some());
    }
    assert!(labelled > 100, "the peer log exercises the value table");
}

#[test]
fn candump_labels_values_as_cantools_does() {
    assert_labels_match_peer("peer.log");
}

#[test]
fn asc_labels_values_as_cantools_does() {
    assert_labels_match_peer("peer.asc");
}

#[test]
fn candump_and_asc_give_the_same_frames() {
    let (a, sa) = ingest("peer.log");
    let (b, sb) = ingest("peer.asc");
    assert_eq!(sa.counts.frames, sb.counts.frames);
    assert_eq!(
        sa.start_unix_ns,
        sb.start_unix_ns.map(|s| s + 866_000),
        "ASC header date is the candump clock to the second"
    );
    let fa = guidance_run::read_table(&a.path().join("run/frames.parquet")).unwrap();
    let fb = guidance_run::read_table(&b.path().join("run/frames.parquet")).unwrap();
    for col in ["id", "extended", "fd", "remote", "dlc", "data"] {
        assert!(
            fa.column(col).unwrap().equals(fb.column(col).unwrap()),
            "column {col} differs"
        );
    }
    // The log's undecoded frames are the unknown id 0x7FF and remote frames of 0x281.
    assert!(sa.counts.undecoded["unknown_id"] > 0 && sa.counts.undecoded["remote_frame"] > 0);
}

#[test]
fn the_manifest_hashes_each_input_as_sha256sum_does() {
    // coreutils `sha256sum` of the peer files; the log's entry comes from the parsing pass.
    let dbc_sha = "96b362b64854c851aa7ea1d03b396c6c71d562803b3f9bf2524a2d5d0afd3b05";
    for (log, sha, bytes) in [
        (
            "peer.log",
            "73f95ec78f38c22c3c0039f1466a27bc2decc9c7f1c648cc0ad199efc1a26e5f",
            278_693,
        ),
        (
            "peer.asc",
            "b243fa0a0a61c817396890c9b3fd7c52aee1d5079e41654f2b3f5eb711ed9c9c",
            448_402,
        ),
        (
            "peer.mcap",
            "cb079eb4c91033ca9c899b1ac0ea9a6e3c69dfce83588d65d8bb51182e8a8488",
            150_184,
        ),
    ] {
        let (tmp, _) = ingest(log);
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(tmp.path().join("run/manifest.json")).unwrap())
                .unwrap();
        let inputs = m["inputs"].as_array().unwrap();
        assert_eq!(inputs.len(), 2, "{log}: the log and the DBC");
        assert!(inputs[0]["path"].as_str().unwrap().ends_with(log));
        assert_eq!(inputs[0]["sha256"], sha, "{log}");
        assert_eq!(inputs[0]["bytes"], bytes, "{log}");
        assert_eq!(inputs[1]["sha256"], dbc_sha);
    }
}
