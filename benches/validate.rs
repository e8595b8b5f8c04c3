//! `guidance validate` on the shipped sample, calibration included, against one simulation of
//! the same run (`guidance simulate --speed-from` its measured run, every table written):
//! wall times interleaved (median of 3), their ratio and the simulations the calibration
//! needed. Target (#16): validate within 12 simulations' time.
//!
//! `cargo bench --bench validate`

use std::path::Path;
use std::process::Command;
use std::time::Instant;

fn run(root: &Path, args: &[&str], out: &Path) -> (f64, Vec<u8>) {
    let t = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(root)
        .args(args)
        .arg(out)
        .output()
        .unwrap();
    let dt = t.elapsed().as_secs_f64();
    assert!(
        o.status.code() == Some(0),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    (dt, o.stdout)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let (mut validate, mut simulate) = (Vec::new(), Vec::new());
    let mut summary = serde_json::Value::Null;
    for k in 0..3 {
        let out = dir.path().join(format!("v{k}"));
        let args = [
            "validate",
            "data/sample/fig20.log",
            "--quiet",
            "--json",
            "--out",
        ];
        let (t, stdout) = run(root, &args, &out);
        validate.push(t);
        summary = serde_json::from_slice(&stdout).unwrap();
        let measured = out.join("measured");
        let sim = dir.path().join(format!("s{k}"));
        let args = [
            "simulate",
            "--speed-from",
            measured.to_str().unwrap(),
            "--quiet",
            "--out",
        ];
        simulate.push(run(root, &args, &sim).0);
    }
    let cal = &summary["calibration"];
    let (v, s) = (median(validate.clone()), median(simulate.clone()));
    println!(
        "validate data/sample/fig20.log: median {v:.2} s (runs {:?}); one simulation of the run {s:.3} s (runs {:?}): validate = {:.1} simulations' time (target <= 12); {} simulations in the calibration ({} iterations)",
        validate.iter().map(|t| (t * 100.0).round() / 100.0).collect::<Vec<_>>(),
        simulate.iter().map(|t| (t * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
        v / s,
        cal["simulations"],
        cal["iterations"]
    );
}
