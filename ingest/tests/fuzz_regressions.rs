//! Inputs that crashed the fuzz targets once (overflow in timestamps and ASC dates, a chunk
//! size the mcap crate cannot allocate): each must now read as rejects or errors, never panic.

use guidance_ingest::asc::AscParser;
use guidance_ingest::mcap_ros2::{for_each_message_guarded, McapItem};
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
fn corrupt_mcap_chunks_are_broken_not_a_crash() {
    // the first made the mcap crate panic on capacity overflow, the second abort on an
    // allocation of 3e18 bytes (a record length inside a compressed chunk), the third
    // allocate 3.3 GB for a header string longer than its record
    for name in [
        "mcap-dffab62cd903",
        "mcap-4bf329792824",
        "mcap-oom-header",
        "mcap-oom-summary-string",
    ] {
        let data = case(name);
        let mut broken = Vec::new();
        let r = for_each_message_guarded(&data, |item| {
            if let McapItem::Broken { message, .. } = item {
                broken.push(message);
            }
        });
        assert!(
            r.is_err() || broken.len() == 1,
            "{name}: a corrupt chunk is reported: {r:?} {broken:?}"
        );
    }
}
