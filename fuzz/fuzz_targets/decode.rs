#![no_main]
//! Any frame through the peer DBC (every layout kind): decodes or is undecoded, never a panic;
//! re-encoding the decoded integer signals reproduces their bits.
use guidance_ingest::{CanFrame, Database};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

static DB: OnceLock<Database> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let db = DB.get_or_init(|| Database::parse(include_str!("../../ingest/tests/data/peers/peer.dbc"), "peer.dbc").unwrap());
    if data.len() < 6 {
        return;
    }
    let mut f = CanFrame::new(0, 1);
    f.id = u32::from_le_bytes([data[0], data[1], data[2], data[3]]) & 0x1fff_ffff;
    f.extended = data[4] & 1 != 0;
    if !f.extended {
        f.id &= 0x7ff;
    }
    f.fd = data[4] & 2 != 0;
    f.remote = data[4] & 4 != 0;
    let payload = &data[5..data.len().min(5 + 64)];
    f.len = payload.len() as u8;
    f.data[..payload.len()].copy_from_slice(payload);
    let mut out = Vec::new();
    if db.decode(&f, &mut out).is_ok() {
        let msg = &db.messages[out[0].message as usize];
        for v in &out {
            let s = &msg.signals[v.signal as usize];
            let mut d = [0u8; 64];
            s.write_bits(&mut d, s.raw_bits(f.payload()));
            assert_eq!(s.raw_bits(&d[..f.payload().len()]), s.raw_bits(f.payload()));
        }
    }
});
