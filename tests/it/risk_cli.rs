//! `guidance risk` against known truth: the sample's risk table, the model's own edge gaps,
//! offsets that bring an end within the clearance, a worse controller against a baseline.

use crate::{guidance, json, stderr, synth_log, write};
use std::path::Path;

fn validate(log: &Path, out: &Path) {
    let o = guidance(&[
        "validate",
        log.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "validate: {}",
        stderr(&o)
    );
}

fn risk(run: &Path, out: &Path, extra: &[&str]) -> (i32, serde_json::Value) {
    let mut args = vec![
        "risk",
        run.to_str().unwrap(),
        "--quiet",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = guidance(&args);
    let code = o.status.code().unwrap();
    assert!(matches!(code, 0..=2), "risk: {}", stderr(&o));
    (code, serde_json::from_slice(&o.stdout).unwrap())
}

fn end<'a>(s: &'a serde_json::Value, magnet: &str, which: &str) -> &'a serde_json::Value {
    s["risk"]["ends"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["magnet"] == magnet && e["end"] == which)
        .unwrap()
}

#[test]
fn the_sample_at_25_to_100_kmh() {
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("v");
    validate(Path::new("data/sample/fig20.log"), &v);
    let (code, s) = risk(&v.join("measured"), &dir.path().join("r"), &[]);
    // The inner (left) ends at the vehicle's front and back come within 3 mm by 75 km/h
    // (paper V-B: t1-lf and t4-lb) and rub the rail at 100 km/h.
    assert_eq!(code, 2, "risk");
    assert_eq!(s["risk"]["status"], "risk");
    assert!(
        s["risk"]["calibrated"].as_bool().unwrap(),
        "calibration.json beside the run is used"
    );
    let risky: Vec<String> = s["risk"]["ends"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["status"] == "risk")
        .map(|e| {
            format!(
                "{} {}",
                e["magnet"].as_str().unwrap(),
                e["end"].as_str().unwrap()
            )
        })
        .collect();
    assert_eq!(risky, ["t1-l front", "t4-l back"]);
    // Contact is predicted where the gap closes, and nowhere else.
    for e in s["risk"]["ends"].as_array().unwrap() {
        let name = format!(
            "{} {}",
            e["magnet"].as_str().unwrap(),
            e["end"].as_str().unwrap()
        );
        let at_100 = &e["predicted"][3][1];
        let touches = at_100["contact_events"].as_u64().unwrap() > 0;
        assert_eq!(
            touches,
            risky.contains(&name),
            "{name} at 100 km/h: {at_100}"
        );
        if touches {
            assert!(
                at_100["peak_contact_n"].as_f64().unwrap() > 1000.0,
                "{name}: {at_100}"
            );
            assert!(
                at_100["contact_s"].as_f64().unwrap() > 1.0,
                "{name}: {at_100}"
            );
        }
    }
    // Margins shrink with speed at the ends the curve loads.
    for (m, e) in [
        ("t1-r", "front"),
        ("t4-r", "back"),
        ("t1-l", "front"),
        ("t4-l", "back"),
    ] {
        let p: Vec<f64> = end(&s, m, e)["predicted"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p[1]["gap_mm"].as_f64().unwrap())
            .collect();
        assert!(
            p.windows(2).all(|w| w[1] < w[0]),
            "{m} {e}: {p:?} must fall with speed"
        );
    }
    // The measured sensors agree with the calibrated model to the noise.
    for u in s["risk"]["units"].as_array().unwrap() {
        assert!(
            u["rmse_mm"].as_f64().unwrap() < 0.05,
            "{}: {}",
            u["unit"],
            u["rmse_mm"]
        );
    }

    // The predicted closest points are the edge gaps the model itself writes at that speed.
    let cal = json(&v.join("calibration.json"));
    let mut args: Vec<String> = ["sweep", "--speeds", "50", "--quiet", "--out"]
        .map(String::from)
        .to_vec();
    args.push(dir.path().join("sw").to_str().unwrap().into());
    for (k, x) in cal["parameters"].as_object().unwrap() {
        args.push("--set".into());
        args.push(format!("{k}={}", x.as_f64().unwrap()));
    }
    let o = guidance(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let edges =
        guidance_run::read_table(&dir.path().join("sw/speed_kmh=50/edges.parquet")).unwrap();
    let magnet = guidance_run::str_values(&edges, "magnet").unwrap();
    let which = guidance_run::str_values(&edges, "end").unwrap();
    let gap = guidance_run::f64_col(&edges, "gap_mm").unwrap();
    let contact = guidance_run::f64_col(&edges, "contact_n").unwrap();
    for e in s["risk"]["ends"].as_array().unwrap() {
        let peak = (0..gap.len())
            .filter(|&k| {
                magnet[k].as_deref() == e["magnet"].as_str()
                    && which[k].as_deref() == e["end"].as_str()
            })
            .map(|k| contact[k].unwrap())
            .fold(0.0, f64::max);
        assert_eq!(
            peak,
            e["predicted"][1][1]["peak_contact_n"].as_f64().unwrap()
        );
        let min = (0..gap.len())
            .filter(|&k| {
                magnet[k].as_deref() == e["magnet"].as_str()
                    && which[k].as_deref() == e["end"].as_str()
            })
            .map(|k| gap[k].unwrap())
            .fold(f64::INFINITY, f64::min);
        let predicted = e["predicted"][1][1]["gap_mm"].as_f64().unwrap();
        assert!(
            (predicted - min).abs() < 1e-6,
            "{} {}: risk {predicted}, edges.parquet {min}",
            e["magnet"],
            e["end"]
        );
    }
}

const TRUTH: &str = "gap_noise_mm = 0.02\ncurrent_noise_a = 0.05\nupdate_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\n";

#[test]
fn an_offset_that_brings_an_end_within_the_clearance_is_flagged() {
    let dir = tempfile::tempdir().unwrap();
    let profile = "data/sample/fig20-profile.toml";
    let clean = synth_log(dir.path(), "clean", TRUTH, profile, 3);
    let off = synth_log(
        dir.path(),
        "off",
        // The left sensor reads 1 mm wide and the right 1 mm narrow: the pair balances the
        // readings, so the true left gap, already the closest at t1's front end, closes 1 mm.
        &format!("{TRUTH}[sensor_offset_mm]\nt1-lf = 1.0\nt1-rf = -1.0\n"),
        profile,
        3,
    );
    let flags = [
        "--speeds",
        "25",
        "--clearance-mm",
        "6.0",
        "--watch-mm",
        "0.2",
    ];
    let mut statuses = Vec::new();
    for (name, log) in [("clean", &clean), ("off", &off)] {
        let v = dir.path().join(format!("v-{name}"));
        validate(log, &v);
        let (code, s) = risk(
            &v.join("measured"),
            &dir.path().join(format!("r-{name}")),
            &flags,
        );
        let e = end(&s, "t1-l", "front");
        statuses.push((
            name,
            code,
            e["status"].as_str().unwrap().to_string(),
            e["margin_mm"].as_f64().unwrap(),
        ));
    }
    assert_eq!(
        (statuses[0].1, statuses[0].2.as_str()),
        (0, "ok"),
        "{statuses:?}"
    );
    assert_eq!(
        (statuses[1].1, statuses[1].2.as_str()),
        (2, "risk"),
        "{statuses:?}"
    );
}

#[test]
fn a_worse_controller_is_flagged_against_its_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let profile = "data/sample/fig20-profile.toml";
    let good = synth_log(dir.path(), "good", TRUTH, profile, 5);
    let soft = synth_log(
        dir.path(),
        "soft",
        &format!("{TRUTH}[parameters]\nkp_v_per_m = 1.0e5\n"),
        profile,
        6,
    );
    let mut runs = Vec::new();
    for (name, log) in [("good", &good), ("soft", &soft)] {
        let out = dir.path().join(name);
        let o = guidance(&[
            "ingest",
            log.to_str().unwrap(),
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        runs.push(out);
    }
    let flags = ["--speeds", "25", "--clearance-mm", "3"];
    let base = ["--baseline", runs[0].to_str().unwrap()];
    let (code, s) = risk(
        &runs[1],
        &dir.path().join("r1"),
        &[&flags[..], &base[..]].concat(),
    );
    let worse: Vec<&str> = s["risk"]["baseline"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|u| u["worse"].as_bool().unwrap())
        .map(|u| u["unit"].as_str().unwrap())
        .collect();
    assert!(
        worse.contains(&"t1-lf") && worse.contains(&"t4-lb"),
        "worse: {worse:?}"
    );
    assert_eq!(code, 1, "a worse run is `watch`");
    // The verdict says which units made it `watch`.
    let notes = s["risk"]["notes"].to_string();
    for u in &worse {
        assert!(notes.contains(&format!("{u} (")), "{u} named in {notes}");
    }
    let back = ["--baseline", runs[1].to_str().unwrap()];
    let (code, s) = risk(
        &runs[0],
        &dir.path().join("r2"),
        &[&flags[..], &back[..]].concat(),
    );
    assert!(
        s["risk"]["baseline"]
            .as_array()
            .unwrap()
            .iter()
            .all(|u| !u["worse"].as_bool().unwrap()),
        "the stiffer controller is worse nowhere"
    );
    assert_eq!(code, 0);
}

#[test]
fn risk_bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    // A run that never reaches the curve.
    let p = write(
        dir.path(),
        "short-profile.toml",
        b"[[phases]]\nkind = \"hold\"\nduration_s = 5.0\n[[phases]]\nkind = \"ramp\"\nto_kmh = 10.0\naccel_mps2 = 0.5\n[[phases]]\nkind = \"cruise\"\nduration_s = 10.0\n",
    );
    let log = synth_log(dir.path(), "short", TRUTH, p.to_str().unwrap(), 1);
    let run = dir.path().join("short-run");
    let o = guidance(&[
        "ingest",
        log.to_str().unwrap(),
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = run.to_str().unwrap();
    let out = dir.path().join("r");
    let o = guidance(&["risk", r, "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("no curve"), "{}", stderr(&o));
    // A calibration that is not one, defaults that do not parse, a bad planned speed.
    let junk = write(dir.path(), "junk.json", b"{\"vehicle\": 3");
    let bad_defaults = write(dir.path(), "risk.toml", b"clearance_mm = \"close\"\n");
    let (j, d) = (junk.to_str().unwrap(), bad_defaults.to_str().unwrap());
    let o_s = out.to_str().unwrap();
    crate::expect_failure(
        &["risk", r, "--calibration", j, "--out", o_s],
        65,
        &["junk.json", "calibration"],
    );
    crate::expect_failure(
        &["risk", r, "--defaults", d, "--out", o_s],
        65,
        &["risk.toml"],
    );
    crate::expect_failure(&["risk", r, "--speeds", "0", "--out", o_s], 64, &["speeds"]);
    // A calibration from another vehicle.
    let cal = write(
        dir.path(),
        "cal.json",
        br#"{"vehicle": "tr09", "parameters": {"load_split": 0.01}}"#,
    );
    let o = guidance(&[
        "risk",
        r,
        "--calibration",
        cal.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("tr09"), "{}", stderr(&o));
    // A run without speed.
    std::fs::remove_file(run.join("speed.parquet")).unwrap();
    let o = guidance(&["risk", r, "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(66), "{}", stderr(&o));
    assert!(stderr(&o).contains("speed.parquet"), "{}", stderr(&o));
}
