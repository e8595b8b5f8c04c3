//! Inputs that crashed the fuzz targets once (overflow in timestamps and ASC dates, a chunk
//! size the mcap crate cannot allocate): each must now read as rejects or errors, never panic.

use guidance_ingest::asc::AscParser;
use guidance_ingest::mcap_ros2::{check_chunk_sizes, for_each_message_guarded, McapItem};
use guidance_ingest::{candump, BusNames};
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
