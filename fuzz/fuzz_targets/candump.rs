#![no_main]
//! Any bytes as candump lines: a frame or a reject, never a panic; frames print back and re-parse equal.
use guidance_ingest::{candump, BusNames};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut buses = BusNames::default();
    for (i, line) in data.split(|&b| b == b'\n').enumerate() {
        if let Ok(f) = candump::parse_line(line, i as u64 + 1, &mut buses) {
            let mut out = String::new();
            candump::format_line(&f, buses.name(f.bus), &mut out);
            let mut b2 = BusNames::default();
            let g = candump::parse_line(out.trim_end().as_bytes(), f.line, &mut b2).expect("formatted frame re-parses");
            // candump keeps microseconds
            assert_eq!((g.id, g.extended, g.fd, g.remote, g.error, g.dlc, g.payload()), (f.id, f.extended, f.fd, f.remote, f.error, f.dlc, f.payload()));
        }
    }
});
