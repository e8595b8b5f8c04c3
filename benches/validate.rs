//! `guidance validate` on the shipped sample, calibration included: wall time of the whole
//! command (median of 3) and the simulations the calibration needed. Target: under 15 s.
//!
//! `cargo bench --bench validate`

use std::path::Path;
use std::process::Command;
use std::time::Instant;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let mut times = Vec::new();
    let mut summary = serde_json::Value::Null;
    for k in 0..3 {
        let out = dir.path().join(format!("v{k}"));
        let t = Instant::now();
        let o = Command::new(env!("CARGO_BIN_EXE_guidance"))
            .current_dir(root)
            .args([
                "validate",
                "data/sample/fig20.log",
                "--quiet",
                "--json",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        times.push(t.elapsed().as_secs_f64());
        assert!(
            o.status.code() == Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        summary = serde_json::from_slice(&o.stdout).unwrap();
    }
    times.sort_by(f64::total_cmp);
    let cal = &summary["calibration"];
    println!(
        "validate data/sample/fig20.log: median {:.2} s (runs {:?}), {} simulations in the calibration ({} iterations), target < 15 s",
        times[1],
        times.iter().map(|t| (t * 100.0).round() / 100.0).collect::<Vec<_>>(),
        cal["simulations"],
        cal["iterations"]
    );
}
