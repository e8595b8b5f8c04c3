//! `--junit FILE` read back by a JUnit reader no one here wrote (Python's junitparser, through
//! `scripts/junit_peer.py`): the sample's validate passes every case; a run of a wrong model
//! fails exactly the units the summary fails, each message naming its gate and worst window;
//! risk's ends fail where the verdict says watch or risk.

use crate::{guidance, json, repo, stderr};
use std::collections::BTreeSet;
use std::path::Path;

/// junitparser's reading of `file`; `None` (said) where it is not installed outside CI.
pub fn peer(file: &Path) -> Option<serde_json::Value> {
    let o = std::process::Command::new("python3")
        .arg(repo().join("scripts/junit_peer.py"))
        .arg(file)
        .output()
        .expect("python3 runs");
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        if err.contains("No module named 'junitparser'") && std::env::var("CI").is_err() {
            eprintln!(
                "junitparser is not installed (pip install junitparser): JUnit peer check not made"
            );
            return None;
        }
        panic!("junitparser could not read {}: {err}", file.display());
    }
    Some(serde_json::from_slice(&o.stdout).unwrap())
}

fn failing_units(summary: &serde_json::Value) -> BTreeSet<String> {
    summary["units"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|u| u["pass"] == false)
        .map(|u| u["unit"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn validate_and_risk_junit_read_in_a_peer_junit_parser() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The sample passes: 48 cases (24 units, gap and current), none failed.
    let (out, junit) = (d.join("v"), d.join("validate.xml"));
    let o = guidance(&[
        "validate",
        "data/sample/fig20.log",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    if let Some(p) = peer(&junit) {
        assert_eq!(
            (p["tests"].as_u64(), p["failures"].as_u64()),
            (Some(48), Some(0)),
            "{p}"
        );
        let s = &p["suites"][0];
        assert_eq!(s["name"], "fig20");
        assert!(s["cases"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["result"] == "passed"));
    }
    // A wrong model (the auxiliary spring doubled, not calibrated): the failing units are
    // exactly the summary's, with gate and worst window in the message. Written over the
    // earlier file, which is guidance's own.
    let out = d.join("w");
    let o = guidance(&[
        "validate",
        "data/sample/fig20.log",
        "--set",
        "aux_spring_n_per_m=300000",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let summary = json(&out.join("summary.json"));
    let failing = failing_units(&summary);
    assert!(!failing.is_empty());
    if let Some(p) = peer(&junit) {
        let cases = p["suites"][0]["cases"].as_array().unwrap();
        let failed: BTreeSet<String> = cases
            .iter()
            .filter(|c| c["result"] == "failure")
            .map(|c| {
                c["classname"]
                    .as_str()
                    .unwrap()
                    .trim_start_matches("fig20.")
                    .to_string()
            })
            .collect();
        assert_eq!(
            failed, failing,
            "JUnit failures are the summary's failing units"
        );
        for c in cases.iter().filter(|c| c["result"] == "failure") {
            let m = c["message"].as_str().unwrap();
            let name = c["name"].as_str().unwrap();
            assert!(m.starts_with(&format!("{name}: ")), "{m}");
            assert!(m.contains("worst on "), "the worst window is named: {m}");
        }
        assert_eq!(
            p["failures"].as_u64().unwrap() as usize,
            cases.iter().filter(|c| c["result"] == "failure").count()
        );
    }
    // Risk on the sample: a case per magnet end (24); the ends the summary puts at watch or
    // risk fail, the rest pass.
    let (risk_out, risk_junit) = (d.join("r"), d.join("risk.xml"));
    let o = guidance(&[
        "risk",
        d.join("v/measured").to_str().unwrap(),
        "--quiet",
        "--json",
        "--out",
        risk_out.to_str().unwrap(),
        "--junit",
        risk_junit.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let not_ok: BTreeSet<String> = s["risk"]["ends"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["status"] != "ok")
        .map(|e| {
            format!(
                "{} {}",
                e["magnet"].as_str().unwrap(),
                e["end"].as_str().unwrap()
            )
        })
        .collect();
    assert!(
        not_ok.contains("t1-l front") && not_ok.contains("t4-l back"),
        "{not_ok:?}"
    );
    if let Some(p) = peer(&risk_junit) {
        assert_eq!(p["tests"].as_u64(), Some(24));
        let failed: BTreeSet<String> = p["suites"][0]["cases"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["result"] == "failure")
            .map(|c| {
                let class = c["classname"].as_str().unwrap();
                let magnet = class.rsplit('.').next().unwrap();
                format!("{magnet} {}", c["name"].as_str().unwrap())
            })
            .collect();
        assert_eq!(failed, not_ok);
    }
    // A user's file is not a JUnit target.
    let theirs = d.join("theirs.xml");
    std::fs::write(&theirs, "<mine/>").unwrap();
    let o = guidance(&[
        "risk",
        d.join("v/measured").to_str().unwrap(),
        "--quiet",
        "--out",
        d.join("r2").to_str().unwrap(),
        "--junit",
        theirs.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(64), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&theirs).unwrap(), "<mine/>");
}
