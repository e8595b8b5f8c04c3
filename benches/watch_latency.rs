//! `guidance watch`: from a frame appended to the log to its alert on stdout (#27, target
//! at most 100 ms). A synthetic run stepped up to 75 km/h (t1-l front and t4-l back reach the
//! clearance) is appended to a file as a logger writes it, at `RATE` times its own pace
//! (default 2), in writes every 3 ms; each alert's frame is found by its `t_log_s` and the
//! time from the write that carried it to the alert's line on stdout is printed.
//!
//! `cargo bench --bench watch_latency [-- RATE]`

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
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
}

fn main() {
    let rate: f64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(2.0);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("run75.log");
    let src_s = src.display().to_string();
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
    let lines: Vec<(f64, String)> = std::fs::read_to_string(&src)
        .unwrap()
        .lines()
        .map(|l| (l[1..l.find(')').unwrap()].parse().unwrap(), format!("{l}\n")))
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
            std::thread::sleep(Duration::from_millis(3));
        }
    }
    let status = child.wait().unwrap();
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
    assert!(!latency_ms.is_empty(), "no alert with a frame time ({status:?})");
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
