//! `guidance campaign`: three short synthetic runs of one vehicle, t3-lf's sensor moved by
//! 0.3 mm in the last; incremental reruns, `--reduce`, `--plan`.

use crate::{guidance, json, stderr, synth_log, write};
use std::path::Path;

/// A short run that still reaches the curve in its fit half (about 500 m at 25 km/h).
const SHORT_PROFILE: &str = "[[phases]]\nkind = \"hold\"\nduration_s = 5.0\n\n\
[[phases]]\nkind = \"ramp\"\nto_kmh = 25.0\naccel_mps2 = 0.5\n\n\
[[phases]]\nkind = \"cruise\"\nduration_s = 55.0\n\n\
[[phases]]\nkind = \"ramp\"\nto_kmh = 0.0\naccel_mps2 = 0.7\n\n\
[[phases]]\nkind = \"hold\"\nduration_s = 5.0\n";

fn truth(start_unix_s: u64, t3_lf_mm: f64) -> String {
    format!(
        "bus_start_unix_s = {start_unix_s}.0\nload_split = 0.03\ngap_noise_mm = 0.02\ncurrent_noise_a = 0.05\n\
         update_interval_ms = [100.0, 200.0]\nspeed_interval_ms = 100.0\ndropped_fraction = 0.01\nspikes = 2\n\
         [sensor_offset_mm]\nt1-lf = 0.6\nt2-rf = -0.5\nt3-lf = {t3_lf_mm}\n"
    )
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn campaign_flags_a_moved_sensor_reuses_unchanged_runs_and_reduces_identically() {
    let d = tempfile::tempdir().unwrap();
    let profile = write(d.path(), "short-profile.toml", SHORT_PROFILE.as_bytes());
    let logs = d.path().join("logs");
    std::fs::create_dir(&logs).unwrap();
    // Names out of time order: the campaign orders runs by the logs' start times.
    let p = profile.to_str().unwrap();
    synth_log(&logs, "c-first", &truth(1766000000, 0.4), p, 1);
    synth_log(&logs, "a-second", &truth(1766086400, 0.4), p, 2);
    synth_log(&logs, "b-third", &truth(1766172800, 0.7), p, 3);
    // The truth TOMLs beside the logs are not logs: the folder gives three.
    let out = d.path().join("campaign");
    let o = guidance(&[
        "campaign",
        logs.to_str().unwrap(),
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "a drift is exit 2: {err}");
    assert_eq!(err.matches("validated in").count(), 3, "{err}");
    let s = json(&out.join("summary.json"));
    let runs: Vec<&str> = s["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["run"].as_str().unwrap())
        .collect();
    assert_eq!(runs, ["c-first", "a-second", "b-third"], "time order");
    for r in s["runs"].as_array().unwrap() {
        assert_eq!(r["verdict"], "pass", "{r}");
    }
    let drifts = s["drifts"].as_array().unwrap();
    assert_eq!(drifts.len(), 1, "only the moved sensor: {drifts:?}");
    let dr = &drifts[0];
    assert_eq!(dr["unit"], "t3-lf");
    assert_eq!(dr["run"], "b-third");
    assert_eq!(dr["previous_run"], "a-second");
    let change = dr["change_mm"].as_f64().unwrap();
    assert!((change - 0.3).abs() < 0.02, "change {change}");
    eprintln!(
        "drift z {:.1}; largest unflagged move: {}",
        dr["change_over_sigma"].as_f64().unwrap(),
        s["largest_unflagged_move"]
    );
    assert_eq!(s["load_split_changes"].as_array().unwrap().len(), 2);
    assert_eq!(s["lag_changes"].as_array().unwrap().len(), 2);
    for f in ["runs", "offsets", "fit"] {
        assert!(out.join(format!("campaign/{f}.parquet")).is_file(), "{f}");
    }
    for r in ["a-second", "b-third", "c-first"] {
        assert!(out.join(format!("run={r}/report.html")).is_file(), "{r}");
        assert!(out
            .join(format!("run={r}/measured/units.parquet"))
            .is_file());
    }
    // The tables: one row per run, per run and unit, per run, unit and signal.
    let t = guidance_run::read_table(&out.join("campaign/runs.parquet")).unwrap();
    assert_eq!(t.height(), 3);
    for c in [
        "run",
        "start_unix_ns",
        "duration_s",
        "distance_m",
        "top_speed_mps",
        "verdict",
        "units_failed",
        "load_split",
        "load_split_sigma",
        "lag_s",
        "lag_sigma_s",
        "vehicle_sha256",
        "line_sha256",
    ] {
        assert!(t.column(c).is_ok(), "runs.parquet lacks {c}");
    }
    let split = t
        .column("load_split")
        .unwrap()
        .f64()
        .unwrap()
        .get(0)
        .unwrap();
    assert!((split - 0.03).abs() < 0.01, "load split {split}");
    let t = guidance_run::read_table(&out.join("campaign/offsets.parquet")).unwrap();
    assert_eq!(t.height(), 72);
    assert_eq!(t.width(), 7);
    let t = guidance_run::read_table(&out.join("campaign/fit.parquet")).unwrap();
    assert_eq!(t.height(), 3 * 24 * 4);
    // The report: drift first, each run linked.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let drift_at = html.find("t3-lf: moved").expect("the drift in the report");
    let runs_at = html.find("<h2>Runs</h2>").unwrap();
    assert!(drift_at < runs_at);
    assert!(html.contains("href=\"run=b-third/report.html\""));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("t3-lf: moved +0.30"), "{md}");

    let tables: Vec<Vec<u8>> = ["runs", "offsets", "fit"]
        .iter()
        .map(|f| bytes(&out.join(format!("campaign/{f}.parquet"))))
        .collect();
    let summary = bytes(&out.join("summary.json"));

    // Again: nothing to validate, and it says so.
    let o = guidance(&[
        "campaign",
        logs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.matches("reused").count(), 4, "{err}");
    assert!(err.contains("nothing validated again"), "{err}");
    assert!(!err.contains("validated in"), "{err}");

    // --reduce from the folders alone: the same tables, byte for byte; with --junit, a
    // suite per run and the drift suite, read by a JUnit parser no one here wrote.
    let junit = d.path().join("campaign.xml");
    let o = guidance(&[
        "campaign",
        "--reduce",
        out.to_str().unwrap(),
        "--quiet",
        "--junit",
        junit.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    if let Some(p) = crate::junit_cli::peer(&junit) {
        let suites: Vec<&str> = p["suites"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["name"].as_str().unwrap())
            .collect();
        assert_eq!(suites, ["c-first", "a-second", "b-third", "drift"], "{p}");
        for s in &p["suites"].as_array().unwrap()[..3] {
            assert_eq!(
                (s["tests"].as_u64(), s["failures"].as_u64()),
                (Some(48), Some(0)),
                "{s}"
            );
        }
        let drift = &p["suites"][3];
        assert_eq!(drift["tests"].as_u64(), Some(24), "{drift}");
        let failed: Vec<&serde_json::Value> = drift["cases"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["result"] == "failure")
            .collect();
        assert_eq!(failed.len(), 1, "{drift}");
        assert_eq!(failed[0]["name"], "t3-lf");
        let m = failed[0]["message"].as_str().unwrap();
        assert!(
            m.starts_with("t3-lf: moved +0.3") && m.contains("from run a-second to run b-third"),
            "{m}"
        );
    }
    // The report in a browser: offsets across runs (24 units, the drifting one first) and
    // load split and lag, each figure zooming together.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let first_panel = html
        .find("\"title\":\"t3-lf (DRIFT)\"")
        .expect("t3-lf flagged in the figure");
    assert!(
        html[..first_panel].matches("\"title\":").count() <= 2,
        "the drifting unit first"
    );
    if let Some(b) = crate::report_browser::browser_check(&out.join("report.html")) {
        crate::report_browser::assert_draws(&b, 24 + 2, 2);
    }
    for (f, before) in ["runs", "offsets", "fit"].iter().zip(&tables) {
        assert_eq!(
            &bytes(&out.join(format!("campaign/{f}.parquet"))),
            before,
            "{f}.parquet differs after --reduce"
        );
    }
    assert_eq!(bytes(&out.join("summary.json")), summary);

    // A log made anew (another seed) is validated again; the other two are reused.
    synth_log(&logs, "c-first", &truth(1766000000, 0.4), p, 4);
    let o = guidance(&[
        "campaign",
        logs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("run=c-first: validated in"), "{err}");
    assert!(err.contains("run=a-second: reused"), "{err}");
    assert!(err.contains("run=b-third: reused"), "{err}");
    assert!(err.contains("1 validated, 2 reused"), "{err}");
    // Another flag is another input: every run is validated again.
    let o = guidance(&[
        "campaign",
        logs.to_str().unwrap(),
        "--max-lag-s",
        "1.9",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("3 validated, 0 reused"), "{err}");

    // The plan: one validate command per log, in run-folder order, with every flag.
    let o = guidance(&[
        "campaign",
        logs.to_str().unwrap(),
        "--plan",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[0]["out"].as_str().unwrap().ends_with("run=a-second"));
    let cmd: Vec<&str> = lines[0]["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert_eq!(&cmd[..2], ["guidance", "validate"]);
    assert!(cmd.contains(&"--max-lag-s"));
}

#[test]
fn campaign_refuses_a_folder_it_did_not_write_and_a_missing_log() {
    let d = tempfile::tempdir().unwrap();
    let mine = d.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    write(&mine, "notes.txt", b"mine");
    crate::expect_failure(
        &[
            "campaign",
            "data/sample/fig20.log",
            "--out",
            mine.to_str().unwrap(),
        ],
        64,
        &["not replaced"],
    );
    assert_eq!(bytes(&mine.join("notes.txt")), b"mine");
    crate::expect_failure(
        &[
            "campaign",
            "no/such.log",
            "--out",
            d.path().join("c").to_str().unwrap(),
        ],
        66,
        &["no/such.log", "no such file"],
    );
    // A pipe or a device cannot be a campaign's log (each is read twice): said so, not "no
    // such file".
    #[cfg(unix)]
    crate::expect_failure(
        &[
            "campaign",
            "/dev/null",
            "--out",
            d.path().join("c").to_str().unwrap(),
        ],
        66,
        &["/dev/null: not a regular file", "reads each log twice"],
    );
    crate::expect_failure(
        &[
            "campaign",
            "-",
            "--out",
            d.path().join("c").to_str().unwrap(),
        ],
        66,
        &["-: not a regular file"],
    );
    // A log that cannot be read is said, and its code is the campaign's.
    let bad = write(d.path(), "bad.log", b"hello\nworld\n");
    crate::expect_failure(
        &[
            "campaign",
            bad.to_str().unwrap(),
            "--out",
            d.path().join("c").to_str().unwrap(),
        ],
        65,
        &["run=bad: error", "unknown log format", "1 with an error"],
    );
}
