//! Ingest throughput and memory: writes an N-frame candump log of the shipped DBC (24 control
//! units and the speed message, realistic values), ingests it into a complete run directory
//! with the unit map, and prints frames/s and peak RSS.
//!
//! `cargo bench -p guidance-ingest --bench ingest [-- FRAMES]` (default 1,000,000).
//! `INGEST_BENCH_LOG=/tmp/bench.log` keeps the log it writes, for profiling the CLI on it.

use guidance_ingest::{candump, ingest_log, CanFrame, Database, IngestJob, UnitMap};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let n: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dbc = root.join("data/can/guidance.dbc");
    let map_path = root.join("data/can/units.toml");
    let db = Database::load(&dbc).unwrap();
    let map = UnitMap::load(&map_path, &db).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    // INGEST_BENCH_LOG=path keeps the generated log, e.g. to profile `guidance ingest` on it
    let log = std::env::var_os("INGEST_BENCH_LOG")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| tmp.path().join("bench.log"));

    let mut w = std::io::BufWriter::new(std::fs::File::create(&log).unwrap());
    let mut line = String::new();
    let mut t_ns = 1_700_000_000_000_000_000i64;
    for k in 0..n {
        let u = (k % 25) as usize;
        let (mi, values): (usize, Vec<f64>) = if u == 24 {
            (
                map.speed.message as usize,
                vec![
                    25.0 + (k as f64 * 1e-5).sin(),
                    k as f64 * 0.01,
                    (k / 25 % 16) as f64,
                ],
            )
        } else {
            let ch = &map.units[u];
            let x = k as f64 * 1e-4;
            (
                ch.message as usize,
                vec![
                    10.0 + x.sin(),
                    25.0 + 5.0 * x.cos(),
                    12.5,
                    0.3,
                    2.0,
                    (k / 25 % 16) as f64,
                ],
            )
        };
        let m = &db.messages[mi];
        let mut f = CanFrame::new(t_ns, 0);
        f.id = m.id;
        f.len = m.size as u8;
        f.dlc = m.size as u8;
        for (s, v) in m.signals.iter().zip(values) {
            s.write_bits(&mut f.data, s.raw_for(v));
        }
        line.clear();
        candump::format_line(&f, "can0", &mut line);
        w.write_all(line.as_bytes()).unwrap();
        t_ns += 200_000;
    }
    w.flush().unwrap();
    drop(w);
    let bytes = std::fs::metadata(&log).unwrap().len();
    let rss_before = peak_rss_mib();

    let out = tmp.path().join("run");
    let job = IngestJob {
        log: &log,
        format: None,
        db: &db,
        dbc_path: &dbc,
        map: Some((&map, &map_path)),
        out: &out,
    };
    let start = Instant::now();
    let s = ingest_log(&job, &|_| {}).unwrap();
    let secs = start.elapsed().as_secs_f64();
    assert_eq!(s.counts.frames, n);
    assert_eq!(s.counts.decoded, n);
    println!(
        "ingest: {n} frames ({:.1} MiB candump) in {secs:.3} s = {:.2} M frames/s, {:.1} MB/s; {} signals, {} unit samples; peak RSS {:.1} MiB (before ingest {:.1} MiB)",
        bytes as f64 / 1048576.0,
        n as f64 / secs / 1e6,
        bytes as f64 / secs / 1e6,
        s.counts.signals,
        s.counts.unit_samples,
        peak_rss_mib(),
        rss_before
    );
}
