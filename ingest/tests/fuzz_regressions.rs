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
fn mcap_with_an_absurd_chunk_size_is_broken_not_a_crash() {
    let data = case("mcap-dffab62cd903");
    let mut frames = 0;
    let r = for_each_message_guarded(&data, |item| {
        if let McapItem::Frame { .. } = item {
            frames += 1;
        }
    });
    assert!(r.is_err(), "a corrupt chunk is an error");
}
