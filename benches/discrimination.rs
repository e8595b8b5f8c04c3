//! Discrimination of `validate`'s gates: synthetic runs with known truth, exact and wrong in
//! known ways, each validated; prints the confusion table (case, verdict, units failed, the
//! median and largest misfit over noise of gaps and currents) and the coverage of the
//! separated sensor offsets by their 2-sigma intervals.
//!
//! `cargo bench --bench discrimination` (about 15 validate runs: a few minutes on 2 cores)

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_guidance");

fn guidance(root: &Path, args: &[&str]) -> i32 {
    let o = Command::new(BIN)
        .current_dir(root)
        .args(args)
        .output()
        .expect("guidance runs");
    let code = o.status.code().unwrap_or(-1);
    if code > 1 {
        eprintln!("{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    code
}

const NOISE: &str =
    "bus_start_unix_s = 1765000000.0\ngap_noise_mm = 0.02\ncurrent_noise_a = 0.05\n\
update_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\ndropped_fraction = 0.01\n\
unit_delay_s = 0.3\nspikes = 6\nspike_mm = 2.0\nload_split = 0.03\n";
const OFFSETS: &str =
    "[sensor_offset_mm]\nt1-rb = -0.8\nj1-rf = 0.5\nt3-lb = -0.4\nt3-rb = 0.7\nt2-lf = 0.3\n";
const PROFILE_2: &str = "[[phases]]\nkind = \"hold\"\nduration_s = 8.0\n[[phases]]\nkind = \"ramp\"\nto_kmh = 40.0\naccel_mps2 = 0.4\n\
[[phases]]\nkind = \"cruise\"\nduration_s = 30.0\n[[phases]]\nkind = \"ramp\"\nto_kmh = 15.0\naccel_mps2 = 0.3\n\
[[phases]]\nkind = \"cruise\"\nduration_s = 20.0\n[[phases]]\nkind = \"ramp\"\nto_kmh = 0.0\naccel_mps2 = 0.5\n";

/// Uncalibrated parameters off by `f` (springs, dampers, a gain, a mass).
fn mismatch(f: f64) -> String {
    format!(
        "[parameters]\nsecondary_damping_ns_per_m = {}\nkv_v_s_per_m = {}\nmagnet_mass_kg = {}\naux_spring_n_per_m = {}\nprimary_damping_ns_per_m = {}\n",
        8000.0 * f, 2000.0 * f, 450.0 * f, 1.5e5 * f, 2e4 * f
    )
}

struct Case {
    name: String,
    truth: String,
    profile: PathBuf,
    seed: u64,
    line: Option<PathBuf>,
    /// A gross error: must fail.
    gross: bool,
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let p1 = root.join("data/sample/fig20-profile.toml");
    let p2 = dir.path().join("p2.toml");
    std::fs::write(&p2, PROFILE_2).unwrap();
    let line = std::fs::read_to_string(root.join("data/line/jiading-curve.toml")).unwrap();
    let r500 = dir.path().join("r500.toml");
    std::fs::write(&r500, line.replace("radius_m = 400.0", "radius_m = 500.0")).unwrap();
    let cant = dir.path().join("cant2.toml");
    std::fs::write(
        &cant,
        line.replace("cant_end_deg = 0.25", "cant_end_deg = 2.0"),
    )
    .unwrap();
    let mut cases = Vec::new();
    for (k, (profile, seed)) in [(&p1, 11), (&p1, 12), (&p2, 21), (&p2, 22), (&p1, 31)]
        .into_iter()
        .enumerate()
    {
        cases.push(Case {
            name: format!("exact {}", k + 1),
            truth: format!("{NOISE}{OFFSETS}"),
            profile: profile.clone(),
            seed,
            line: None,
            gross: false,
        });
    }
    for f in [1.1, 1.3, 2.0] {
        cases.push(Case {
            name: format!("parameters x{f}"),
            truth: format!("{NOISE}{}{OFFSETS}", mismatch(f)),
            profile: p1.clone(),
            seed: 41,
            line: None,
            gross: f >= 2.0,
        });
    }
    cases.push(Case {
        name: "t3-rb reading drifts 0.5 mm".into(),
        truth: format!("{NOISE}{OFFSETS}[reported_gap_drift_mm]\nt3-rb = 0.5\n"),
        profile: p1.clone(),
        seed: 53,
        line: None,
        gross: true,
    });
    cases.push(Case {
        name: "radius 500 for 400 m".into(),
        truth: format!("{NOISE}{OFFSETS}"),
        profile: p1.clone(),
        seed: 51,
        line: Some(r500),
        gross: true,
    });
    cases.push(Case {
        name: "cant 2.0 for 0.25 deg".into(),
        truth: format!("{NOISE}{OFFSETS}"),
        profile: p1.clone(),
        seed: 52,
        line: Some(cant),
        gross: true,
    });
    let truth_offsets: [(&str, f64); 5] = [
        ("t1-rb", -0.8),
        ("j1-rf", 0.5),
        ("t3-lb", -0.4),
        ("t3-rb", 0.7),
        ("t2-lf", 0.3),
    ];
    println!("| case | expected | verdict | units failed | gap misfit/noise median, max | current misfit/noise median, max | separated offsets within 2 sigma |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    let (mut false_alarms, mut exact_runs, mut missed) = (0, 0, 0);
    for (k, c) in cases.iter().enumerate() {
        let t = dir.path().join(format!("t{k}.toml"));
        std::fs::write(&t, &c.truth).unwrap();
        let log = dir.path().join(format!("r{k}.log"));
        assert_eq!(
            guidance(
                &root,
                &[
                    "synth",
                    "--profile",
                    c.profile.to_str().unwrap(),
                    "--truth",
                    t.to_str().unwrap(),
                    "--seed",
                    &c.seed.to_string(),
                    "--quiet",
                    "--out",
                    log.to_str().unwrap()
                ]
            ),
            0
        );
        let out = dir.path().join(format!("v{k}"));
        let mut args = vec![
            "validate",
            log.to_str().unwrap(),
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(l) = &c.line {
            args.extend(["--line", l.to_str().unwrap()]);
        }
        let code = guidance(&root, &args);
        let s: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        let units = s["units"].as_array().unwrap();
        let failed = units
            .iter()
            .filter(|u| !u["pass"].as_bool().unwrap())
            .count();
        let stat = |k: &str| {
            let mut v: Vec<f64> = units
                .iter()
                .filter_map(|u| u["signals"][k]["misfit_over_noise"].as_f64())
                .collect();
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[v.len() - 1])
        };
        let (gm, gx) = stat("gap_mm");
        let (cm, cx) = stat("current_a");
        let (mut sep, mut inside) = (0, 0);
        for o in s["offsets"].as_array().unwrap() {
            if !o["separated"].as_bool().unwrap() {
                continue;
            }
            let unit = o["unit"].as_str().unwrap();
            let truth = truth_offsets
                .iter()
                .find(|t| t.0 == unit)
                .map_or(0.0, |t| t.1);
            sep += 1;
            if (o["offset_mm"].as_f64().unwrap() - truth).abs()
                <= 2.0 * o["sigma_mm"].as_f64().unwrap()
            {
                inside += 1;
            }
        }
        let expected = if c.name.starts_with("exact") {
            "pass"
        } else if c.gross {
            "fail"
        } else {
            "–"
        };
        if c.name.starts_with("exact") {
            exact_runs += 1;
            false_alarms += usize::from(code != 0);
        }
        if c.gross && code == 0 {
            missed += 1;
        }
        println!(
            "| {} | {expected} | {} | {failed} | {gm:.2}, {gx:.2} | {cm:.2}, {cx:.2} | {inside} of {sep} |",
            c.name,
            if code == 0 { "pass" } else { "FAIL" }
        );
    }
    println!("\nexact runs failed: {false_alarms} of {exact_runs}; gross errors passed: {missed}");
}
