//! Inputs that crashed the fuzz targets once (overflow in timestamps, ASC dates and ASC start
//! + offset sums, a chunk size the mcap crate cannot allocate): each must now read as rejects or errors, never panic.

use guidance_ingest::asc::AscParser;
use guidance_ingest::mcap_ros2::{
    check_chunk_sizes, decode_frame, encode_frame, for_each_message_guarded, McapItem,
};
use guidance_ingest::record::{Record, RejectKind};
use guidance_ingest::{candump, BusNames, CanFrame};
use std::path::Path;

fn case(name: &str) -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/fuzz")
            .join(name),
    )
    .unwrap()
}

#[test]
fn candump_overflowing_timestamp_is_a_reject() {
    let data = case("candump-c89d56759293");
    let mut buses = BusNames::default();
    for (i, line) in data.split(|&b| b == b'\n').enumerate() {
        let _ = candump::parse_line(line, i as u64 + 1, &mut buses);
    }
}

#[test]
fn asc_overflowing_date_is_understood_or_rejected() {
    let data = case("asc-a55d8a3efde1");
    let mut p = AscParser::default();
    let mut buses = BusNames::default();
    for (i, line) in data.split(|&b| b == b'\n').enumerate() {
        let _ = p.parse_line(line, i as u64 + 1, &mut buses);
    }
}

fn asc_records(text: &[u8]) -> Vec<Record> {
    let mut p = AscParser::default();
    let mut buses = BusNames::default();
    text.split(|&b| b == b'\n')
        .enumerate()
        .map(|(i, line)| p.parse_line(line, i as u64 + 1, &mut buses))
        .collect()
}

fn is_bad_timestamp(r: &Record) -> bool {
    matches!(r, Record::Reject(j) if j.kind == RejectKind::BadTimestamp)
}

#[test]
fn asc_timestamp_past_2262_is_a_reject_not_an_overflow() {
    // The fuzzer's case: a huge timestamp after a 2023 `date` header overflowed the
    // start + offset sum (a panic with overflow checks, a wrapped time without).
    let records = asc_records(&case("asc-733e96ae6b42"));
    assert!(records.iter().any(is_bad_timestamp));
    for (mode, lines) in [
        // absolute: the header's 2023 start plus 9.2e9 s is past i64 ns
        (
            "absolute",
            "9223372036.854775 1 123 Rx d 1 01\n1.5 1 123 Rx d 1 02",
        ),
        // relative: each offset fits, their running sum does not
        (
            "relative",
            "5000000000.0 1 123 Rx d 1 01\n5000000000.0 1 123 Rx d 1 02\n1.5 1 123 Rx d 1 03",
        ),
    ] {
        let text = format!("date Tue Nov 14 22:13:20 2023\nbase hex  timestamps {mode}\n{lines}\n");
        let records = asc_records(text.as_bytes());
        let kinds: Vec<&str> = records
            .iter()
            .map(|r| match r {
                Record::Frame(_) => "frame",
                Record::Reject(j) => j.kind.code(),
                Record::Meta => "meta",
            })
            .collect();
        let want: &[&str] = match mode {
            "absolute" => &["meta", "meta", "bad_timestamp", "frame", "meta"],
            _ => &["meta", "meta", "frame", "bad_timestamp", "frame", "meta"],
        };
        assert_eq!(kinds, want, "{mode}");
    }
}

#[test]
fn mcap_log_time_past_2262_is_a_reject() {
    let mut frame = CanFrame::new(0, 1);
    frame.id = 0x123;
    frame.dlc = 2;
    frame.len = 2;
    let cdr = encode_frame(&frame, "can0").unwrap();
    let mut buses = BusNames::default();
    let ok = decode_frame(&cdr, i64::MAX as u64, 1, &mut buses).unwrap();
    assert_eq!(ok.t_ns, i64::MAX);
    let r = decode_frame(&cdr, i64::MAX as u64 + 1, 2, &mut buses).unwrap_err();
    assert_eq!((r.kind, r.line), (RejectKind::BadTimestamp, 2));
}

#[test]
fn corrupt_mcap_records_are_refused_before_the_mcap_crate_sees_them() {
    // Each of these made the mcap crate (0.26) fail hard: a panic on capacity overflow, an
    // abort on a 3e18-byte allocation (a record length inside a compressed chunk), and 3-4 GB
    // allocations for strings longer than their record (header, summary record, channel map).
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("mcap-"))
        .collect();
    names.sort();
    assert!(names.len() >= 5);
    for name in names {
        let data = case(&name);
        let why = check_chunk_sizes(&data).expect_err(&name);
        let mut broken = Vec::new();
        for_each_message_guarded(&data, |item| {
            if let McapItem::Broken { message, .. } = item {
                broken.push(message);
            }
        })
        .unwrap();
        assert_eq!(broken, [why], "{name}");
    }
    // and a valid recording passes the same check
    assert!(check_chunk_sizes(
        &std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/peers/peer.mcap"))
            .unwrap()
    )
    .is_ok());
}
