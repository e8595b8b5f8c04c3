//! `guidance simulate` and `guidance sweep` from the command line.

use crate::{expect_failure, guidance, stderr, write};

fn read(dir: &std::path::Path, f: &str) -> guidance_run::polars::prelude::DataFrame {
    guidance_run::read_table(&dir.join(f)).unwrap()
}

#[test]
fn simulate_writes_the_run_contract() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let o = guidance(&[
        "simulate",
        "--speed-kmh",
        "25",
        "--duration-s",
        "10",
        "--rate",
        "10",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--json",
        "--set",
        "load_split=0.02",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let units = guidance_run::read_units(&out.join("units.parquet")).unwrap();
    assert_eq!(units.len(), 101 * 24);
    assert!(units.iter().all(|u| u.gap_mm.is_some()
        && u.current_a.is_some()
        && u.voltage_v.is_some()
        && u.force_n.is_some()));
    let names: std::collections::BTreeSet<&str> = units.iter().map(|u| u.unit.as_str()).collect();
    assert_eq!(names.len(), 24);
    assert!(names.contains("t1-lf") && names.contains("j3-rb"));
    assert_eq!(read(&out, "edges.parquet").height(), 101 * 12 * 2);
    assert_eq!(read(&out, "bodies.parquet").height(), 101 * 17);
    let speed = guidance_run::read_speed(&out.join("speed.parquet")).unwrap();
    assert!((speed[100].distance_m.unwrap() - 25.0 / 3.6 * 10.0).abs() < 1e-6);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["kind"], "simulated");
    assert_eq!(m["parameters"]["load_split"]["value"], 0.02);
    assert_eq!(m["parameters"]["primary_cy_n_per_m"]["source"], "paper");
    assert!(
        (m["details"]["total_mass_kg"].as_f64().unwrap() - (38000.0 + 4.0 * 3500.0 + 12.0 * 450.0))
            .abs()
            < 1e-9
    );
    assert_eq!(m["inputs"].as_array().unwrap().len(), 2);
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(summary["min_edge_gap_mm"].as_f64().unwrap() > 5.0);
}

#[test]
fn tables_written_while_solving_hold_every_sample_in_order() {
    // 2,501 samples: three row groups of the streaming writer, the last one partial.
    use guidance_model::{simulate, Line, SimConfig, SpeedProfile, Vehicle};
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let o = guidance(&[
        "simulate",
        "--speed-kmh",
        "25",
        "--duration-s",
        "10",
        "--rate",
        "250",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let root = crate::repo();
    let vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
    let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
    let speed = SpeedProfile::constant(25.0 / 3.6, 10.0).unwrap();
    let cfg = SimConfig {
        rate_hz: 250.0,
        ..SimConfig::default()
    };
    let r = simulate(&vehicle, &line, &speed, &cfg, |_| {}).unwrap();
    assert_eq!(r.samples.len(), 2501);
    let units = guidance_run::read_units(&out.join("units.parquet")).unwrap();
    assert_eq!(units.len(), 2501 * 24);
    for (k, row) in units.iter().enumerate() {
        let (s, u) = (&r.samples[k / 24], k % 24);
        assert_eq!(row.t_s, s.t_s);
        assert_eq!(row.unit, vehicle.units[u].name);
        assert_eq!(row.gap_mm, Some(s.obs.sensor_gap_m[u] * 1e3), "row {k}");
        assert_eq!(row.current_a, Some(s.obs.current_a[u]));
    }
    let edges = read(&out, "edges.parquet");
    let gap = guidance_run::f64_col(&edges, "gap_mm").unwrap();
    assert_eq!(gap.len(), 2501 * 24);
    let last = r.samples.last().unwrap();
    assert_eq!(gap[gap.len() - 1], Some(last.obs.edge_gap_m[11][1] * 1e3));
    let bodies = read(&out, "bodies.parquet");
    let y = guidance_run::f64_col(&bodies, "y_m").unwrap();
    assert_eq!(y.len(), 2501 * 17);
    assert_eq!(
        y[1024 * 17 + 3],
        Some(r.samples[1024].y_m[3]),
        "first row of group 2"
    );
}

#[test]
fn simulate_driven_by_a_measured_speed() {
    let tmp = tempfile::tempdir().unwrap();
    // 0x300 TrainSpeed (Motorola): 20.00 km/h = 2000 = 0x07D0, every 0.1 s for 8 s
    let mut log = String::new();
    for k in 0..=80 {
        log.push_str(&format!(
            "(1700000{:03}.{:06}) can0 300#07D0000000000000\n",
            k / 10,
            (k % 10) * 100_000
        ));
    }
    let p = write(tmp.path(), "speed.log", log.as_bytes());
    let run = tmp.path().join("measured");
    let o = guidance(&[
        "ingest",
        p.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = tmp.path().join("sim");
    let o = guidance(&[
        "simulate",
        "--speed-from",
        run.to_str().unwrap(),
        "--rate",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let speed = guidance_run::read_speed(&out.join("speed.parquet")).unwrap();
    assert_eq!(speed.len(), 41);
    assert!(speed
        .iter()
        .all(|s| (s.speed_mps - 20.0 / 3.6).abs() < 1e-9));
    // a speed profile with a hole is refused, naming the gap
    let holey: String = log
        .lines()
        .enumerate()
        .filter(|(i, _)| !(20..60).contains(i))
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    let p = write(tmp.path(), "holey.log", holey.as_bytes());
    let run2 = tmp.path().join("holey");
    assert_eq!(
        guidance(&[
            "ingest",
            p.to_str().unwrap(),
            "--out",
            run2.to_str().unwrap(),
            "--quiet"
        ])
        .status
        .code(),
        Some(0)
    );
    let o = guidance(&[
        "simulate",
        "--speed-from",
        run2.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("gap of 4.100 s"), "{}", stderr(&o));
}

#[test]
fn simulate_bad_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let out = out.to_str().unwrap();
    let bad = write(
        tmp.path(),
        "line.toml",
        b"name = \"x\"\n[[segments]]\nname = \"L\"\nkind = \"straight\"\nlength_m = -5\n",
    );
    let cases: [(&[&str], i32, &[&str]); 7] = [
        (
            &["--speed-kmh", "100", "--duration-s", "60"],
            65,
            &["shorter than the run"],
        ),
        (
            &["--speed-kmh", "25", "--set", "no_such=1"],
            64,
            &["no parameter named no_such"],
        ),
        (
            &["--speed-kmh", "25", "--vehicle", "nope.toml"],
            66,
            &["nope.toml"],
        ),
        (&[], 64, &["--speed-kmh"]),
        (
            &["--speed-kmh", "25", "--line", bad.to_str().unwrap()],
            65,
            &["segment 1 (L)", "length_m must be positive"],
        ),
        (
            &["--speed-from", tmp.path().to_str().unwrap()],
            66,
            &["speed.parquet"],
        ),
        (
            &["--speed-kmh", "25", "--solver", "rk4"],
            64,
            &["unknown solver \"rk4\"", "bs3 or dopri5"],
        ),
    ];
    for (extra, code, texts) in cases {
        let mut args = vec!["simulate", "--quiet", "--out", out];
        args.extend_from_slice(extra);
        expect_failure(&args, code, texts);
    }
}

#[test]
fn sweep_runs_each_speed_and_the_closest_end_shrinks() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let o = guidance(&[
        "sweep",
        "--speeds",
        "25,75",
        "--rate",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (a, b) = (
        s[0]["min_edge_gap_mm"].as_f64().unwrap(),
        s[1]["min_edge_gap_mm"].as_f64().unwrap(),
    );
    assert!(b < a, "75 km/h closest end {b} not below 25 km/h {a}");
    assert!(
        out.join("speed_kmh=25").join("units.parquet").exists()
            && out.join("speed_kmh=75").join("edges.parquet").exists()
    );
}

#[test]
fn contact_at_100_kmh_is_in_the_edges_and_the_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let o = guidance(&[
        "simulate",
        "--speed-kmh",
        "100",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    let c = &m["details"]["contact"];
    assert!(c["events"].as_u64().unwrap() >= 2, "{c}");
    assert!(c["time_s"].as_f64().unwrap() > 1.0, "{c}");
    let ends: Vec<String> = c["ends"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            format!(
                "{} {}",
                e["magnet"].as_str().unwrap(),
                e["end"].as_str().unwrap()
            )
        })
        .collect();
    assert!(
        ends.contains(&"t1-l front".into()) && ends.contains(&"t4-l back".into()),
        "{ends:?}"
    );
    // The manifest's peak is the largest contact_n in edges.parquet, and a touching end's gap
    // is at or below the skid clearance (0) exactly where its contact force is positive.
    let edges = read(&out, "edges.parquet");
    let gap = guidance_run::f64_col(&edges, "gap_mm").unwrap();
    let contact = guidance_run::f64_col(&edges, "contact_n").unwrap();
    let peak = contact.iter().map(|c| c.unwrap()).fold(0.0, f64::max);
    // serde_json's default parser reads a number back within an ulp of what was written.
    let written = c["peak_n"].as_f64().unwrap();
    assert!(
        (peak - written).abs() <= 2.0 * f64::EPSILON * peak,
        "{peak} against {written}"
    );
    let touching = (0..gap.len())
        .filter(|&k| contact[k].unwrap() > 0.0)
        .count();
    assert!(touching > 0);
    assert!(
        (0..gap.len()).all(|k| contact[k].unwrap() == 0.0 || gap[k].unwrap() < 0.05),
        "contact only where the end gap is ~0"
    );
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["contact"]["events"], c["events"]);
    // At 25 km/h nothing touches.
    let out25 = tmp.path().join("sim25");
    let o = guidance(&[
        "simulate",
        "--speed-kmh",
        "25",
        "--duration-s",
        "60",
        "--out",
        out25.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out25.join("manifest.json")).unwrap())
            .unwrap();
    assert_eq!(m["details"]["contact"]["events"], 0);
}

/// `guidance ARGS` run in `here`: exit code, stdout, stderr.
fn guidance_in(here: &std::path::Path, args: &[&str]) -> (i32, String, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(here)
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The binary carries its defaults: every subcommand runs from an empty folder, and the
/// manifests name what was used (`embedded:data/...` with the data file's sha256).
#[test]
fn every_subcommand_runs_from_an_empty_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let here = tmp.path();
    std::fs::copy(
        crate::repo().join("data/sample/fig20.log"),
        here.join("fig20.log"),
    )
    .unwrap();
    let run = |args: &[&str]| {
        let (code, _, err) = guidance_in(here, args);
        (code, err)
    };
    let sha = |p: &str| {
        let bytes = std::fs::read(crate::repo().join(p)).unwrap();
        guidance_run::InputFile::of_bytes(p, &bytes).sha256
    };
    let (code, err) = run(&[
        "simulate",
        "--speed-kmh",
        "25",
        "--duration-s",
        "5",
        "--out",
        "sim",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{err}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(here.join("sim/manifest.json")).unwrap()).unwrap();
    assert_eq!(m["inputs"][0]["path"], "embedded:data/vehicle/tr08.toml");
    assert_eq!(
        m["inputs"][0]["sha256"],
        sha("data/vehicle/tr08.toml").as_str()
    );
    assert_eq!(
        m["inputs"][1]["path"],
        "embedded:data/line/jiading-curve.toml"
    );
    let (code, err) = run(&["ingest", "fig20.log", "--out", "run", "--quiet"]);
    assert_eq!(code, 0, "{err}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(here.join("run/manifest.json")).unwrap()).unwrap();
    assert_eq!(m["inputs"][1]["path"], "embedded:data/can/guidance.dbc");
    assert_eq!(
        m["inputs"][1]["sha256"],
        sha("data/can/guidance.dbc").as_str()
    );
    let (code, err) = run(&["validate", "fig20.log", "--out", "v", "--quiet"]);
    assert_eq!(code, 0, "{err}");
    let (code, err) = run(&[
        "risk",
        "v/measured",
        "--speeds",
        "25",
        "--out",
        "r",
        "--quiet",
    ]);
    assert!(code == 0 || code == 1, "{err}");
    let (code, err) = run(&["defaults", "--out", "d"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read(here.join("d/data/vehicle/tr08.toml")).unwrap(),
        std::fs::read(crate::repo().join("data/vehicle/tr08.toml")).unwrap()
    );
    // A path given that does not exist is an error, not the default.
    let (code, err) = run(&[
        "simulate",
        "--speed-kmh",
        "25",
        "--vehicle",
        "mine.toml",
        "--out",
        "x",
        "--quiet",
    ]);
    assert_eq!(code, 66, "{err}");
    assert!(err.contains("mine.toml"), "{err}");
    // A second `defaults` into its own earlier output replaces it whole, an edit included;
    // a folder of the user's is refused.
    std::fs::write(here.join("d/data/vehicle/tr08.toml"), "edited").unwrap();
    let (code, err) = run(&["defaults", "--out", "d"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read(here.join("d/data/vehicle/tr08.toml")).unwrap(),
        std::fs::read(crate::repo().join("data/vehicle/tr08.toml")).unwrap()
    );
    std::fs::create_dir(here.join("mine")).unwrap();
    std::fs::write(here.join("mine/notes.txt"), "mine").unwrap();
    let (code, err) = run(&["defaults", "--out", "mine"]);
    assert_eq!(code, 64, "{err}");
    assert_eq!(
        std::fs::read_to_string(here.join("mine/notes.txt")).unwrap(),
        "mine"
    );
}

/// The same command gives the same answer wherever it runs: an edited `data/` folder in the
/// working directory is not read unless named, and the shipped DBC keeps its unit view by
/// whatever path it is given.
#[test]
fn a_data_folder_where_the_user_stands_changes_nothing_unless_named() {
    let dir = tempfile::tempdir().unwrap();
    let here = dir.path();
    let clearance = here.join("data/risk/clearance.toml");
    std::fs::create_dir_all(clearance.parent().unwrap()).unwrap();
    let shipped = std::fs::read_to_string(crate::repo().join("data/risk/clearance.toml")).unwrap();
    let edited = shipped.replace("clearance_mm = 3.0", "clearance_mm = 5.6");
    assert_ne!(edited, shipped, "the shipped file sets clearance_mm = 3.0");
    std::fs::write(&clearance, edited).unwrap();
    std::fs::copy(
        crate::repo().join("data/sample/fig20.log"),
        here.join("fig20.log"),
    )
    .unwrap();
    let run = |args: &[&str]| guidance_in(here, args);
    let (code, _, err) = run(&["ingest", "fig20.log", "--out", "run", "--quiet"]);
    assert_eq!(code, 0, "{err}");
    let risk = |extra: &[&str], out: &str| {
        let mut args = vec![
            "risk", "run", "--speeds", "25", "--json", "--quiet", "--out", out,
        ];
        args.extend_from_slice(extra);
        let (code, stdout, err) = run(&args);
        assert!(code <= 2, "{err}");
        serde_json::from_str::<serde_json::Value>(&stdout).unwrap()
    };
    let s = risk(&[], "r1");
    assert_eq!(
        s["risk"]["options"]["clearance_mm"], 3.0,
        "the embedded default"
    );
    let s = risk(&["--defaults", "data/risk/clearance.toml"], "r2");
    assert_eq!(
        s["risk"]["options"]["clearance_mm"], 5.6,
        "the file, when named"
    );
    // The shipped DBC by other spellings of its path: still the unit view.
    let dbc = crate::repo().join("data/can/guidance.dbc");
    std::fs::create_dir_all(here.join("data/can")).unwrap();
    std::fs::copy(&dbc, here.join("data/can/guidance.dbc")).unwrap();
    let by_default = crate::json(&here.join("run/manifest.json"))["counts"]["unit_samples"].clone();
    assert!(by_default.as_u64().unwrap() > 20_000, "{by_default}");
    for given in [dbc.to_str().unwrap(), "./data/can/guidance.dbc"] {
        let (code, _, err) = run(&[
            "ingest",
            "fig20.log",
            "--dbc",
            given,
            "--out",
            "run2",
            "--quiet",
        ]);
        assert_eq!(code, 0, "{err}");
        let m = crate::json(&here.join("run2/manifest.json"));
        assert_eq!(m["counts"]["unit_samples"], by_default, "{given}");
    }
}
