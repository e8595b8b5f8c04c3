#![no_main]
//! Any bytes as TRC lines: every line is a frame, a reject or a meta line, never a panic.
use guidance_ingest::trc::TrcParser;
use guidance_ingest::BusNames;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut p = TrcParser::default();
    let mut buses = BusNames::default();
    for (i, line) in data.split(|&b| b == b'\n').enumerate() {
        let _ = p.parse_line(line, i as u64 + 1, &mut buses);
    }
});
