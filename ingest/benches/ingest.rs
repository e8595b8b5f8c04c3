//! Ingest throughput and memory: writes an N-frame candump log of the shipped DBC (24 control
//! units and the speed message, realistic values), ingests it into a complete run directory
//! with the unit map, and prints frames/s and peak RSS.
//!
//! `cargo bench -p guidance-ingest --bench ingest [-- FRAMES]` (default 1,000,000).
//! `INGEST_BENCH_LOG=/tmp/bench.log` keeps the log it writes, for profiling the CLI on it.

use guidance_ingest::{candump, ingest_log, BusNames, CanFrame, Database, IngestJob, UnitMap};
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

/// CPU seconds this process has used, all threads (user + system), from /proc/self/stat.
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // fields after the parenthesised command name; utime and stime are the 12th and 13th
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = rest
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|v| v.parse().ok())
        .collect();
    f.iter().sum::<f64>() / 100.0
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

    // The log through the reader and the decoder alone (no tables), without and then with the
    // manifest's sha256 in the same pass, as ingest reads it: the second is what one core could
    // reach if writing the tables cost nothing.
    let parse_pass = |hash: bool| -> (f64, usize) {
        let start = Instant::now();
        let (mut buses, mut decoded, mut signals, mut lineno) =
            (BusNames::default(), Vec::new(), 0usize, 0u64);
        let mut each = |line: &[u8], _| {
            lineno += 1;
            let f = candump::parse_line(guidance_ingest::text::trim_end(line), lineno, &mut buses)
                .expect("the bench log parses");
            decoded.clear();
            db.decode(&f, &mut decoded).expect("the bench log decodes");
            signals += decoded.len();
            Ok::<(), std::io::Error>(())
        };
        let file = std::fs::File::open(&log).unwrap();
        if hash {
            let mut r = guidance_run::HashingReader::new(file);
            guidance_ingest::text::for_each_line(&mut r, &mut each, |e| e).unwrap();
            assert_eq!(r.finish(&log).bytes, bytes);
        } else {
            guidance_ingest::text::for_each_line(file, &mut each, |e| e).unwrap();
        }
        (start.elapsed().as_secs_f64(), signals)
    };
    let (parse_s, signals) = parse_pass(false);
    println!(
        "read + parse + decode only: {parse_s:.3} s = {:.2} M frames/s",
        n as f64 / parse_s / 1e6
    );
    let (ceiling_s, _) = parse_pass(true);
    println!(
        "ceiling on one core with no tables written: {:.2} M frames/s (read + sha256 + parse + decode in one pass: {ceiling_s:.3} s on one thread)",
        n as f64 / ceiling_s / 1e6
    );

    let out = tmp.path().join("run");
    let job = IngestJob {
        log: &log,
        format: None,
        db: &db,
        dbc_input: &guidance_run::InputFile::hash(&dbc).unwrap(),
        map: Some((&map, &guidance_run::InputFile::hash(&map_path).unwrap())),
        unit_view_note: None,
        out: &out,
    };
    let (start, cpu0) = (Instant::now(), cpu_s());
    let s = ingest_log(&job, &|_| {}).unwrap();
    let secs = start.elapsed().as_secs_f64();
    let cpu = cpu_s() - cpu0;
    assert_eq!(s.counts.frames, n);
    assert_eq!(s.counts.decoded, n);
    assert_eq!(
        s.counts.signals, signals as u64,
        "both passes decode the same signals"
    );
    println!(
        "ingest: {n} frames ({:.1} MiB candump) in {secs:.3} s = {:.2} M frames/s, {:.1} MB/s; CPU {cpu:.2} s (all threads, {:.2} M frames per CPU-s); {} signals, {} unit samples; peak RSS {:.1} MiB (before ingest {:.1} MiB)",
        bytes as f64 / 1048576.0,
        n as f64 / secs / 1e6,
        bytes as f64 / secs / 1e6,
        n as f64 / cpu / 1e6,
        s.counts.signals,
        s.counts.unit_samples,
        peak_rss_mib(),
        rss_before
    );
}
