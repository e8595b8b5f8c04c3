//! Which parameters a run identifies: `--calibrate auto` (the diagnosis ranking, one parameter
//! at a time, a likelihood-ratio test with the BIC's penalty at the effective sample size),
//! the vehicle file's priors (MAP) and a named calibration of several weak parameters that
//! converges instead of running away (#24).

use crate::{guidance, json, stderr, synth_log};
use std::path::Path;

/// A shorter run than the sample's (about 95 s, 610 m): to 30 km/h, through the transition
/// into the arc, braking to a stop.
const SHORT_PROFILE: &str = "[[phases]]\nkind = \"hold\"\nduration_s = 4.0\n\n\
    [[phases]]\nkind = \"ramp\"\nto_kmh = 30.0\naccel_mps2 = 0.5\n\n\
    [[phases]]\nkind = \"cruise\"\nduration_s = 60.0\n\n\
    [[phases]]\nkind = \"ramp\"\nto_kmh = 0.0\naccel_mps2 = 0.8\n\n\
    [[phases]]\nkind = \"hold\"\nduration_s = 4.0\n";

const NOISE: &str = "gap_noise_mm = 0.02\ncurrent_noise_a = 0.05\n\
    update_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\ndropped_fraction = 0.01\n\
    spikes = 3\nspike_mm = 2.0\n";

/// `guidance validate LOG ARGS --out DIR/NAME`: exit code and summary.
fn validate(log: &Path, dir: &Path, name: &str, args: &[&str]) -> (i32, serde_json::Value) {
    let out = dir.join(name);
    let mut a = vec![
        "validate",
        log.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(args);
    let o = guidance(&a);
    let code = o.status.code().unwrap();
    assert!(code == 0 || code == 1, "validate {args:?}: {}", stderr(&o));
    (code, json(&out.join("summary.json")))
}

fn parameter<'a>(s: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    s["calibration"]["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("{name} not calibrated: {}", s["calibration"]))
}

fn chosen(s: &serde_json::Value) -> Vec<String> {
    s["selection"]["chosen"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect()
}

/// Each kept step removed more than its threshold; each trial ended short (refused without
/// its held-out part) removed less than the threshold it reports.
fn reductions_agree_with_the_verdicts(sel: &serde_json::Value) {
    for st in sel["steps"].as_array().unwrap() {
        let Some(after) = st["cost_after"].as_f64() else {
            continue;
        };
        let gain = st["cost_before"].as_f64().unwrap() - after;
        let threshold = st["threshold"].as_f64().unwrap();
        if st["accepted"] == true {
            assert!(gain > threshold, "{st}");
        }
        if st["ended_short"] == true {
            assert!(st["accepted"] == false && gain < threshold, "{st}");
        }
    }
}

#[test]
fn auto_selects_the_wrong_spring_among_weak_errors_and_recovers_it() {
    let dir = tempfile::tempdir().unwrap();
    let profile = crate::write(dir.path(), "short.toml", SHORT_PROFILE.as_bytes());
    // The auxiliary spring 20 % above the file's 150,000 N/m; the primary damping 20 %, the
    // limit spring 30 % and the contact damping 10 % off: parameters this run barely sees.
    let truth = format!(
        "load_split = 0.02\n{NOISE}\n[parameters]\naux_spring_n_per_m = 180000\n\
         primary_damping_ns_per_m = 24000\nlimit_spring_n_per_m = 1.3e6\n\
         contact_damping_ns_per_m = 6.6e4\n\
         [sensor_offset_mm]\nt1-lf = 0.4\nt3-rb = -0.6\n"
    );
    let log = synth_log(dir.path(), "weak", &truth, profile.to_str().unwrap(), 5);
    let (code, s) = validate(&log, dir.path(), "auto", &["--calibrate", "auto"]);
    let sel = &s["selection"];
    eprintln!("selection: {sel}");
    let chosen = chosen(&s);
    assert_eq!(
        chosen.first().map(String::as_str),
        Some("aux_spring_n_per_m"),
        "{sel}"
    );
    assert!(chosen.len() <= 4, "at most four added: {chosen:?}");
    let k = parameter(&s, "aux_spring_n_per_m");
    let (v, sg) = (k["value"].as_f64().unwrap(), k["sigma"].as_f64().unwrap());
    assert!(
        (v - 180000.0).abs() <= 2.0 * sg && sg < 0.7 * k["prior_sigma"].as_f64().unwrap(),
        "aux spring {v:.0} ± {sg:.0} for 180000"
    );
    assert_eq!(k["identified"], true);
    assert_eq!(code, 0, "the gate passes once the spring is calibrated");
    // The costs fall step by step, each kept step by more than its threshold.
    reductions_agree_with_the_verdicts(sel);
    let md = std::fs::read_to_string(dir.path().join("auto/report.md")).unwrap();
    assert!(
        md.contains("Automatic selection") && md.contains("prior ±"),
        "the report shows it"
    );
}

/// The case (#24) on another profile and seed: the spring, the secondary and primary
/// damping, kv and the magnet mass all off (by 20-50 %), a bus lag. The first trial (the
/// spring) was refused once by a step of under 0.4 prior widths, which ended the search at
/// once: auto chose nothing and 18 of 24 units failed. Now the trust region tries the floor
/// first; the spring is chosen, recovered, and the gate passes.
#[test]
fn auto_recovers_the_spring_when_five_parameters_are_off() {
    let dir = tempfile::tempdir().unwrap();
    let profile = crate::write(dir.path(), "short.toml", SHORT_PROFILE.as_bytes());
    let truth = format!(
        "load_split = 0.03\nunit_delay_s = 0.2\n{NOISE}\n[parameters]\n\
         aux_spring_n_per_m = 180000\nsecondary_damping_ns_per_m = 10400\n\
         kv_v_s_per_m = 2400\nmagnet_mass_kg = 540\nprimary_damping_ns_per_m = 30000\n\
         [sensor_offset_mm]\nt1-rb = -0.8\nj1-rf = 0.5\nt3-lb = -0.4\n"
    );
    let log = synth_log(dir.path(), "five", &truth, profile.to_str().unwrap(), 11);
    let (code, s) = validate(&log, dir.path(), "auto", &["--calibrate", "auto"]);
    let sel = &s["selection"];
    eprintln!("selection: {sel}");
    assert_eq!(
        chosen(&s).first().map(String::as_str),
        Some("aux_spring_n_per_m"),
        "{sel}"
    );
    let k = parameter(&s, "aux_spring_n_per_m");
    let (v, sg) = (k["value"].as_f64().unwrap(), k["sigma"].as_f64().unwrap());
    assert!(
        (v - 180000.0).abs() <= 2.0 * sg,
        "aux spring {v:.0} ± {sg:.0} for 180000"
    );
    assert_eq!(code, 0, "the gate passes: {}", s["verdict"]);
    reductions_agree_with_the_verdicts(sel);
}

#[test]
fn auto_on_an_exact_run_adds_nothing_it_cannot_support() {
    let dir = tempfile::tempdir().unwrap();
    let profile = crate::write(dir.path(), "short.toml", SHORT_PROFILE.as_bytes());
    let truth = format!(
        "load_split = -0.03\n{NOISE}\n[sensor_offset_mm]\nt2-lf = 0.5\nj3-rb = -0.4\nt4-lb = 0.3\n"
    );
    let log = synth_log(dir.path(), "exact", &truth, profile.to_str().unwrap(), 9);
    let (code, s) = validate(&log, dir.path(), "auto", &["--calibrate", "auto"]);
    eprintln!("selection: {}", s["selection"]);
    assert_eq!(code, 0, "the exact model passes");
    reductions_agree_with_the_verdicts(&s["selection"]);
    let vehicle =
        guidance_model::Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml")
            .unwrap();
    // Anything chosen must be where the truth is: the vehicle file's value, within 2 sigma.
    for name in chosen(&s) {
        let p = parameter(&s, &name);
        let (v, sg) = (p["value"].as_f64().unwrap(), p["sigma"].as_f64().unwrap());
        let tru = vehicle.table[&name].value;
        assert!(
            (v - tru).abs() <= 2.0 * sg,
            "{name} {v} ± {sg}, truth {tru}"
        );
    }
    let ls = parameter(&s, "load_split");
    let (v, sg) = (ls["value"].as_f64().unwrap(), ls["sigma"].as_f64().unwrap());
    assert!((v + 0.03).abs() <= 3.0 * sg, "load split {v} ± {sg}");
}

/// The case: springs, dampers, a gain and a mass off by 10-50 % and a bus delay.
/// Naming the five (plus the load split) used to diverge (4.5 min, every unit failing, lags
/// at the search bound); with the priors and the trust region it converges, the weakly seen
/// parameters stay near their priors flagged as not identified, and the verdict and cost are
/// no worse than the load split's alone. Under that mismatch the lag's sigma covers the truth.
#[test]
fn five_named_weak_parameters_converge_and_do_no_worse_than_the_default() {
    five_named_weak_parameters(None);
}

/// The same run made and validated by the W-method: its log differs from BS3's in last bits,
/// and there the search stopped on its first Jacobian, the chord taken at the file's values
/// (18 units failing, the lag 0.218 ± 0.0015 s for 0.2). It now stops only on a Jacobian taken
/// within a standard error of its estimate.
#[test]
fn five_named_weak_parameters_stop_on_a_jacobian_taken_near_their_estimate() {
    five_named_weak_parameters(Some("rosw"));
}

fn five_named_weak_parameters(solver: Option<&str>) {
    let dir = tempfile::tempdir().unwrap();
    let truth = "bus_start_unix_s = 1765000000.0\ngap_noise_mm = 0.02\ncurrent_noise_a = 0.05\n\
        update_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\ndropped_fraction = 0.02\n\
        unit_delay_s = 0.2\nspikes = 8\nspike_mm = 2.0\nload_split = 0.03\n\
        [parameters]\naux_spring_n_per_m = 180000\nsecondary_damping_ns_per_m = 10400\n\
        kv_v_s_per_m = 2400\nmagnet_mass_kg = 540\nprimary_damping_ns_per_m = 30000\n\
        [sensor_offset_mm]\nt1-rb = -0.8\nj1-rf = 0.5\nt3-lb = -0.4\nt3-rb = 0.7\nt2-lf = 0.3\n";
    let solver_args: Vec<&str> = solver.map_or(Vec::new(), |s| vec!["--solver", s]);
    let log = match solver {
        None => synth_log(
            dir.path(),
            "five",
            truth,
            "data/sample/fig20-profile.toml",
            41,
        ),
        Some(_) => {
            let t = crate::write(dir.path(), "five.toml", truth.as_bytes());
            let log = dir.path().join("five.log");
            let mut a = vec![
                "synth",
                "--profile",
                "data/sample/fig20-profile.toml",
                "--truth",
                t.to_str().unwrap(),
                "--seed",
                "41",
                "--quiet",
                "--out",
                log.to_str().unwrap(),
            ];
            a.extend_from_slice(&solver_args);
            let o = guidance(&a);
            assert_eq!(o.status.code(), Some(0), "synth: {}", stderr(&o));
            log
        }
    };
    let (code_default, d) = validate(&log, dir.path(), "default", &solver_args);
    let names = [
        "aux_spring_n_per_m",
        "secondary_damping_ns_per_m",
        "kv_v_s_per_m",
        "magnet_mass_kg",
        "primary_damping_ns_per_m",
    ];
    let mut args = solver_args.clone();
    for n in names {
        args.extend(["--calibrate", n]);
    }
    let t = std::time::Instant::now();
    let (code_five, f) = validate(&log, dir.path(), "five", &args);
    let secs = t.elapsed().as_secs_f64();
    let cal = &f["calibration"];
    eprintln!("five ({solver:?}): {secs:.1} s, {cal}");
    assert_eq!(cal["converged"], true, "{cal}");
    // The file's values are far from the estimate: a search stopped on the Jacobian taken
    // there has not shown it is at a minimum.
    assert!(cal["jacobians"].as_u64().unwrap() > 1, "{cal}");
    assert!(secs < 120.0, "{secs:.0} s: not minutes");
    assert!(
        code_five <= code_default,
        "verdict {code_five} against {code_default}"
    );
    let cost = |s: &serde_json::Value| s["calibration"]["cost_final"].as_f64().unwrap();
    assert!(
        cost(&f) <= cost(&d),
        "cost {} against {}",
        cost(&f),
        cost(&d)
    );
    // Every parameter within its prior's reach: none ran away.
    for n in names {
        let p = parameter(&f, n);
        let (v, init, prior) = (
            p["value"].as_f64().unwrap(),
            p["initial"].as_f64().unwrap(),
            p["prior_sigma"].as_f64().unwrap(),
        );
        assert!(
            (v - init).abs() < 4.0 * prior,
            "{n} {v} from {init}, prior {prior}"
        );
        let identified = p["identified"].as_bool().unwrap();
        assert_eq!(
            identified,
            p["sigma"].as_f64().unwrap() <= 0.7 * prior,
            "{n}: the flag follows the posterior against the prior"
        );
    }
    // The spring is what the run sees: identified, and the truth within 3 sigma.
    let k = parameter(&f, "aux_spring_n_per_m");
    assert_eq!(k["identified"], true);
    assert!((k["value"].as_f64().unwrap() - 180000.0).abs() <= 3.0 * k["sigma"].as_f64().unwrap());
    // The lag: the truth within 3 sigma + 5 ms, in both runs, mismatch and all.
    for s in [&d, &f] {
        let (lag, sg) = (
            s["lag"]["lag_s"].as_f64().unwrap(),
            s["lag"]["sigma_s"].as_f64().unwrap(),
        );
        assert!(
            (lag - 0.2).abs() <= 3.0 * sg + 0.005,
            "lag {lag:.4} ± {sg:.4} for 0.2"
        );
    }
    let md = std::fs::read_to_string(dir.path().join("five/report.md")).unwrap();
    assert!(
        md.contains("not identified by this run"),
        "the report flags the weak ones"
    );
}
