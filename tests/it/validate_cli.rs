//! `guidance validate`, `compare` and `score` against known truth: synthetic runs with hidden
//! sensor offsets, load splits and bus delays, and the shipped sample.

use crate::{expect_failure, guidance, json, repo, stderr, synth_log, write};
use guidance_run::{read_units, units_frame, write_table, UnitSample};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// `guidance synth` with the sample's profile and `truth`, then `guidance validate`.
fn synth_and_validate(dir: &Path, truth: &str, seed: u64) -> (i32, PathBuf, serde_json::Value) {
    let log = synth_log(dir, "run", truth, "data/sample/fig20-profile.toml", seed);
    let out = dir.join("v");
    let o = guidance(&[
        "validate",
        log.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let code = o.status.code().unwrap();
    assert!(code == 0 || code == 1, "validate: {}", stderr(&o));
    let truth_json = json(&dir.join("run.log.truth.json"));
    (code, out, truth_json)
}

/// Recovered against true, each within three of its reported sigmas: every sensor offset (and
/// within 0.1 mm), the load split (three sigmas less than the truth, so the band tells the
/// split from none), the
/// lag (plus the 5 ms of its 1 ms reporting and 20 ms search grid, and within one model
/// sample, 20 ms).
fn assert_recovered(out: &Path, truth: &serde_json::Value, delay_s: f64) {
    let s = json(&out.join("summary.json"));
    let offsets = s["offsets"].as_array().unwrap();
    assert_eq!(offsets.len(), 24);
    let mut worst_z = 0.0f64;
    for o in offsets {
        let unit = o["unit"].as_str().unwrap();
        let est = o["offset_mm"].as_f64().unwrap();
        let sigma = o["sigma_mm"].as_f64().unwrap();
        let tru = truth["sensor_offset_mm"][unit].as_f64().unwrap();
        worst_z = worst_z.max((est - tru).abs() / sigma);
        assert!(
            (est - tru).abs() <= (3.0 * sigma).min(0.1),
            "{unit}: offset {est:.4} ± {sigma:.4} mm, truth {tru}"
        );
        assert!(o["separated"].as_bool().unwrap(), "{unit}: not separated");
    }
    let p = &s["calibration"]["parameters"][0];
    assert_eq!(p["name"], "load_split");
    let (est, sigma, tru) = (
        p["value"].as_f64().unwrap(),
        p["sigma"].as_f64().unwrap(),
        truth["parameters"]["load_split"]["value"].as_f64().unwrap(),
    );
    assert!(
        3.0 * sigma < tru.abs(),
        "load_split {est:.4} ± {sigma:.4}: not told from 0"
    );
    assert!(
        (est - tru).abs() <= 3.0 * sigma,
        "load_split {est:.4} ± {sigma:.4}, truth {tru}"
    );
    let lag = s["lag"]["lag_s"].as_f64().unwrap();
    let lag_sigma = s["lag"]["sigma_s"].as_f64().unwrap();
    assert!(
        (lag - delay_s).abs() <= (3.0 * lag_sigma + 0.005).min(0.02),
        "lag {lag:.4} ± {lag_sigma:.4} s, truth {delay_s}"
    );
    eprintln!(
        "recovered: worst offset z {worst_z:.2}, load split z {:.2}, lag z {:.2}",
        (est - tru).abs() / sigma,
        (lag - delay_s).abs() / lag_sigma
    );
    for f in [
        "report.html",
        "report.md",
        "calibration.json",
        "plots/t1.png",
        "plots/speed.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

struct Base {
    _dir: tempfile::TempDir,
    out: PathBuf,
    truth: serde_json::Value,
    code: i32,
}

/// One synthetic run shared by the tests that perturb it.
fn base() -> &'static Base {
    static BASE: OnceLock<Base> = OnceLock::new();
    BASE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (code, out, truth) = synth_and_validate(
            dir.path(),
            "bus_start_unix_s = 1766000000.0\nload_split = 0.03\ngap_noise_mm = 0.02\ncurrent_noise_a = 0.05\n\
             update_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\ndropped_fraction = 0.01\nspikes = 4\nspike_mm = 2.0\n\
             [sensor_offset_mm]\nt1-lf = 0.6\nt2-rf = -0.9\nj3-lb = 0.3\nt4-rb = 1.1\nt4-lb = -0.45\n",
            7,
        );
        Base {
            _dir: dir,
            out,
            truth,
            code,
        }
    })
}

#[test]
fn validate_recovers_offsets_and_load_split() {
    let b = base();
    assert_eq!(b.code, 0, "a run made by the model itself passes");
    assert_recovered(&b.out, &b.truth, 0.0);
}

#[test]
fn validate_recovers_a_bus_delay_and_another_truth() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out, truth) = synth_and_validate(
        dir.path(),
        "load_split = -0.06\ngap_noise_mm = 0.03\ncurrent_noise_a = 0.08\nupdate_interval_ms = [80.0, 160.0]\n\
         speed_interval_ms = 100.0\nunit_delay_s = 0.5\nspikes = 3\n\
         [sensor_offset_mm]\nt1-rb = -0.8\nj1-rf = 0.5\nt3-lb = -0.4\nt3-rb = 0.7\n",
        11,
    );
    assert_recovered(&out, &truth, 0.5);
}

#[test]
fn validate_calibrates_the_eddy_brake_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let log = synth_log(
        dir.path(),
        "eddy",
        "load_split = 0.02\neddy_brake_yaw_nm_m = 5.0e5\ngap_noise_mm = 0.02\ncurrent_noise_a = 0.05\n\
         update_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\nspikes = 2\n\
         [sensor_offset_mm]\nt2-lf = 0.5\nt3-rb = -0.7\n",
        "data/sample/fig20-profile.toml",
        21,
    );
    let out = dir.path().join("v");
    let o = guidance(&[
        "validate",
        log.to_str().unwrap(),
        "--calibrate",
        "load_split",
        "--calibrate",
        "eddy_brake_yaw_nm_m",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let truth = json(&dir.path().join("eddy.log.truth.json"));
    // The load split and offsets as always; the eddy-brake torque within 5 %.
    let s = json(&out.join("summary.json"));
    let p = &s["calibration"]["parameters"];
    assert_eq!(p[1]["name"], "eddy_brake_yaw_nm_m");
    let eddy = p[1]["value"].as_f64().unwrap();
    assert!(
        (eddy / 5.0e5 - 1.0).abs() < 0.05,
        "eddy brake {eddy:.0} for 5e5"
    );
    let (split, sigma) = (
        p[0]["value"].as_f64().unwrap(),
        p[0]["sigma"].as_f64().unwrap(),
    );
    assert!(
        3.0 * sigma < 0.02 && (split - 0.02).abs() <= 3.0 * sigma,
        "load split {split:.4} ± {sigma:.4} for 0.02"
    );
    for o in s["offsets"].as_array().unwrap() {
        let u = o["unit"].as_str().unwrap();
        let (est, tru) = (
            o["offset_mm"].as_f64().unwrap(),
            truth["sensor_offset_mm"][u].as_f64().unwrap(),
        );
        assert!((est - tru).abs() <= 0.1, "{u}: {est} for {tru}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("Eddy-current brake yaw torque:"),
        "the report names what was found"
    );
}

#[test]
fn the_shipped_sample_recovers_its_hidden_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("v");
    let o = guidance(&[
        "validate",
        "data/sample/fig20.log",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_recovered(
        &out,
        &json(&repo().join("data/sample/fig20.log.truth.json")),
        0.0,
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    // The same numbers in both: the t3-lf offset row.
    let s = json(&out.join("summary.json"));
    let o = s["offsets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["unit"] == "t3-lf")
        .unwrap();
    let cell = format!("{:+.3}", o["offset_mm"].as_f64().unwrap());
    assert!(
        md.contains(&cell) && html.contains(&cell),
        "offset {cell} in both reports"
    );
    assert!(html.contains("data:image/png;base64,"), "plots embedded");
    // Every figure of the sample's verdict, offsets and scores, reviewed once by eye: a change
    // to any of them shows as a snapshot diff (`cargo insta review`). The output folder is the
    // only thing that differs between runs.
    let at = out.to_str().unwrap();
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    insta::assert_snapshot!("sample_summary_json", summary.replace(at, "<out>"));
    insta::assert_snapshot!("sample_report_md", md.replace(at, "<out>"));
}

/// Rewrites a run's units table through `f`.
fn edit_units(src: &Path, dst: &Path, f: impl Fn(Vec<UnitSample>) -> Vec<UnitSample>) {
    crate::copy_run(src, dst);
    let rows = f(read_units(&src.join("units.parquet")).unwrap());
    write_table(&dst.join("units.parquet"), &mut units_frame(&rows).unwrap()).unwrap();
}

fn compare(measured: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let sim = base().out.join("simulated");
    let mut args = vec![
        "compare",
        measured.to_str().unwrap(),
        sim.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    guidance(&args)
}

#[test]
fn a_whole_run_shifted_in_time_is_realigned() {
    let dir = tempfile::tempdir().unwrap();
    let shifted = dir.path().join("shifted");
    let src = base().out.join("measured");
    edit_units(&src, &shifted, |rows| {
        rows.into_iter()
            .map(|mut r| {
                r.t_s += 0.5;
                r
            })
            .collect()
    });
    let speed = guidance_run::read_speed(&src.join("speed.parquet")).unwrap();
    let moved: Vec<_> = speed
        .into_iter()
        .map(|mut s| {
            s.t_s += 0.5;
            s
        })
        .collect();
    write_table(
        &shifted.join("speed.parquet"),
        &mut guidance_run::speed_frame(&moved).unwrap(),
    )
    .unwrap();
    let out = dir.path().join("r");
    let o = compare(&shifted, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_recovered(&out, &base().truth, 0.0);
}

#[test]
fn one_lag_per_run_and_a_unit_whose_timing_differs_is_flagged() {
    // The exact model: no unit's own lag differs from the run's beyond its uncertainty.
    let s = crate::json(&base().out.join("summary.json"));
    let units = s["units"].as_array().unwrap();
    let flagged: Vec<&str> = units
        .iter()
        .filter(|u| u["lag_differs"] == true)
        .map(|u| u["unit"].as_str().unwrap())
        .collect();
    assert!(flagged.is_empty(), "exact model: {flagged:?}");
    // The sigmas are honest for it: the units' lags scatter about as their sigmas say.
    let z: Vec<f64> = units
        .iter()
        .map(|u| {
            (u["lag_s"].as_f64().unwrap() - s["lag"]["lag_s"].as_f64().unwrap())
                / u["lag_sigma_s"].as_f64().unwrap()
        })
        .collect();
    // For 24 honest z-scores the RMS is sqrt(chi2(24) / 24): 0.58-1.46 holds 99.8 % of it
    // (chi2(24) from 8.0 to 51.3, Wilson-Hilferty), and sigmas off by 2x either way give 0.5
    // or 2.
    let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
    eprintln!("lag z-scores RMS {rms:.3} over {} units", z.len());
    assert_eq!(z.len(), 24);
    assert!(
        (0.58..1.46).contains(&rms),
        "lag z-scores RMS {rms} ({z:?})"
    );
    // One unit's readings 0.3 s late (its own timing, not the bus's): the run's lag stays,
    // that unit is flagged, and no other.
    let dir = tempfile::tempdir().unwrap();
    let late = dir.path().join("late");
    edit_units(&base().out.join("measured"), &late, |rows| {
        rows.into_iter()
            .map(|mut r| {
                if r.unit == "t2-lb" {
                    r.t_s += 0.3;
                }
                r
            })
            .collect()
    });
    let out = dir.path().join("r");
    let o = compare(&late, &out, &[]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let s = crate::json(&out.join("summary.json"));
    assert!(
        s["lag"]["lag_s"].as_f64().unwrap().abs() < 0.02,
        "{}",
        s["lag"]
    );
    let flagged: Vec<&str> = s["units"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|u| u["lag_differs"] == true)
        .map(|u| u["unit"].as_str().unwrap())
        .collect();
    let detail: Vec<String> = s["units"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| {
            format!(
                "{} {:.3}±{:.4}",
                u["unit"],
                u["lag_s"].as_f64().unwrap(),
                u["lag_sigma_s"].as_f64().unwrap_or(f64::NAN)
            )
        })
        .collect();
    assert_eq!(flagged, ["t2-lb"], "{detail:?} run {}", s["lag"]);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("≠ run"), "the report marks it");
}

#[test]
fn the_report_is_byte_identical_for_identical_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let m = base().out.join("measured");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for out in [&a, &b] {
        let o = compare(&m, out, &[]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    for f in [
        "summary.json",
        "report.md",
        "report.html",
        "calibration.json",
        "plots/t1.png",
    ] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs between two identical runs"
        );
    }
}

#[test]
fn a_model_compared_with_itself_scores_perfectly() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("s");
    let o = guidance(&[
        "simulate",
        "--speed-kmh",
        "30",
        "--duration-s",
        "40",
        "--quiet",
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = dir.path().join("r");
    let s = sim.to_str().unwrap();
    let o = guidance(&[
        "compare",
        s,
        s,
        "--no-calibrate",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let summary = json(&out.join("summary.json"));
    for u in summary["units"].as_array().unwrap() {
        // Against the run as given: the same samples (the lag resolves to exactly 0).
        for signal in ["gap_mm_raw", "current_a_raw"] {
            let w = &u["signals"][signal]["windows"]["run"];
            let fit = w["nrmse_fit_pct"].as_f64().unwrap();
            let r = w["iso"]["overall"].as_f64().unwrap();
            assert!(fit > 100.0 - 1e-9, "{} {signal}: fit {fit}", u["unit"]);
            assert!(r > 1.0 - 1e-12, "{} {signal}: ISO R {r}", u["unit"]);
        }
        // Against the re-simulation (offsets fitted, all ~0): the solver's own noise only.
        for signal in ["gap_mm", "current_a"] {
            let fit = u["signals"][signal]["windows"]["run"]["nrmse_fit_pct"]
                .as_f64()
                .unwrap();
            assert!(fit > 99.9, "{} {signal}: fit {fit}", u["unit"]);
        }
        let o = u["offset"]["offset_mm"].as_f64().unwrap();
        assert!(o.abs() < 1e-3, "{}: offset {o}", u["unit"]);
    }
}

#[test]
fn missing_units_and_nans_are_named_in_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("m");
    edit_units(&base().out.join("measured"), &m, |rows| {
        rows.into_iter()
            .filter(|r| r.unit != "t1-lf")
            .enumerate()
            .map(|(k, mut r)| {
                if r.unit == "t2-lb" && k % 10 == 0 {
                    r.gap_mm = Some(f64::NAN);
                }
                r
            })
            .collect()
    });
    let out = dir.path().join("r");
    let o = compare(&m, &out, &[]);
    // One unit skipped: the default gate allows none.
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("unit t1-lf: no samples in the measured run"),
        "{md}"
    );
    assert!(md.contains("t2-lb gap_mm:"), "NaN samples named");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["verdict"]["units_skipped"], 1);
    assert!(s["dropped_samples"]["t2-lb gap_mm"].as_u64().unwrap() > 10);
    // With the gate relaxed the same run passes.
    let t = write(
        dir.path(),
        "t.toml",
        b"max_skipped_units = 1\n[gap_mm]\nmax_rmse = 0.25\n",
    );
    let out2 = dir.path().join("r2");
    let o = compare(&m, &out2, &["--thresholds", t.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{}{text}", stderr(&o));
}

#[test]
fn without_currents_left_and_right_are_not_split() {
    // The gaps fix each pair's common offset; the split needs the currents.
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("m");
    edit_units(&base().out.join("measured"), &m, |rows| {
        rows.into_iter()
            .map(|mut r| {
                r.current_a = None;
                r
            })
            .collect()
    });
    let out = dir.path().join("r");
    let o = compare(&m, &out, &[]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let s = json(&out.join("summary.json"));
    let truth = &base().truth["sensor_offset_mm"];
    let mut unsplit = 0;
    for o in s["offsets"].as_array().unwrap() {
        let (u, p) = (o["unit"].as_str().unwrap(), o["partner"].as_str().unwrap());
        let sum = truth[u].as_f64().unwrap() + truth[p].as_f64().unwrap();
        let common = o["pair_common_mm"].as_f64().unwrap();
        assert!(
            (2.0 * common - sum).abs() < 0.1,
            "{u}: pair sum {} for {sum}",
            2.0 * common
        );
        if !o["separated"].as_bool().unwrap() {
            unsplit += 1;
            assert_eq!(
                o["offset_mm"], o["pair_common_mm"],
                "{u}: sum only, split evenly"
            );
        }
    }
    assert!(
        unsplit > 0,
        "some pairs cannot be split from the gaps alone"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("could not be separated"), "the report says so");
}

#[test]
fn compare_bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let measured = base().out.join("measured");
    // No overlap: unit samples long after the run's speed ends.
    let late = dir.path().join("late");
    edit_units(&measured, &late, |rows| {
        rows.into_iter()
            .map(|mut r| {
                r.t_s += 10_000.0;
                r
            })
            .collect()
    });
    let o = compare(&late, &dir.path().join("r1"), &[]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("no overlap"), "{}", stderr(&o));
    // Zero-length run.
    let empty = dir.path().join("empty");
    edit_units(&measured, &empty, |_| Vec::new());
    let o = compare(&empty, &dir.path().join("r2"), &[]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("no unit samples"), "{}", stderr(&o));
    // Missing run directory, missing thresholds, bad thresholds, unknown parameter.
    let sim = base().out.join("simulated");
    let s = sim.to_str().unwrap();
    // A simulated run whose manifest names a solver this build does not have.
    let odd = dir.path().join("odd-solver");
    crate::copy_run(&sim, &odd);
    let mut manifest = json(&odd.join("manifest.json"));
    manifest["details"]["solver"] = "rk4".into();
    std::fs::write(odd.join("manifest.json"), manifest.to_string()).unwrap();
    expect_failure(
        &[
            "compare",
            measured.to_str().unwrap(),
            odd.to_str().unwrap(),
            "--out",
            dir.path().join("r0").to_str().unwrap(),
        ],
        65,
        &["manifest.json", "rk4"],
    );
    expect_failure(
        &["compare", "/nonexistent/run", s, "--out", "/tmp/x"],
        66,
        &["/nonexistent/run"],
    );
    let bad = write(dir.path(), "bad.toml", b"[gap_mm]\nmax_rmse = \"small\"\n");
    let m = measured.to_str().unwrap();
    expect_failure(
        &[
            "compare",
            m,
            s,
            "--out",
            "/tmp/x",
            "--thresholds",
            bad.to_str().unwrap(),
        ],
        65,
        &["bad.toml"],
    );
    expect_failure(
        &[
            "compare",
            m,
            s,
            "--out",
            dir.path().join("r3").to_str().unwrap(),
            "--calibrate",
            "no_such_param",
        ],
        64,
        &["no_such_param"],
    );
    expect_failure(
        &["validate", "/nonexistent.log", "--out", "/tmp/x"],
        66,
        &["/nonexistent.log"],
    );
}

#[test]
fn score_two_signals_from_csv_and_refuse_bad_lines() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = String::from("t_s,value\n");
    let mut b = String::from("t_s,value\n");
    for k in 0..200 {
        let t = k as f64 * 0.01;
        a.push_str(&format!("{t},{}\n", (t * 3.0).sin()));
        b.push_str(&format!("{t},{}\n", (t * 3.0).sin() + 0.1));
    }
    let pa = write(dir.path(), "a.csv", a.as_bytes());
    let pb = write(dir.path(), "b.csv", b.as_bytes());
    let o = guidance(&[
        "score",
        pa.to_str().unwrap(),
        pb.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!((s["bias"].as_f64().unwrap() - 0.1).abs() < 1e-9);
    assert!((s["rmse"].as_f64().unwrap() - 0.1).abs() < 1e-9);
    assert!((s["theil_bias_share"].as_f64().unwrap() - 1.0).abs() < 1e-6);
    let bad = write(dir.path(), "bad.csv", b"t_s,value\n0,1\n0.1,x\n");
    expect_failure(
        &["score", pa.to_str().unwrap(), bad.to_str().unwrap()],
        65,
        &["bad.csv:3:", "value"],
    );
    // A Parquet table without a `value` column (a speed table), and a missing file.
    let speed = dir.path().join("speed.parquet");
    let rows = [0.0, 0.1, 0.2].map(|t| guidance_run::SpeedSample {
        t_s: t,
        speed_mps: 1.0,
        distance_m: None,
    });
    write_table(&speed, &mut guidance_run::speed_frame(&rows).unwrap()).unwrap();
    let (a, sp) = (pa.to_str().unwrap(), speed.to_str().unwrap());
    expect_failure(&["score", a, sp], 65, &["speed.parquet", "`value`"]);
    expect_failure(&["score", a, "/nonexistent.csv"], 66, &["/nonexistent.csv"]);
}

/// The units a report fails, and the failure texts of each.
fn failing(summary: &serde_json::Value) -> std::collections::BTreeMap<String, String> {
    summary["units"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|u| !u["pass"].as_bool().unwrap())
        .map(|u| {
            let f: Vec<&str> = u["failures"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_str().unwrap())
                .collect();
            (u["unit"].as_str().unwrap().to_string(), f.join("; "))
        })
        .collect()
}

/// A small discrimination grid on the shared synthetic run: the exact model passes (every
/// unit's misfit near its noise), and each gross error fails and is named: a dead sensor, a
/// sensor drifting linearly, a left/right pair swapped in the unit map, currents scaled by a wrong DBC factor, a line of
/// another radius. The whole confusion table is `cargo bench --bench discrimination`.
#[test]
fn gates_pass_the_exact_model_and_name_each_gross_error() {
    let b = base();
    let s = json(&b.out.join("summary.json"));
    assert_eq!(b.code, 0, "exact model fails: {:?}", failing(&s));
    for u in s["units"].as_array().unwrap() {
        for k in ["gap_mm", "current_a"] {
            let m = u["signals"][k]["misfit_over_noise"].as_f64().unwrap();
            assert!(
                m < 1.5,
                "{} {k}: misfit {m:.2}x noise on the exact model",
                u["unit"]
            );
        }
        // The noise estimate finds the truth's 0.02 mm and 0.05 A within 15 %.
        let gn = u["signals"]["gap_mm"]["noise"].as_f64().unwrap();
        let cn = u["signals"]["current_a"]["noise"].as_f64().unwrap();
        assert!(
            (gn / 0.02 - 1.0).abs() < 0.15 && (cn / 0.05 - 1.0).abs() < 0.15,
            "{gn} {cn}"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let src = b.out.join("measured");
    let run = |name: &str, f: &dyn Fn(Vec<UnitSample>) -> Vec<UnitSample>| {
        let m = dir.path().join(format!("m-{name}"));
        edit_units(&src, &m, f);
        let out = dir.path().join(format!("c-{name}"));
        let o = compare(&m, &out, &[]);
        assert_eq!(o.status.code(), Some(1), "{name} must fail: {}", stderr(&o));
        failing(&json(&out.join("summary.json")))
    };
    // A dead sensor: t2-lf's gap stuck at its first reading.
    let f = run("dead", &|mut rows| {
        let first = rows.iter().find(|r| r.unit == "t2-lf").unwrap().gap_mm;
        rows.iter_mut()
            .filter(|r| r.unit == "t2-lf")
            .for_each(|r| r.gap_mm = first);
        rows
    });
    assert!(
        f.get("t2-lf").is_some_and(|t| t.contains("gap_mm")),
        "dead t2-lf not named: {f:?}"
    );
    // One sensor drifting: t3-rb's logged gap 0.5 mm high by the run's end, linearly from 0
    // (in the reporting path: the controller and its current do not see it).
    let f = run("drift", &|mut rows| {
        let t_end = rows.iter().map(|r| r.t_s).fold(0.0, f64::max);
        rows.iter_mut()
            .filter(|r| r.unit == "t3-rb")
            .for_each(|r| r.gap_mm = r.gap_mm.map(|g| g + 0.5 * r.t_s / t_end));
        rows
    });
    assert!(
        f.get("t3-rb").is_some_and(|t| t.contains("gap_mm")),
        "drifting t3-rb not named: {f:?}"
    );
    // A pair swapped in the unit map: t1-lf's frames read as t1-rf's and back.
    let f = run("swapped", &|mut rows| {
        for r in rows.iter_mut() {
            r.unit = match r.unit.as_str() {
                "t1-lf" => "t1-rf".into(),
                "t1-rf" => "t1-lf".into(),
                u => u.into(),
            };
        }
        rows
    });
    assert!(
        f.contains_key("t1-lf") && f.contains_key("t1-rf"),
        "swapped pair not named: {f:?}"
    );
    // Every current 10 % high: a wrong factor in the DBC.
    let f = run("scaled", &|mut rows| {
        rows.iter_mut()
            .for_each(|r| r.current_a = r.current_a.map(|i| 1.1 * i));
        rows
    });
    let on_current = f.values().filter(|t| t.contains("current_a")).count();
    assert!(
        on_current >= 20,
        "scaled currents named on {on_current} units: {f:?}"
    );
    // The line of 500 m radius where the run went through 400 m.
    let line = std::fs::read_to_string(repo().join("data/line/jiading-curve.toml")).unwrap();
    let r500 = write(
        dir.path(),
        "r500.toml",
        line.replace("radius_m = 400.0", "radius_m = 500.0")
            .as_bytes(),
    );
    let log = b.out.parent().unwrap().join("run.log");
    let out = dir.path().join("v-r500");
    let o = guidance(&[
        "validate",
        log.to_str().unwrap(),
        "--line",
        r500.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let f = failing(&json(&out.join("summary.json")));
    assert!(f.len() >= 8, "wrong radius fails {} units: {f:?}", f.len());
    assert!(
        f.values().any(|t| t.contains("worst on")),
        "the failing stretch is named: {f:?}"
    );
}

/// Honest uncertainty under model mismatch: springs, dampers, a gain and a mass 10 % off (not
/// calibrated); at least 90 % of the separated offsets should lie within 2 sigma of the truth.
/// Measured 2026-12-15: 14 of 24 before each sigma was scaled by its rows' misfit ratio (the
/// pair differences 2.3-3.0 sigma off); with it 6 of 6 (the other pairs' difference sigmas
/// grow past the separation limit, as they should: they were 0.03-0.11 mm off).
#[test]
fn offsets_sigmas_cover_the_truth_under_mismatch() {
    let dir = tempfile::tempdir().unwrap();
    let truth = "bus_start_unix_s = 1765000000.0\ngap_noise_mm = 0.02\ncurrent_noise_a = 0.05\n\
        update_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\ndropped_fraction = 0.02\n\
        unit_delay_s = 0.3\nspikes = 8\nspike_mm = 2.0\nload_split = 0.03\n\
        [parameters]\nsecondary_damping_ns_per_m = 8800\nkv_v_s_per_m = 2200\nmagnet_mass_kg = 495\n\
        aux_spring_n_per_m = 165000\nprimary_damping_ns_per_m = 22000\n\
        [sensor_offset_mm]\nt1-rb = -0.8\nj1-rf = 0.5\nt3-lb = -0.4\nt3-rb = 0.7\nt2-lf = 0.3\n";
    let (_, out, truth) = synth_and_validate(dir.path(), truth, 41);
    let s = json(&out.join("summary.json"));
    let (mut sep, mut inside) = (0, 0);
    for o in s["offsets"].as_array().unwrap() {
        if !o["separated"].as_bool().unwrap() {
            continue;
        }
        let u = o["unit"].as_str().unwrap();
        let t = truth["sensor_offset_mm"][u].as_f64().unwrap_or(0.0);
        sep += 1;
        inside += usize::from(
            (o["offset_mm"].as_f64().unwrap() - t).abs() <= 2.0 * o["sigma_mm"].as_f64().unwrap(),
        );
    }
    // Honest, not empty: some pairs stay separated (6 measured).
    assert!(sep >= 4, "only {sep} offsets separated");
    assert!(
        inside * 10 >= sep * 9,
        "{inside} of {sep} separated offsets within 2 sigma"
    );
}

#[test]
fn the_diagnosis_names_a_wrong_spring_and_calibrating_it_recovers_the_truth() {
    // The auxiliary spring twice the vehicle file's: every unit misfits.
    let dir = tempfile::tempdir().unwrap();
    let truth = format!(
        "{}\n[parameters]\naux_spring_n_per_m = 3.0e5\n",
        std::fs::read_to_string(crate::repo().join("data/sample/fig20-truth.toml")).unwrap()
    );
    let log = crate::synth_log(
        dir.path(),
        "spring",
        &truth,
        "data/sample/fig20-profile.toml",
        3,
    );
    let out = dir.path().join("d");
    let o = crate::guidance(&[
        "validate",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--diagnose",
        "--quiet",
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "the wrong spring fails: {}",
        stderr(&o)
    );
    let s = crate::json(&out.join("summary.json"));
    let ranked = s["diagnosis"]["parameters"].as_array().unwrap();
    assert_eq!(
        ranked[0]["parameter"],
        "aux_spring_n_per_m",
        "{:?}",
        &ranked[..3]
    );
    // One linear step from 1.5e5 points the right way, short of the truth.
    let suggested = ranked[0]["suggested"].as_f64().unwrap();
    assert!(suggested > 1.6e5, "{suggested}");
    assert!(std::fs::read_to_string(out.join("report.md"))
        .unwrap()
        .contains("Diagnosis"));
    // What the table names, --calibrate fits: the run passes and the spring is recovered.
    let out = dir.path().join("c");
    let o = crate::guidance(&[
        "validate",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--calibrate",
        "load_split",
        "--calibrate",
        "aux_spring_n_per_m",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cal = crate::json(&out.join("calibration.json"));
    let k = cal["parameters"]["aux_spring_n_per_m"].as_f64().unwrap();
    assert!((k - 3.0e5).abs() < 0.1 * 3.0e5, "aux spring {k}");
}
