//! Model speed: 120 s of run at 25 km/h over the default line (the paper's case).
//! Prints the in-process model time (all observations at 50 Hz) and the end-to-end
//! `guidance simulate` time (every table written), median of repeated runs.
//!
//! `cargo bench --bench simulate`

use guidance_model::solver::Method;
use guidance_model::{simulate, Line, SimConfig, SpeedProfile, Vehicle};
use std::path::Path;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
    let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
    let speed = SpeedProfile::constant(25.0 / 3.6, 120.0).unwrap();
    // Both solvers side by side, interleaved, so machine noise hits them alike.
    let methods = [Method::Bs3, Method::Dopri5];
    let mut times = vec![Vec::new(); methods.len()];
    let mut stats = vec![Default::default(); methods.len()];
    for _ in 0..5 {
        for (m, method) in methods.iter().enumerate() {
            let cfg = SimConfig {
                method: *method,
                ..SimConfig::default()
            };
            let t = Instant::now();
            let r = simulate(&vehicle, &line, &speed, &cfg, |_| {}).unwrap();
            times[m].push(t.elapsed().as_secs_f64());
            stats[m] = r.stats;
        }
    }
    for (m, method) in methods.iter().enumerate() {
        let st: &guidance_model::solver::SolverStats = &stats[m];
        println!(
            "model, {}: {:.3} s ({} steps, {} rejected, {} evaluations, settle included)",
            method.name(),
            median(times[m].clone()),
            st.accepted,
            st.rejected,
            st.evaluations
        );
    }
    let model = median(times[0].clone());
    let steps = stats[0].accepted;
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let mut times = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_guidance"))
            .current_dir(root)
            .args([
                "simulate",
                "--speed-kmh",
                "25",
                "--duration-s",
                "120",
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        times.push(t.elapsed().as_secs_f64());
    }
    let cli = median(times);
    println!("simulate 120 s at 25 km/h: model ({}) {model:.3} s ({:.0}x real time, {steps} steps, settle included), `guidance simulate` with all tables written {cli:.3} s ({:.0}x real time)", methods[0].name(), 120.0 / model, 120.0 / cli);
}
