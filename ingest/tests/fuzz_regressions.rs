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
    let records: Vec<_> = data
        .split(|&b| b == b'\n')
        .enumerate()
        .map(|(i, line)| candump::parse_line(line, i as u64 + 1, &mut buses))
        .collect();
    // Line 17: `(17000000700.034194)`, the year 2508, past what i64 nanoseconds hold (2262).
    assert!(
        matches!(&records[16], Err(j) if j.kind == RejectKind::BadTimestamp),
        "{:?}",
        records[16]
    );
    // The well-formed lines around it are still frames.
    assert!(records[0].is_ok(), "{:?}", records[0]);
    assert!(records[17].is_ok(), "{:?}", records[17]);
}

#[test]
fn asc_overflowing_date_is_understood_or_rejected() {
    let data = case("asc-a55d8a3efde1");
    let records = asc_records(&data);
    // `date ... 2723` is past what i64 nanoseconds since 1970 hold (2262): the date line is a
    // bad_timestamp reject, and the frames keep their offsets from 0 (line 4 at 0.000000 s,
    // line 5 at 0.001896 s), never a wrapped time.
    assert!(is_bad_timestamp(&records[0]), "{:?}", records[0]);
    assert!(records[0] != Record::Meta);
    match (&records[3], &records[4]) {
        (Record::Frame(a), Record::Frame(b)) => {
            assert_eq!((a.t_ns, a.line), (0, 4));
            assert_eq!((b.t_ns, b.line), (1_896_000, 5));
        }
        other => panic!("lines 4 and 5 are frames: {other:?}"),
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
    // allocations for strings longer than their record (header, summary record, channel map),
    // and (2026-12-15) a 2.7 GB one after a chunk index whose u16->u64 map ends inside an
    // entry (the crate read the whole entry, then the compression name's length from the
    // wrong place).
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

#[test]
fn blf_object_claiming_two_gigabytes_is_a_reject_not_an_allocation() {
    // A top-level object header claiming 0x8000041E bytes (cargo fuzz: out-of-memory).
    let data = case("blf-oom-3767edf65fab");
    let mut buses = BusNames::default();
    let mut records = Vec::new();
    guidance_ingest::blf::for_each_record(&data[..], &mut buses, |r, _| {
        records.push(r.clone());
        Ok::<(), ()>(())
    })
    .unwrap();
    let last = records.last().unwrap();
    assert!(
        matches!(last, Record::Reject(r) if r.kind == RejectKind::BadRecord && r.detail.contains("claims 2147484702 bytes")),
        "{last:?}"
    );
}

#[test]
fn mf4_that_hung_the_reader_ends_with_an_answer() {
    // cargo fuzz: a timeout (a block chain linking back into itself, or 0-byte records).
    let data = case("mf4-timeout-71c9be56f3db");
    let mut buses = BusNames::default();
    let mut records = Vec::new();
    let r = guidance_ingest::mf4::for_each_record(&data, &mut buses, |rec, _| {
        records.push(rec.clone());
        assert!(records.len() < 1_000_000, "records without end");
        Ok::<(), ()>(())
    });
    // Its second data group's records are 0 bytes long (read for ever before): one reject.
    assert!(r.is_ok(), "{r:?}");
    assert!(
        records.iter().any(|r| matches!(r, Record::Reject(j) if j.detail.contains("data group 2") && j.detail.contains("0 bytes long"))),
        "{records:?}"
    );
}
