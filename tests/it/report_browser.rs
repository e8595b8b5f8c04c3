//! The HTML reports' interactive plots: the page without JavaScript (PNG fallbacks, plain
//! tables, the embedded data against the run's own tables), and the page in headless Chromium
//! (`scripts/browser/check_report.mjs`: no console errors, every chart drawn, a zoom followed
//! by its linked panels, the time/distance switch redrawing).

use crate::{guidance, repo, stderr};
use base64::Engine;
use std::path::Path;

/// The browser check's reading of `report`; `None` (said) where Chromium or the checker's
/// npm package is missing outside CI. In CI (`CI` set) both are required.
pub fn browser_check(report: &Path) -> Option<serde_json::Value> {
    let script = repo().join("scripts/browser/check_report.mjs");
    let ready = repo()
        .join("scripts/browser/node_modules/playwright-core")
        .is_dir()
        && Path::new(&std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into()))
            .exists();
    if !ready {
        assert!(
            std::env::var("CI").is_err(),
            "CI needs Chromium (apt-get install chromium) and `npm ci --prefix scripts/browser`"
        );
        eprintln!("no Chromium or no `npm ci --prefix scripts/browser`: browser check not made");
        return None;
    }
    let o = std::process::Command::new("node")
        .arg(&script)
        .arg(report)
        .output()
        .expect("node runs");
    let text = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| {
        panic!(
            "the browser check printed no JSON ({e}): {text}\n{}",
            String::from_utf8_lossy(&o.stderr)
        )
    });
    eprintln!(
        "{}: {} bytes, drawn in {} ms, {} charts",
        report.display(),
        v["bytes"],
        v["load_ms"],
        v["charts"]
    );
    Some(v)
}

/// Asserts what every report's page must show in the browser.
pub fn assert_draws(v: &serde_json::Value, charts: usize, linked_figures: usize) {
    assert_eq!(v["errors"], serde_json::json!([]), "console errors: {v}");
    assert_eq!(v["blank"], serde_json::json!([]), "blank charts: {v}");
    assert_eq!(v["charts"].as_u64(), Some(charts as u64), "{v}");
    let linked = v["linked"].as_array().unwrap();
    assert_eq!(linked.len(), linked_figures, "{v}");
    for l in linked {
        assert_eq!(
            l["followed"].as_u64().unwrap() + 1,
            l["panels"].as_u64().unwrap(),
            "a zoom of one panel moves every other panel of its figure: {l}"
        );
    }
    assert_eq!(v["ok"], true, "{v}");
}

/// The figures' JSON embedded in a report page.
fn figures(html: &str) -> serde_json::Value {
    let open = "<script type=\"application/json\" id=\"guidance-figures\">";
    let start = html.find(open).expect("the figures' data") + open.len();
    let end = start + html[start..].find("</script>").unwrap();
    serde_json::from_str(&html[start..end]).unwrap()
}

fn floats(b64: &str) -> Vec<f32> {
    let b = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .unwrap();
    b.chunks(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn validate_and_risk_reports_stand_without_javascript_and_draw_in_a_browser() {
    let d = tempfile::tempdir().unwrap();
    let v = d.path().join("v");
    let o = guidance(&[
        "validate",
        "data/sample/fig20.log",
        "--quiet",
        "--out",
        v.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let html = std::fs::read_to_string(v.join("report.html")).unwrap();
    // Without JavaScript: every PNG is in the page (six per-position ones as the fallback of
    // the interactive figure), and the tables are plain HTML.
    assert!(html.starts_with("<!DOCTYPE html>\n<html lang=\"en\" class=\"no-js\">"));
    assert_eq!(
        html.matches("<figure class=\"fallback\"><img loading=\"lazy\"")
            .count(),
        6
    );
    assert_eq!(
        html.matches("<figure><img").count(),
        2,
        "speed and fig. 18 stay"
    );
    assert!(html.contains("<div class=\"iplot\" data-figure=\"units\"></div>"));
    assert!(html.contains("<table><thead>"));
    assert!(
        !html.contains("src=\"http"),
        "nothing loads from the network"
    );
    let md = std::fs::read_to_string(v.join("report.md")).unwrap();
    assert!(!md.contains("iplot") && !md.contains("<script"));

    // The data: the speed, then gap and current of each of the 24 units, measured and model,
    // on time and distance. Each unit's measured gap is the run's units.parquet gap, so its
    // extremes (the sample's 2.5 mm spikes among them) are the table's.
    let f = figures(&html);
    let units = &f[0];
    assert_eq!(units["key"], "units");
    let panels = units["panels"].as_array().unwrap();
    assert_eq!(panels.len(), 1 + 2 * 24);
    let arrays: Vec<Vec<f32>> = units["arrays"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| floats(a.as_str().unwrap()))
        .collect();
    // Distance comes from time through one map, both ascending, spanning the distance the
    // summary gives for the run.
    let map = &units["x_derived"]["d"];
    assert_eq!(map[0], "t");
    let (from, to) = (
        &arrays[map[1].as_u64().unwrap() as usize],
        &arrays[map[2].as_u64().unwrap() as usize],
    );
    assert_eq!(from.len(), to.len());
    assert!(from.windows(2).all(|w| w[0] <= w[1]) && to.windows(2).all(|w| w[0] <= w[1]));
    let summary = crate::json(&v.join("summary.json"));
    let covered = summary["facts"]["distance_m"].as_f64().unwrap();
    let span = (to[to.len() - 1] - to[0]) as f64;
    assert!(
        (span - covered).abs() < 1.0,
        "map spans {span} m, the run {covered} m"
    );
    let table = guidance_run::read_table(&v.join("measured/units.parquet")).unwrap();
    let names: Vec<Option<String>> = table
        .column("unit")
        .unwrap()
        .cast(&polars::prelude::DataType::String)
        .unwrap()
        .str()
        .unwrap()
        .iter()
        .map(|v| v.map(String::from))
        .collect();
    let gaps: Vec<Option<f64>> = table
        .column("gap_mm")
        .unwrap()
        .f64()
        .unwrap()
        .iter()
        .collect();
    for p in panels.iter().skip(1).step_by(2) {
        let title = p["title"].as_str().unwrap();
        let unit = title.split(' ').next().unwrap();
        assert!(title.starts_with(&format!("{unit} gap")), "{title}");
        let measured = &arrays[p["series"][0]["data"].as_u64().unwrap() as usize];
        let t = &arrays[p["x"]["t"].as_u64().unwrap() as usize];
        assert_eq!(measured.len(), t.len());
        assert!(t.windows(2).all(|w| w[0] <= w[1]), "time ascends");
        let own: Vec<f64> = names
            .iter()
            .zip(&gaps)
            .filter(|(n, _)| n.as_deref() == Some(unit))
            .filter_map(|(_, g)| *g)
            .collect();
        let (lo, hi) = own
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), g| (a.min(*g), b.max(*g)));
        let (mlo, mhi) = measured
            .iter()
            .filter(|v| v.is_finite())
            .fold((f32::MAX, f32::MIN), |(a, b), g| (a.min(*g), b.max(*g)));
        assert!((mhi as f64 - hi).abs() < 1e-4, "{unit}: max {mhi} vs {hi}");
        assert!((mlo as f64 - lo).abs() < 1e-4, "{unit}: min {mlo} vs {lo}");
        let markers: Vec<&str> = p["markers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["label"].as_str().unwrap())
            .collect();
        // The run starts on L1 and ends on L2 (data/line/jiading-curve.toml).
        assert_eq!(markers, ["L1", "T1", "C", "T2", "L2"], "{unit}");
        // On distance a marker sits where the page's one time map puts its instant, as it
        // puts the unit's samples (within float32 and the map's decimation).
        for m in p["markers"].as_array().unwrap() {
            let (t, d) = (
                m["at"]["t"].as_f64().unwrap(),
                m["at"]["d"].as_f64().unwrap(),
            );
            let k = from
                .partition_point(|&x| (x as f64) < t)
                .clamp(1, from.len() - 1);
            let (t0, t1) = (from[k - 1] as f64, from[k] as f64);
            let w = if t1 > t0 {
                ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mapped = to[k - 1] as f64 + w * (to[k] as f64 - to[k - 1] as f64);
            assert!(
                (mapped - d).abs() < 0.5,
                "{unit} {}: marker at {d:.2} m, its instant {t:.3} s maps to {mapped:.2} m",
                m["label"]
            );
        }
        assert_eq!(p["spans"][0]["label"], "fit window");
    }

    let r = d.path().join("r");
    let o = guidance(&[
        "risk",
        v.join("measured").to_str().unwrap(),
        "--out",
        r.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let risk_html = std::fs::read_to_string(r.join("report.html")).unwrap();
    let rf = figures(&risk_html);
    let keys: Vec<&str> = rf
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["key"].as_str().unwrap())
        .collect();
    assert_eq!(keys, ["margin-speed", "ends-along-line", "plan"]);
    // The two ends the model has touching come first, t1-l front and t4-l back.
    let along: Vec<&str> = rf[1]["panels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["title"].as_str().unwrap())
        .collect();
    let mut first_two = along[..2].to_vec();
    first_two.sort();
    assert_eq!(first_two, ["t1-l front end (risk)", "t4-l back end (risk)"]);

    if let Some(b) = browser_check(&v.join("report.html")) {
        assert_draws(&b, 49, 1);
        assert_eq!(b["switched"]["changed"], b["switched"]["charts"], "{b}");
    }
    if let Some(b) = browser_check(&r.join("report.html")) {
        // margin against speed, six ends along the line, the plan view
        assert_draws(&b, 1 + 6 + 1, 1);
    }
}
