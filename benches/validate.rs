//! `guidance validate` on the shipped sample, calibration included, against one simulation of
//! the same run (`guidance simulate --speed-from` its measured run, every table written):
//! wall times interleaved (median of 3), their ratio and the simulations the calibration
//! needed. Target (#16): validate within 12 simulations' time.
//!
//! Then `validate --calibrate auto` on a synthetic 160 s run that is not the sample (the
//! fig. 20 profile, five parameters off by 20-50 %, seed 7) against one simulation of that
//! run: three rounds, the fastest of each and the medians. Target (#24): within 40
//! simulations' time, its diagnosis included.
//!
//! `cargo bench --bench validate` (`-- auto` for the second part alone)

use std::path::Path;
use std::process::Command;
use std::time::Instant;

fn run(root: &Path, args: &[&str], out: &Path) -> (f64, Vec<u8>) {
    run_with(root, args, out, &[0])
}

/// [`run`], any of the exit codes `ok` accepted (validate's 1 is a finished run that fails
/// its gate).
fn run_with(root: &Path, args: &[&str], out: &Path, ok: &[i32]) -> (f64, Vec<u8>) {
    let t = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(root)
        .args(args)
        .arg(out)
        .output()
        .unwrap();
    let dt = t.elapsed().as_secs_f64();
    assert!(
        o.status.code().is_some_and(|c| ok.contains(&c)),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    (dt, o.stdout)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The case (#24) with another seed: aux spring, secondary damping, kv, magnet mass
/// and primary damping off, a load split, a bus delay and five sensor offsets.
const AUTO_TRUTH: &str = "bus_start_unix_s = 1765000000.0\ngap_noise_mm = 0.02\n\
    current_noise_a = 0.05\nupdate_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\n\
    dropped_fraction = 0.02\nunit_delay_s = 0.2\nspikes = 8\nspike_mm = 2.0\n\
    load_split = 0.03\n[parameters]\naux_spring_n_per_m = 180000\n\
    secondary_damping_ns_per_m = 10400\nkv_v_s_per_m = 2400\nmagnet_mass_kg = 540\n\
    primary_damping_ns_per_m = 30000\n[sensor_offset_mm]\nt1-rb = -0.8\nj1-rf = 0.5\n\
    t3-lb = -0.4\nt3-rb = 0.7\nt2-lf = 0.3\n";

fn auto(root: &Path, dir: &Path) {
    let truth = dir.join("auto-truth.toml");
    std::fs::write(&truth, AUTO_TRUTH).unwrap();
    let log = dir.join("auto.log");
    let synth = [
        "synth",
        "--profile",
        "data/sample/fig20-profile.toml",
        "--truth",
        truth.to_str().unwrap(),
        "--seed",
        "7",
        "--quiet",
        "--out",
    ];
    run(root, &synth, &log);
    let out = dir.join("auto-v");
    let args = [
        "validate",
        log.to_str().unwrap(),
        "--calibrate",
        "auto",
        "--quiet",
        "--json",
        "--out",
    ];
    // Three rounds of the validate and two simulations of the run, interleaved: on a shared
    // host the load moves from second to second, so the ratio is given of the fastest of each
    // (the least disturbed) and of the medians.
    let measured = out.join("measured");
    let (mut validate, mut simulate) = (Vec::new(), Vec::new());
    let mut stdout = Vec::new();
    for round in 0..3 {
        let (t, o) = run_with(root, &args, &out, &[0, 1]);
        validate.push(t);
        stdout = o;
        for k in 0..2 {
            let sim = dir.join(format!("auto-s{round}-{k}"));
            let a = [
                "simulate",
                "--speed-from",
                measured.to_str().unwrap(),
                "--quiet",
                "--out",
            ];
            simulate.push(run(root, &a, &sim).0);
        }
    }
    let s: serde_json::Value = serde_json::from_slice(&stdout).unwrap();
    let sel = &s["selection"];
    let fastest = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let (t, one) = (fastest(&validate), fastest(&simulate));
    println!(
        "validate --calibrate auto on a synthetic 160 s run (seed 7): fastest {t:.1} s (runs {:?}); one simulation of the run, fastest {one:.3} s (runs {:?}): **auto = {:.1} simulations' time** (medians: {:.1}; target <= 40, diagnosis included); simulations: selection {} (its diagnosis {}, each {:.0} % of the run), final calibration {}; chosen {}; verdict {}",
        validate.iter().map(|t| (t * 10.0).round() / 10.0).collect::<Vec<_>>(),
        simulate.iter().map(|t| (t * 1000.0).round() / 1000.0).collect::<Vec<_>>(),
        t / one,
        median(validate.clone()) / median(simulate.clone()),
        sel["simulations"],
        sel["diagnosis_simulations"],
        sel["diagnosis_run_share"].as_f64().unwrap_or(1.0) * 100.0,
        s["calibration"]["simulations"],
        sel["chosen"],
        s["verdict"]
    );
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    if std::env::args().any(|a| a == "auto") {
        auto(root, dir.path());
        return;
    }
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
        let (t, stdout) = run_with(root, &args, &out, &[0, 1]);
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
    auto(root, dir.path());
}
