#![no_main]
//! Any text as each TOML input (first byte: 0 vehicle, 1 line, 2 unit map, 3 thresholds,
//! 4 clearance): a value or an error, never a panic.
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn dbc() -> &'static guidance_ingest::Database {
    static D: OnceLock<guidance_ingest::Database> = OnceLock::new();
    D.get_or_init(|| {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/can/guidance.dbc");
        guidance_ingest::Database::load(&p).expect("the shipped DBC loads")
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let text = String::from_utf8_lossy(rest);
    match which % 5 {
        0 => {
            let _ = guidance_model::Vehicle::parse(&text, "fuzz.toml");
        }
        1 => {
            let _ = guidance_model::Line::parse(&text, "fuzz.toml");
        }
        2 => {
            let _ = guidance_ingest::UnitMap::parse(&text, "fuzz.toml", dbc());
        }
        3 => {
            let _ = guidance_compare::thresholds::Thresholds::parse(&text, "fuzz.toml");
        }
        _ => {
            let _ = guidance_compare::risk::RiskOptions::parse(&text, "fuzz.toml");
        }
    }
});
