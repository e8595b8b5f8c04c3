//! Model speed: 120 s of run at 25 km/h over the default line (the paper's case).
//! Prints the in-process model time (all observations at 50 Hz), the end-to-end
//! `guidance simulate` time (every table written), median of repeated runs, and the model
//! against scipy's RK45 on a system of its size and stiffness (its own linearisation on the
//! arc, `scripts/bench_model_vs_scipy.py`), the two interleaved in this one run.
//!
//! `cargo bench --bench simulate` (the scipy ratio needs `pip install scipy numpy`)

use guidance_model::solver::Method;
use guidance_model::{simulate, GuidanceSystem, Line, Motion, SimConfig, SpeedProfile, Vehicle};
use std::path::Path;
use std::time::Instant;

/// The model's linearisation at its state `t_s` into the bench's run, for scipy: A by
/// central differences of the right-hand side, b = f(x0), the tolerances and the span.
fn linear_system(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    r: &guidance_model::SimResult,
    t_s: f64,
) -> serde_json::Value {
    let s = r
        .samples
        .iter()
        .find(|s| s.t_s >= t_s)
        .expect("the run reaches t_s");
    let sys = GuidanceSystem::new(
        vehicle,
        line,
        speed,
        Motion::Profile {
            s_front0_m: r.start_s_m - speed.at(speed.t_start()).0,
        },
    );
    let x0 = sys.state_at(s);
    let n = x0.len();
    let mut b = vec![0.0; n];
    sys.eval(s.t_s, &x0, &mut b, None);
    let mut a = vec![vec![0.0; n]; n];
    for j in 0..n {
        let h = 1e-7 * x0[j].abs().max(1e-4);
        let (mut xp, mut xm) = (x0.clone(), x0.clone());
        xp[j] += h;
        xm[j] -= h;
        let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
        sys.eval(s.t_s, &xp, &mut fp, None);
        sys.eval(s.t_s, &xm, &mut fm, None);
        for i in 0..n {
            a[i][j] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    let cfg = SimConfig::default();
    let tol = guidance_model::simulate::tolerances(&sys, cfg.method, cfg.rtol);
    serde_json::json!({
        "a": a, "b": b, "x0": x0, "atol": tol.atol, "rtol": cfg.rtol,
        "t_end_s": speed.t_end() - speed.t_start(), "rate_hz": cfg.rate_hz,
    })
}

/// One scipy run of the linear system (its integration time and evaluations, the matrix's
/// non-zeros), its right-hand side written as `mode` (numpy or loops), or why there is none.
fn scipy_once(root: &Path, system: &Path, mode: &str) -> Result<(f64, u64, u64), String> {
    let o = std::process::Command::new("python3")
        .arg(root.join("scripts/bench_model_vs_scipy.py"))
        .arg(system)
        .arg("1")
        .arg(mode)
        .output()
        .map_err(|e| format!("python3: {e}"))?;
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr).trim().to_string());
    }
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).map_err(|e| format!("scipy output: {e}"))?;
    Ok((
        v["seconds"].as_f64().unwrap(),
        v["nfev"].as_u64().unwrap(),
        v["nonzeros"].as_u64().unwrap(),
    ))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
    let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
    let speed = SpeedProfile::constant(25.0 / 3.6, 120.0).unwrap();
    // The solvers side by side, interleaved, so machine noise hits them alike: the default
    // (the linearly implicit W-method) first, then the explicit pairs BS3 and DP5.
    let methods = [Method::Rosw, Method::Bs3, Method::Dopri5];
    let mut times = vec![Vec::new(); methods.len()];
    let mut stats = vec![Default::default(); methods.len()];
    let tmp = tempfile::tempdir().unwrap();
    let system = tmp.path().join("linear-system.json");
    {
        let r = simulate(&vehicle, &line, &speed, &SimConfig::default(), |_| {}).unwrap();
        // 80 s in: on the arc (the run covers straight, transition and arc).
        let spec = linear_system(&vehicle, &line, &speed, &r, 80.0);
        std::fs::write(&system, serde_json::to_vec(&spec).unwrap()).unwrap();
    }
    let modes = ["numpy", "loops"];
    let mut scipy: Vec<Vec<f64>> = vec![Vec::new(); modes.len()];
    let mut scipy_note = None;
    let (mut scipy_nfev, mut nonzeros) = (0, 0);
    for round in 0..5 {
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
        // scipy between the model's runs (three of the five rounds: it takes seconds).
        for (k, mode) in modes.iter().enumerate() {
            if round % 2 == 0 && scipy_note.is_none() {
                match scipy_once(root, &system, mode) {
                    Ok((t, nfev, nz)) => {
                        scipy[k].push(t);
                        (scipy_nfev, nonzeros) = (nfev, nz);
                    }
                    Err(e) => scipy_note = Some(e),
                }
            }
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
    let explicit = median(times[1].clone());
    println!(
        "the default ({}) against {}: {:.2}x",
        methods[0].name(),
        methods[1].name(),
        explicit / model
    );
    match scipy_note {
        None => {
            for (k, mode) in modes.iter().enumerate() {
                let sp = median(scipy[k].clone());
                println!(
                    "scipy RK45 on the model's 116-state linearisation on the arc (its stiffness, tolerances and 50 Hz outputs, 120 s), right-hand side as {mode} ({nonzeros} non-zeros): {sp:.2} s ({scipy_nfev} evaluations; runs {:?}); the model ({}, the default, nonlinear, settle included) {model:.3} s: **{:.1}x scipy**; with {} {explicit:.3} s: **{:.1}x scipy**",
                    scipy[k].iter().map(|t| (t * 100.0).round() / 100.0).collect::<Vec<_>>(),
                    methods[0].name(),
                    sp / model,
                    methods[1].name(),
                    sp / explicit
                );
            }
        }
        Some(e) => println!("scipy ratio not measured: {e}"),
    }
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
