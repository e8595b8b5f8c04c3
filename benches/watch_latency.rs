//! `guidance watch`: from a frame appended to the log to its alert on stdout (#27, target
//! at most 100 ms). A synthetic run stepped up to 75 km/h (t1-l front and t4-l back reach the
//! clearance) is appended to a file as a logger writes it, at `RATE` times its own pace
//! (default 2), in writes every 3 ms; each alert's frame is found by its `t_log_s` and the
//! time from the write that carried it to the alert's line on stdout is printed.
//!
//! Then the real-time factor: the same log, complete, followed at once (as fast as watch
//! reads it), its CPU seconds (user + system, `/usr/bin/time`) against the log's span, and
//! its resident memory sampled every 50 ms (the target: 10x real time on one core, memory
//! flat).
//!
//! `cargo bench --bench watch_latency [-- RATE [LOG]]`: LOG (a candump log) instead of the
//! 75 km/h run, e.g. the one-hour run of `KEEP=DIR scripts/bench_validate_hour.sh` at 20x for
//! memory over an hour of bus (resident memory is sampled while the log is appended).

use std::io::{BufRead, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn guidance(root: &Path, args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(root)
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let rate: f64 = args.first().and_then(|a| a.parse().ok()).unwrap_or(2.0);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let given = args.get(1).map(std::path::PathBuf::from);
    let src = given
        .clone()
        .unwrap_or_else(|| dir.path().join("run75.log"));
    let src_s = src.display().to_string();
    if given.is_none() {
        guidance(
            root,
            &[
                "synth",
                "--profile",
                "data/sample/run75-profile.toml",
                "--truth",
                "data/sample/fig20-truth.toml",
                "--seed",
                "75",
                "--quiet",
                "--out",
                &src_s,
            ],
        );
    }
    let lines: Vec<(f64, String)> = std::fs::read_to_string(&src)
        .unwrap()
        .lines()
        .map(|l| {
            (
                l[1..l.find(')').unwrap()].parse().unwrap(),
                format!("{l}\n"),
            )
        })
        .collect();
    let log = dir.path().join("live.log");
    std::fs::File::create(&log).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(root)
        .args(["watch", "--json", "--idle-exit-s", "2", "--follow"])
        .arg(&log)
        .arg("--out")
        .arg(dir.path().join("watch"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut got = Vec::new();
        for l in std::io::BufReader::new(stdout).lines() {
            let l = l.unwrap();
            let at = Instant::now();
            let v: serde_json::Value = serde_json::from_str(&l).unwrap();
            got.push((at, v));
        }
        got
    });
    // (the write's instant, the last log time it carried)
    let mut writes: Vec<(Instant, f64)> = Vec::new();
    let watch_pid = child.id();
    let mut rss_kb: Vec<u64> = Vec::new();
    let mut last_rss = Instant::now();
    {
        let mut f = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
        let t0 = lines[0].0;
        let start = Instant::now();
        let mut k = 0;
        while k < lines.len() {
            let due = t0 + start.elapsed().as_secs_f64() * rate;
            let mut chunk = String::new();
            while k < lines.len() && lines[k].0 <= due {
                chunk.push_str(&lines[k].1);
                k += 1;
            }
            if !chunk.is_empty() {
                f.write_all(chunk.as_bytes()).unwrap();
                f.flush().unwrap();
                writes.push((Instant::now(), lines[k - 1].0));
            }
            if last_rss.elapsed() >= Duration::from_millis(100) {
                rss_kb.extend(rss_of(watch_pid));
                last_rss = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(3));
        }
    }
    let status = child.wait().unwrap();
    let quarter = |q: usize| rss_kb.get(rss_kb.len() * q / 4).copied().unwrap_or(0) / 1024;
    println!(
        "watch following {} lines ({:.0} s of bus) appended at {rate}x: resident memory at a quarter, half, three quarters of it {} / {} / {} MB, peak {} MB ({} samples)",
        lines.len(),
        lines.last().unwrap().0 - lines[0].0,
        quarter(1),
        quarter(2),
        quarter(3),
        rss_kb.iter().max().copied().unwrap_or(0) / 1024,
        rss_kb.len()
    );
    let got = reader.join().unwrap();
    let mut latency_ms: Vec<(f64, String)> = Vec::new();
    for (at, a) in &got {
        let Some(t_log) = a["t_log_s"].as_f64() else {
            continue;
        };
        // The first write that carried a line at or after the alert's frame (1 us of slack
        // for the decimal text).
        let Some(w) = writes.iter().find(|w| w.1 >= t_log - 1e-6) else {
            continue;
        };
        let what = format!(
            "{} {}",
            a["kind"].as_str().unwrap_or("?"),
            a["end"].as_str().or(a["unit"].as_str()).unwrap_or("")
        );
        latency_ms.push((at.duration_since(w.0).as_secs_f64() * 1e3, what));
    }
    real_time_factor(root, &src, &lines, dir.path());
    if latency_ms.is_empty() {
        println!("watch: no alert with a frame time in this log ({status:?}): no latency");
        return;
    }
    let mut ms: Vec<f64> = latency_ms.iter().map(|l| l.0).collect();
    ms.sort_by(f64::total_cmp);
    let worst = latency_ms
        .iter()
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap();
    println!(
        "watch, frame appended to alert on stdout: {} alerts over {} lines appended at {rate}x in {} writes; median {:.1} ms, max {:.1} ms ({}); target <= 100 ms",
        ms.len(),
        lines.len(),
        writes.len(),
        ms[ms.len() / 2],
        worst.0,
        worst.1
    );
}

/// The complete log followed at once: CPU seconds against the log's span, and memory.
fn real_time_factor(root: &Path, log: &Path, lines: &[(f64, String)], dir: &Path) {
    let span = lines.last().unwrap().0 - lines[0].0;
    let mut child = Command::new("/usr/bin/time")
        .arg("-f")
        .arg("%e %U %S %M")
        .arg(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(root)
        .args(["watch", "--json", "--idle-exit-s", "0.5", "--follow"])
        .arg(log)
        .arg("--out")
        .arg(dir.join("watch-rtf"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The watch is /usr/bin/time's child: its RSS read from /proc while it runs.
    let time_pid = child.id();
    let mut rss_kb: Vec<u64> = Vec::new();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        let children =
            std::fs::read_to_string(format!("/proc/{time_pid}/task/{time_pid}/children"))
                .unwrap_or_default();
        if let Some(pid) = children.split_whitespace().next() {
            rss_kb.extend(pid.parse().ok().and_then(rss_of));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    let last = err.lines().last().unwrap_or("");
    let f: Vec<f64> = last
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    assert_eq!(f.len(), 4, "/usr/bin/time said: {err}");
    let cpu = f[1] + f[2];
    let quarter = |q: usize| rss_kb.get(rss_kb.len() * q / 4).copied().unwrap_or(0) / 1024;
    println!(
        "watch, the complete log at once: {} lines spanning {span:.1} s in {:.2} s wall ({:.2} s of it idle), {cpu:.2} CPU s: **{:.0}x real time on one core** (target 10x); resident memory at a quarter, half, three quarters of the run {} / {} / {} MB, peak {:.0} MB",
        lines.len(),
        f[0],
        0.5,
        span / cpu,
        quarter(1),
        quarter(2),
        quarter(3),
        f[3] / 1024.0
    );
}

/// A process's resident memory (KB), from /proc.
fn rss_of(pid: u32) -> Option<u64> {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()?
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}
