//! Ingest must agree with cantools on every decoded value, from candump, ASC, MCAP, BLF and MF4,
//! and with python-can on every frame of the binary logs.

mod common;

use common::signal_cells;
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
    common::ingest_with(&data(log), &data("peer.dbc"))
}

fn assert_matches_peer(log: &str, expected_csv: &str) {
    let (tmp, summary) = ingest(log);
    let cells = signal_cells(&tmp.path().join("run"));
    let exp = expected(expected_csv);
    assert_eq!(cells.len(), exp.len(), "{log}: signal count");
    assert_eq!(summary.counts.signals, exp.len() as u64);
    for (i, e) in exp.iter().enumerate() {
        let c = &cells[i];
        let (ti, mi, si, vi) = (c.t, c.message.as_str(), c.signal.as_str(), c.value);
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

/// python-can's BLFWriter and MF4Writer (through asammdf) output of peer.log.
#[test]
fn blf_decodes_as_cantools_does() {
    assert_matches_peer("peer.blf", "peer.expected.csv");
}

#[test]
fn mf4_decodes_as_cantools_does() {
    assert_matches_peer("peer.mf4", "peer.expected.csv");
}

/// Every frame of a binary log against python-can's `LogReader` of the same file
/// (`blf_mf4_frames.py`): time, channel, id, flags, length and bytes. python-can's channels are
/// 0-based for BLF (its reader subtracts 1 from the stored channel, its writer adds 1); the bus
/// column keeps the channel as stored, as CANalyzer shows it.
fn assert_frames_match_python_can(log: &str, frames_csv: &str, channel_offset: u32) {
    use guidance_run::polars::prelude::*;
    let (tmp, summary) = ingest(log);
    let df = guidance_run::read_table(&tmp.path().join("run/frames.parquet")).unwrap();
    let text = std::fs::read_to_string(data(frames_csv)).unwrap();
    let peer: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(df.height(), peer.len(), "{log}: frame count");
    assert_eq!(summary.counts.frames, peer.len() as u64);
    assert_eq!(summary.counts.rejected, 0, "{log}");
    let t = df.column("t_s").unwrap().f64().unwrap().clone();
    let bus = guidance_run::str_values(&df, "bus").unwrap();
    let id = df.column("id").unwrap().u32().unwrap().clone();
    let dlc = df.column("dlc").unwrap().u8().unwrap().clone();
    let bytes = df.column("data").unwrap().binary().unwrap().clone();
    let flag = |name: &str| df.column(name).unwrap().bool().unwrap().clone();
    let flags: Vec<(usize, BooleanChunked)> = ["extended", "remote", "fd", "brs", "esi", "error"]
        .iter()
        .enumerate()
        .map(|(k, n)| (3 + k, flag(n)))
        .collect();
    for (i, p) in peer.iter().enumerate() {
        let ti = t.get(i).unwrap();
        let tp: f64 = p[0].parse().unwrap();
        assert!(
            (ti - tp).abs() < 1.5e-6,
            "{log} frame {i}: t {ti} vs python-can {tp}"
        );
        let channel = p[1].parse::<u32>().unwrap() + channel_offset;
        assert_eq!(
            bus[i].as_deref(),
            Some(channel.to_string().as_str()),
            "{log} frame {i}: channel"
        );
        assert_eq!(id.get(i).unwrap().to_string(), p[2], "{log} frame {i}: id");
        for (col, f) in &flags {
            assert_eq!(
                f.get(i).unwrap(),
                p[*col] == "1",
                "{log} frame {i}: flag column {col}"
            );
        }
        let fd = p[5] == "1";
        let len = guidance_ingest::frame::len_for_dlc(dlc.get(i).unwrap(), fd).unwrap();
        assert_eq!(len.to_string(), p[9], "{log} frame {i}: DLC");
        let hex: String = bytes
            .get(i)
            .unwrap()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(hex, p[10], "{log} frame {i}: data");
    }
}

#[test]
fn blf_frames_are_python_cans() {
    assert_frames_match_python_can("peer.blf", "peer.blf.frames.csv", 1);
    assert_frames_match_python_can("kinds.blf", "kinds.blf.csv", 1);
}

#[test]
fn mf4_frames_are_python_cans() {
    assert_frames_match_python_can("peer.mf4", "peer.mf4.frames.csv", 0);
    assert_frames_match_python_can("kinds.mf4", "kinds.mf4.csv", 0);
}

#[test]
fn ros2_mcap_decodes_as_cantools_does() {
    assert_matches_peer("peer.mcap", "peer.mcap.expected.csv");
}

/// The `label` column against cantools' `decode_choices=True` (peer.labels.csv, written by
/// make_labels.py): the value table's name where the raw value has one, null elsewhere.
fn assert_labels_match_peer(log: &str) {
    let (tmp, _) = ingest(log);
    let cells = signal_cells(&tmp.path().join("run"));
    let text = std::fs::read_to_string(data("peer.labels.csv")).unwrap();
    let peer: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(cells.len(), peer.len(), "{log}: signal count");
    let mut labelled = 0;
    for (i, p) in peer.iter().enumerate() {
        assert_eq!(cells[i].signal, p[1], "{log} row {i}");
        let want = (!p[2].is_empty()).then_some(p[2]);
        assert_eq!(
            cells[i].label.as_deref(),
            want,
            "{log} row {i} {}: label",
            p[1]
        );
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
    // The bus names read back (an enum column with its categories fixed before the first bus
    // was seen read back as nulls).
    let buses = guidance_run::str_values(&fa, "bus").unwrap();
    assert_eq!(buses[0].as_deref(), Some("can0"));
    assert!(buses.iter().any(|b| b.as_deref() == Some("can1")));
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
        assert_eq!(
            (&inputs[0]["role"], &inputs[1]["role"]),
            (&"log".into(), &"dbc".into())
        );
    }
}

/// `timestamps relative` counts from the previous event, the first from the `date` header
/// (#22): 2023-11-14 22:13:20 UTC is 1_700_000_000 s, the first frame 1.5 ms after it.
#[test]
fn relative_asc_times_start_at_the_date_header() {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("rel.asc");
    std::fs::write(
        &log,
        "date Tue Nov 14 22:13:20.000 2023\nbase hex  timestamps relative\n\
         no internal events logged\n\
         0.001500 1  123 Rx d 1 01\n0.002000 1  123 Rx d 1 02\n",
    )
    .unwrap();
    let (run, s) = common::ingest_with(&log, &data("peer.dbc"));
    assert_eq!(s.start_unix_ns, Some(1_700_000_000_001_500_000));
    let f = guidance_run::read_frames(&run.path().join("run/frames.parquet")).unwrap();
    let t: Vec<i64> = f.iter().map(|f| f.t_ns).collect();
    assert_eq!(t, [1_700_000_000_001_500_000, 1_700_000_000_003_500_000]);
}
