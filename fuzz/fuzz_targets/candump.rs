#![no_main]
//! Any bytes as candump lines: a frame or a reject, never a panic, the same through the fast path as
//! through the general parser; frames print back and re-parse equal.
use guidance_ingest::{candump, BusNames};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut buses = BusNames::default();
    let mut general = BusNames::default();
    for (i, line) in data.split(|&b| b == b'\n').enumerate() {
        let parsed = candump::parse_line(line, i as u64 + 1, &mut buses);
        // the fast path reads every line as the general parser does
        assert_eq!(parsed, candump::parse_line_general(line, i as u64 + 1, &mut general));
        assert_eq!(buses.names(), general.names());
        if let Ok(f) = parsed {
            let mut out = String::new();
            candump::format_line(&f, buses.name(f.bus), &mut out);
            let mut b2 = BusNames::default();
            let g = candump::parse_line(out.trim_end().as_bytes(), f.line, &mut b2).expect("formatted frame re-parses");
            // candump keeps microseconds
            assert_eq!((g.id, g.extended, g.fd, g.remote, g.error, g.dlc, g.payload()), (f.id, f.extended, f.fd, f.remote, f.error, f.dlc, f.payload()));
        }
    }
});
