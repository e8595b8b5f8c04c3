#![no_main]
//! Any bytes as candump lines: a frame or a reject, never a panic, the same through the fast path as
//! through the general parser, and through the one-pass reader of a whole log as a line at a time;
//! frames print back and re-parse equal.
use guidance_ingest::{candump, BusNames};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // the whole log's one-pass reader: where it reads a frame, the line reads as the same one
    let (mut at, mut lineno) = (0, 0u64);
    let (mut whole, mut by_line) = (BusNames::default(), BusNames::default());
    // one frame read into line after line, as the log reader does
    let mut f = guidance_ingest::CanFrame::new(0, 0);
    while at < data.len() {
        lineno += 1;
        let end = data[at..].iter().position(|&b| b == b'\n').map_or(data.len(), |p| at + p + 1);
        if let Some(next) = candump::parse_common_into(data, at, lineno, &mut whole, &mut f) {
            assert_eq!(next, end);
            let text = guidance_ingest::text::trim_end(&data[at..end]);
            assert_eq!(candump::parse_line(text, lineno, &mut by_line), Ok(f));
            assert_eq!(whole.names(), by_line.names());
        }
        at = end;
    }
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
