//! `guidance synth` from the command line: determinism, ASC output, the shipped sample's recipe.

use crate::{expect_failure, guidance, repo, stderr, write};

fn synth(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "synth",
        "--profile",
        "data/sample/fig20-profile.toml",
        "--truth",
        "data/sample/fig20-truth.toml",
        "--seed",
        "2020",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    guidance(&args)
}

#[test]
fn the_shipped_sample_is_what_its_recipe_makes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fig20.log");
    let o = synth(&out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let shipped = std::fs::read(repo().join("data/sample/fig20.log")).unwrap();
    assert!(
        std::fs::read(&out).unwrap() == shipped,
        "data/sample/fig20.log is reproduced byte for byte by data/sample/README.md's command"
    );
    let made = std::fs::read(tmp.path().join("fig20.log.truth.json")).unwrap();
    assert!(
        made == std::fs::read(repo().join("data/sample/fig20.log.truth.json")).unwrap(),
        "data/sample/fig20.log.truth.json is what the recipe writes beside the log"
    );
    let truth: serde_json::Value = serde_json::from_slice(&made).unwrap();
    assert_eq!(truth["seed"], 2020);
    assert_eq!(truth["sensor_offset_mm"]["t3-lf"], -1.5);
    assert_eq!(truth["parameters"]["load_split"]["value"], -0.04);
}

#[test]
fn the_model_flags_reach_the_model_synth_runs() {
    // --solver, --rate and --start-m were accepted and ignored: the log was the default run's.
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a.log"), tmp.path().join("b.log"));
    assert_eq!(synth(&a, &[]).status.code(), Some(0));
    let o = synth(
        &b,
        &["--solver", "dopri5", "--rate", "50", "--start-m", "30"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let truth = |log: &std::path::Path| -> serde_json::Value {
        let p = format!("{}.truth.json", log.display());
        serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
    };
    let (ta, tb) = (truth(&a), truth(&b));
    assert_eq!(
        (&ta["model_solver"], &ta["model_rate_hz"]),
        (&serde_json::json!("rosw"), &serde_json::json!(100.0))
    );
    assert_eq!(
        (
            &tb["model_solver"],
            &tb["model_rate_hz"],
            &tb["model_start_s_m"]
        ),
        (
            &serde_json::json!("dopri5"),
            &serde_json::json!(50.0),
            &serde_json::json!(30.0)
        )
    );
    assert_ne!(ta["model_start_s_m"], tb["model_start_s_m"]);
    assert!(std::fs::read(&a).unwrap() != std::fs::read(&b).unwrap());
    // A rate the model refuses is refused, naming it.
    let c = tmp.path().join("c.log");
    let o = synth(&c, &["--rate", "0"]);
    assert_ne!(o.status.code(), Some(0));
    assert!(stderr(&o).contains("rate"), "{}", stderr(&o));
    assert!(!c.exists());
}

/// Synthesizes the sample as candump and as `format`, ingests both, returns their unit tables.
fn units_via(
    format: &str,
    ext: &str,
) -> (Vec<guidance_run::UnitSample>, Vec<guidance_run::UnitSample>) {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (
        tmp.path().join("a.log"),
        tmp.path().join(format!("b.{ext}")),
    );
    assert_eq!(synth(&a, &[]).status.code(), Some(0));
    let o = synth(&b, &["--format", format]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut units = Vec::new();
    for (log, run) in [(&a, tmp.path().join("ra")), (&b, tmp.path().join("rb"))] {
        let o = guidance(&[
            "ingest",
            log.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "--quiet",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        units.push(guidance_run::read_units(&run.join("units.parquet")).unwrap());
    }
    let b = units.pop().unwrap();
    (units.pop().unwrap(), b)
}

#[test]
fn asc_output_ingests_to_the_same_units() {
    let (ua, ub) = units_via("asc", "asc");
    assert!(
        ua == ub,
        "ASC and candump both keep microseconds: identical tables"
    );
}

#[test]
fn mcap_output_ingests_to_the_same_units() {
    let (ua, ub) = units_via("mcap", "mcap");
    assert_eq!(ua.len(), ub.len());
    // candump keeps microseconds, MCAP nanoseconds: times agree to 1 µs, values exactly.
    for (a, b) in ua.iter().zip(&ub) {
        assert!(
            (a.t_s - b.t_s).abs() < 1e-6
                && a.unit == b.unit
                && a.gap_mm == b.gap_mm
                && a.current_a == b.current_a,
            "{a:?} vs {b:?}"
        );
    }
}

#[test]
fn synth_bad_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x.log");
    let drop = write(tmp.path(), "truth.toml", b"dropped_fraction = 0.9\n");
    let unit = write(
        tmp.path(),
        "truth2.toml",
        b"[sensor_offset_mm]\nt9-lf = 1.0\n",
    );
    let csv = write(tmp.path(), "p.csv", b"t_s,speed_kmh\n0,0\n1,x\n");
    let profile = "data/sample/fig20-profile.toml";
    let truth = "data/sample/fig20-truth.toml";
    let cases: [([&str; 2], i32, &[&str]); 4] = [
        (["nope.toml", truth], 66, &["nope.toml"]),
        (
            [profile, drop.to_str().unwrap()],
            65,
            &["truth.toml", "dropped_fraction"],
        ),
        ([profile, unit.to_str().unwrap()], 65, &["t9-lf"]),
        ([csv.to_str().unwrap(), truth], 65, &["p.csv:3:"]),
    ];
    for ([p, t], code, texts) in cases {
        expect_failure(
            &[
                "synth",
                "--profile",
                p,
                "--truth",
                t,
                "--out",
                out.to_str().unwrap(),
            ],
            code,
            texts,
        );
    }
}

#[test]
fn export_mcap_reads_back_with_counts_and_values() {
    let tmp = tempfile::tempdir().unwrap();
    let (m, s) = (tmp.path().join("measured"), tmp.path().join("simulated"));
    let o = guidance(&[
        "ingest",
        "data/sample/fig20.log",
        "--out",
        m.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = guidance(&[
        "simulate",
        "--speed-from",
        m.to_str().unwrap(),
        "--rate",
        "10",
        "--out",
        s.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = tmp.path().join("both.mcap");
    let o = guidance(&[
        "export-mcap",
        m.to_str().unwrap(),
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let bytes = std::fs::read(&out).unwrap();
    let mut counts = std::collections::BTreeMap::<String, u64>::new();
    let mut first_gap: Option<(u64, f64)> = None;
    let mut last_t = 0u64;
    let mut can = 0u64;
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        assert!(msg.log_time >= last_t, "time order");
        last_t = msg.log_time;
        *counts.entry(msg.channel.topic.clone()).or_default() += 1;
        if msg.channel.topic == "/measured/t1-lf/gap_mm" && first_gap.is_none() {
            let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap();
            first_gap = Some((msg.log_time, v["value"].as_f64().unwrap()));
        }
        if msg.channel.topic == "/measured/can" {
            assert_eq!(
                msg.channel.schema.as_ref().unwrap().name,
                "can_msgs/msg/Frame"
            );
            can += 1;
        }
    }
    let units = guidance_run::read_units(&m.join("units.parquet")).unwrap();
    let t1lf: Vec<_> = units.iter().filter(|u| u.unit == "t1-lf").collect();
    assert_eq!(counts["/measured/t1-lf/gap_mm"], t1lf.len() as u64);
    let (t, v) = first_gap.unwrap();
    assert_eq!(v, t1lf[0].gap_mm.unwrap());
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(m.join("manifest.json")).unwrap()).unwrap();
    let start = manifest["start_unix_ns"].as_i64().unwrap() as f64;
    assert!(
        (t as f64 - (start + t1lf[0].t_s * 1e9)).abs() < 1000.0,
        "ns from the run's absolute start"
    );
    assert_eq!(can, 27000);
    let sim_units = guidance_run::read_units(&s.join("units.parquet")).unwrap();
    assert_eq!(
        counts["/simulated/t4-rb/force_n"],
        sim_units.iter().filter(|u| u.unit == "t4-rb").count() as u64
    );
    assert!(
        counts.contains_key("/measured/speed_mps") && counts.contains_key("/simulated/speed_mps")
    );
}
