//! JUnit XML, the result format Jenkins, GitLab and GitHub Actions display natively: one test
//! suite per run; for a comparison one test case per unit and gated signal, for risk one per
//! magnet end. A failure's message names the gate, the misfit and where the signal misses most,
//! as the report does.

use crate::compare::Comparison;
use crate::risk::{Risk, Status};

/// What every JUnit file guidance writes starts its root element with, so a later `--junit`
/// knows it may replace the file.
pub const SIGNATURE: &str = "<testsuites name=\"guidance ";

/// The gated signals of a unit, as `gate_failures` names them.
const SIGNALS: [&str; 2] = ["gap_mm", "current_a"];

use super::escape_markup as xml;

/// One test case: passed, failed with its messages, or skipped with its reason.
struct Case {
    class: String,
    name: String,
    failures: Vec<String>,
    skipped: Option<String>,
    /// The case could not run (a campaign's log that did not validate).
    error: Option<String>,
}

fn suite(out: &mut String, name: &str, cases: &[Case]) {
    let failed = cases.iter().filter(|c| !c.failures.is_empty()).count();
    let skipped = cases.iter().filter(|c| c.skipped.is_some()).count();
    let errors = cases.iter().filter(|c| c.error.is_some()).count();
    out.push_str(&format!(
        "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failed}\" errors=\"{errors}\" skipped=\"{skipped}\">\n",
        xml(name),
        cases.len()
    ));
    for c in cases {
        out.push_str(&format!(
            "    <testcase classname=\"{}\" name=\"{}\"",
            xml(&c.class),
            xml(&c.name)
        ));
        if c.failures.is_empty() && c.skipped.is_none() && c.error.is_none() {
            out.push_str("/>\n");
            continue;
        }
        out.push_str(">\n");
        if let Some(why) = &c.error {
            out.push_str(&format!(
                "      <error message=\"{}\" type=\"error\">{}</error>\n",
                xml(why.lines().next().unwrap_or("")),
                xml(why)
            ));
        }
        if let Some(why) = &c.skipped {
            out.push_str(&format!("      <skipped message=\"{}\"/>\n", xml(why)));
        }
        if !c.failures.is_empty() {
            let all = c.failures.join("\n");
            out.push_str(&format!(
                "      <failure message=\"{}\" type=\"gate\">{}</failure>\n",
                xml(&c.failures[0]),
                xml(&all)
            ));
        }
        out.push_str("    </testcase>\n");
    }
    out.push_str("  </testsuite>\n");
}

fn document(tool: &str, suites: &[(String, Vec<Case>)]) -> String {
    let tests: usize = suites.iter().map(|(_, c)| c.len()).sum();
    let failures: usize = suites
        .iter()
        .flat_map(|(_, c)| c)
        .filter(|c| !c.failures.is_empty())
        .count();
    let errors: usize = suites
        .iter()
        .flat_map(|(_, c)| c)
        .filter(|c| c.error.is_some())
        .count();
    let mut out = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{SIGNATURE}{}\" tests=\"{tests}\" failures=\"{failures}\" errors=\"{errors}\">\n",
        xml(tool)
    );
    for (name, cases) in suites {
        suite(&mut out, name, cases);
    }
    out.push_str("</testsuites>\n");
    out
}

/// The cases of one comparison: each scored unit's gap and current gates, and each skipped
/// unit's as skipped with the reason.
fn comparison_cases(run: &str, c: &Comparison) -> Vec<Case> {
    let mut cases = Vec::new();
    for u in &c.units {
        for signal in SIGNALS {
            let prefix = format!("{signal}:");
            cases.push(Case {
                class: format!("{run}.{}", u.unit),
                name: signal.to_string(),
                failures: u
                    .failures
                    .iter()
                    .filter(|f| f.starts_with(&prefix))
                    .cloned()
                    .collect(),
                skipped: None,
                error: None,
            });
        }
    }
    for s in &c.skipped {
        for signal in SIGNALS {
            cases.push(Case {
                class: format!("{run}.{}", s.unit),
                name: signal.to_string(),
                failures: Vec::new(),
                skipped: Some(s.reason.clone()),
                error: None,
            });
        }
    }
    cases
}

/// The same cases read back from a run's `summary.json` (what a campaign has of each run).
fn summary_cases(run: &str, s: &serde_json::Value) -> Vec<Case> {
    let mut cases = Vec::new();
    let list = |k: &str| s[k].as_array().cloned().unwrap_or_default();
    for u in list("units") {
        let unit = u["unit"].as_str().unwrap_or("");
        let failures: Vec<String> = u["failures"]
            .as_array()
            .map(|f| {
                f.iter()
                    .filter_map(|x| x.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default();
        for signal in SIGNALS {
            let prefix = format!("{signal}:");
            cases.push(Case {
                class: format!("{run}.{unit}"),
                name: signal.to_string(),
                failures: failures
                    .iter()
                    .filter(|f| f.starts_with(&prefix))
                    .cloned()
                    .collect(),
                skipped: None,
                error: None,
            });
        }
    }
    for k in list("skipped") {
        for signal in SIGNALS {
            cases.push(Case {
                class: format!("{run}.{}", k["unit"].as_str().unwrap_or("")),
                name: signal.to_string(),
                failures: Vec::new(),
                skipped: Some(k["reason"].as_str().unwrap_or("").to_string()),
                error: None,
            });
        }
    }
    cases
}

/// `campaign --junit`: a suite per run (its unit and signal gates from its summary.json), a
/// suite per log that did not validate (one errored case), and a `drift` suite with a case
/// per unit whose offset the campaign tracks, failed where the drift rule flagged it.
pub fn campaign(
    runs: &[(String, serde_json::Value)],
    errors: &[(String, String)],
    drift: &[(String, Vec<String>)],
) -> String {
    let mut suites: Vec<(String, Vec<Case>)> = runs
        .iter()
        .map(|(run, s)| (run.clone(), summary_cases(run, s)))
        .collect();
    for (run, e) in errors {
        suites.push((
            run.clone(),
            vec![Case {
                class: run.clone(),
                name: "validate".into(),
                failures: Vec::new(),
                skipped: None,
                error: Some(e.clone()),
            }],
        ));
    }
    if !drift.is_empty() {
        let cases = drift
            .iter()
            .map(|(unit, flags)| Case {
                class: "drift".into(),
                name: unit.clone(),
                failures: flags.clone(),
                skipped: None,
                error: None,
            })
            .collect();
        suites.push(("drift".into(), cases));
    }
    document("campaign", &suites)
}

/// `compare`/`validate --junit`: the run's suite of unit and signal gates.
pub fn comparison(run: &str, c: &Comparison) -> String {
    document("compare", &[(run.to_string(), comparison_cases(run, c))])
}

/// `risk --junit`: a case per magnet end; `watch` and `risk` ends fail, with their margin, the
/// closest gap at the run's speed and the speed at which the end reaches the clearance.
pub fn risk(run: &str, r: &Risk) -> String {
    let cases = r
        .ends
        .iter()
        .map(|e| Case {
            class: format!("{run}.{}", e.magnet),
            name: e.end.clone(),
            failures: match e.status {
                Status::Ok => Vec::new(),
                status => vec![format!(
                    "{} {}: {} — margin {:+.3} mm to the {:.2} mm clearance; closest {:.3} mm at {:.0} m, {:.1} km/h in this run{}",
                    e.magnet,
                    e.end,
                    status.as_str(),
                    e.margin_mm,
                    r.options.clearance_mm,
                    e.inferred.gap_mm,
                    e.inferred.s_m,
                    e.inferred.speed_kmh,
                    e.speed_at_clearance_kmh
                        .map(|v| format!("; reaches the clearance at {v:.0} km/h"))
                        .unwrap_or_default()
                )],
            },
            skipped: None,
            error: None,
        })
        .collect::<Vec<_>>();
    document("risk", &[(run.to_string(), cases)])
}

/// Whether `path` is a JUnit file guidance wrote (its root element), so it may be replaced.
pub fn is_guidance_junit(path: &std::path::Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 256];
    let Ok(n) = std::fs::File::open(path).and_then(|mut f| f.read(&mut head)) else {
        return false;
    };
    String::from_utf8_lossy(&head[..n]).contains(SIGNATURE)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_are_escaped_counted_and_failed_with_their_messages() {
        let cases = vec![
            Case {
                class: "run<1>.t1-lf".into(),
                name: "gap_mm".into(),
                failures: vec![
                    "gap_mm: misfit 8.3x noise > 1.5; worst on T1 (RMSE 0.412, 8.3x noise)".into(),
                    "gap_mm: bias \"0.3\" & more".into(),
                ],
                skipped: None,
                error: None,
            },
            Case {
                class: "run<1>.t1-lf".into(),
                name: "current_a".into(),
                failures: Vec::new(),
                skipped: None,
                error: None,
            },
            Case {
                class: "run<1>.t2-rb".into(),
                name: "gap_mm".into(),
                failures: Vec::new(),
                skipped: Some("no samples".into()),
                error: None,
            },
        ];
        let x = document("compare", &[("run<1>".into(), cases)]);
        assert!(x.starts_with("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites name=\"guidance compare\" tests=\"3\" failures=\"1\" errors=\"0\">"), "{x}");
        assert!(x.contains("<testsuite name=\"run&lt;1&gt;\" tests=\"3\" failures=\"1\" errors=\"0\" skipped=\"1\">"), "{x}");
        assert!(
            x.contains("<testcase classname=\"run&lt;1&gt;.t1-lf\" name=\"current_a\"/>"),
            "{x}"
        );
        assert!(x.contains("message=\"gap_mm: misfit 8.3x noise &gt; 1.5; worst on T1 (RMSE 0.412, 8.3x noise)\""), "{x}");
        assert!(
            x.contains("bias &quot;0.3&quot; &amp; more</failure>"),
            "{x}"
        );
        assert!(x.contains("<skipped message=\"no samples\"/>"), "{x}");
        assert!(x.ends_with("</testsuites>\n"));
    }

    #[test]
    fn a_campaign_has_a_suite_per_run_an_error_per_unvalidated_log_and_a_drift_suite() {
        let summary = serde_json::json!({
            "units": [
                {"unit": "t1-lf", "failures": ["current_a: misfit 3.1x noise > 2.5"]},
                {"unit": "t1-lb", "failures": []}
            ],
            "skipped": [{"unit": "t2-rb", "reason": "no gap samples"}]
        });
        let x = campaign(
            &[("day1".into(), summary)],
            &[("day2".into(), "logs/day2.log: bad header\nline 1".into())],
            &[
                ("t1-lf".into(), vec![]),
                ("t3-lf".into(), vec!["t3-lf: moved +0.300 mm".into()]),
            ],
        );
        assert!(
            x.contains(
                "<testsuites name=\"guidance campaign\" tests=\"9\" failures=\"2\" errors=\"1\">"
            ),
            "{x}"
        );
        assert!(
            x.contains(
                "<testsuite name=\"day1\" tests=\"6\" failures=\"1\" errors=\"0\" skipped=\"2\">"
            ),
            "{x}"
        );
        assert!(x.contains("<testcase classname=\"day1.t1-lf\" name=\"current_a\">\n      <failure message=\"current_a: misfit 3.1x noise &gt; 2.5\""), "{x}");
        assert!(
            x.contains("<testcase classname=\"day1.t1-lf\" name=\"gap_mm\"/>"),
            "{x}"
        );
        assert!(x.contains("<error message=\"logs/day2.log: bad header\" type=\"error\">logs/day2.log: bad header\nline 1</error>"), "{x}");
        assert!(
            x.contains("<testsuite name=\"drift\" tests=\"2\" failures=\"1\""),
            "{x}"
        );
        assert!(
            x.contains("<testcase classname=\"drift\" name=\"t1-lf\"/>"),
            "{x}"
        );
    }
}
