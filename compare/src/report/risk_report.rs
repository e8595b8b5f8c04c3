//! The risk report: `summary.json`, `report.md`, `report.html` and `plots/` for `guidance risk`.

use super::content::Block;
use super::plots;
use crate::risk::ClearanceSpeedMethod;
use crate::risk::{Risk, Status};
use crate::CompareError;
use std::path::Path;

fn f(v: f64, d: usize) -> String {
    if v.is_finite() {
        format!("{v:.d$}")
    } else {
        "–".into()
    }
}

fn blocks(r: &Risk, run: &str) -> Vec<Block> {
    use Block::*;
    let mut b = vec![
        Heading(1, "Guidance friction risk".into()),
        Heading(2, format!("Verdict: {}", r.status.as_str().to_uppercase())),
    ];
    let count = |s: Status| r.ends.iter().filter(|e| e.status == s).count();
    let mut v = vec![format!(
        "{} magnet ends: {} ok, {} watch, {} risk, against a clearance of {} mm (watch below {} mm of margin), at the run's speed and {} km/h.",
        r.ends.len(),
        count(Status::Ok),
        count(Status::Watch),
        count(Status::Risk),
        r.options.clearance_mm,
        r.options.watch_mm,
        r.options.speeds_kmh.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(", ")
    )];
    v.push(format!(
        "run: `{run}`; {}",
        if r.calibrated {
            "calibrated model (sensor offsets and parameters from calibration.json)"
        } else {
            "UNCALIBRATED model"
        }
    ));
    v.extend(r.notes.iter().cloned());
    b.push(List(v));
    b.push(Interactive("margin-speed".into()));
    b.push(Image(
        "vehicle-map".into(),
        "Margin of every magnet end".into(),
    ));
    b.push(Heading(2, "Magnet ends".into()));
    b.push(Para("Closest gap of each end: inferred (the calibrated model driven by this run's speed; no sensor sees the ends) and predicted at each planned speed, with the speed at which the end would reach the clearance.".into()));
    let mut head = vec![
        "magnet end".to_string(),
        "run: min gap mm".into(),
        "at s m".into(),
        "at km/h".into(),
    ];
    for v in &r.options.speeds_kmh {
        head.push(format!("{v} km/h mm"));
    }
    head.extend([
        "reaches clearance at km/h".to_string(),
        "margin mm".into(),
        "status".into(),
    ]);
    let rows = r
        .ends
        .iter()
        .map(|e| {
            let mut row = vec![
                format!("{} {}", e.magnet, e.end),
                f(e.inferred.gap_mm, 3),
                f(e.inferred.s_m, 1),
                f(e.inferred.speed_kmh, 1),
            ];
            row.extend(e.predicted.iter().map(|p| f(p.1.gap_mm, 3)));
            row.push(match (e.speed_at_clearance_kmh, e.speed_at_clearance_how) {
                (Some(v), Some(ClearanceSpeedMethod::Extrapolated)) => {
                    format!("≈{v:.0} (extrapolated)")
                }
                (Some(v), Some(ClearanceSpeedMethod::AtOrBelowLowest)) => format!("≤{v:.0}"),
                (Some(v), _) => format!("{v:.0}"),
                _ => "–".into(),
            });
            row.push(format!("{:+.3}", e.margin_mm));
            row.push(e.status.as_str().into());
            row
        })
        .collect();
    b.push(Table(head, rows));
    b.push(Heading(2, "Predicted contact".into()));
    let touching = contacts(r);
    if touching.is_empty() {
        b.push(Para("No magnet end touches the rail in the calibrated model, at the run's speed or at any planned speed.".into()));
    } else {
        b.push(Para("Magnet ends whose gap reaches the skid clearance in the calibrated model: the end rubs the rail (contact spring and Coulomb friction), at the run's speed or at a planned speed.".into()));
        let rows = touching
            .iter()
            .map(|(end, run, c)| {
                vec![
                    end.clone(),
                    run.clone(),
                    c.contact_events.to_string(),
                    f(c.contact_s, 2),
                    f(c.peak_contact_n / 1e3, 2),
                ]
            })
            .collect();
        b.push(Table(
            vec![
                "magnet end".into(),
                "speed".into(),
                "events".into(),
                "in contact s".into(),
                "peak kN".into(),
            ],
            rows,
        ));
    }
    b.push(Interactive("ends-along-line".into()));
    b.push(Interactive("plan".into()));
    b.push(Image(
        "closest-ends".into(),
        "The closest ends along the line, per speed (fig. 19)".into(),
    ));
    b.push(Heading(2, "Measured, unit by unit".into()));
    b.push(Para("Smallest sensor gap with the installation offset removed (single-frame spikes left out), against the calibrated model at the same sensor: the RMSE between them says whether measured and inferred pictures agree.".into()));
    b.push(Table(
        [
            "unit",
            "offset mm",
            "min gap mm",
            "at s m",
            "at km/h",
            "model min mm",
            "RMSE mm",
            "spikes",
        ]
        .map(String::from)
        .to_vec(),
        r.units
            .iter()
            .map(|u| {
                vec![
                    u.unit.clone(),
                    format!("{:+.3}", u.offset_mm),
                    f(u.min_gap_mm, 3),
                    f(u.at_s_m, 1),
                    f(u.at_speed_kmh, 1),
                    f(u.model_min_gap_mm, 3),
                    f(u.rmse_mm, 3),
                    u.spikes.to_string(),
                ]
            })
            .collect(),
    ));
    if let Some(base) = &r.baseline {
        b.push(Heading(2, "Against the baseline run".into()));
        b.push(Para(format!(
            "Smallest corrected sensor gap on the stretch of line both runs covered; worse means more than {} mm below the baseline.",
            r.options.baseline_tolerance_mm
        )));
        b.push(Table(
            [
                "unit",
                "stretch m",
                "new min mm",
                "baseline min mm",
                "change mm",
                "verdict",
            ]
            .map(String::from)
            .to_vec(),
            base.iter()
                .map(|u| {
                    vec![
                        u.unit.clone(),
                        format!("{:.0}–{:.0}", u.s0_m, u.s1_m),
                        f(u.new_min_gap_mm, 3),
                        f(u.baseline_min_gap_mm, 3),
                        format!("{:+.3}", u.new_min_gap_mm - u.baseline_min_gap_mm),
                        if u.worse {
                            "FAIL: worse".into()
                        } else {
                            "not worse".into()
                        },
                    ]
                })
                .collect(),
        ));
    }
    b
}

pub fn write(out: &Path, r: &Risk, run: &str) -> Result<serde_json::Value, CompareError> {
    let plots_dir = out.join("plots");
    std::fs::create_dir_all(&plots_dir).map_err(|e| super::io(&plots_dir, e))?;
    let map = plots_dir.join("vehicle-map.png");
    plots::vehicle_map(&map, r)?;
    let mut order: Vec<usize> = (0..r.ends.len()).collect();
    order.sort_by(|a, b| r.ends[*a].margin_mm.total_cmp(&r.ends[*b].margin_mm));
    let closest = plots_dir.join("closest-ends.png");
    plots::closest_ends(&closest, r, &order[..order.len().min(2)])?;
    let pngs = [
        ("vehicle-map", "Margin of every magnet end", map),
        (
            "closest-ends",
            "The closest ends along the line, per speed (fig. 19)",
            closest,
        ),
    ]
    .map(|(k, t, p)| (k.to_string(), t.to_string(), p));
    let summary = serde_json::json!({"tool": "guidance", "version": env!("CARGO_PKG_VERSION"), "run": run, "risk": r});
    super::write_text(
        out,
        "summary.json",
        serde_json::to_string_pretty(&summary).expect("JSON") + "\n",
    )?;
    super::write_documents(
        out,
        &format!("Guidance friction risk: {run}"),
        blocks(r, run),
        &pngs,
        &super::figures::risk(r),
        r.status == Status::Ok,
    )?;
    Ok(summary)
}

/// Every (end, run, closest) where the end touches the rail: the run's own speed first, then
/// the planned speeds.
fn contacts(r: &Risk) -> Vec<(String, String, crate::risk::Closest)> {
    let mut out = Vec::new();
    for e in &r.ends {
        let name = format!("{} {}", e.magnet, e.end);
        let runs = std::iter::once(("run".to_string(), e.inferred))
            .chain(e.predicted.iter().map(|(v, c)| (format!("{v} km/h"), *c)));
        for (label, c) in runs {
            if c.contact_events > 0 || c.peak_contact_n > 0.0 {
                out.push((name.clone(), label, c));
            }
        }
    }
    out
}

/// The table for the terminal.
pub fn text(r: &Risk) -> String {
    let mut s = format!("risk verdict: {}\n", r.status.as_str().to_uppercase());
    s.push_str(&format!("{:<14} {:>9}", "magnet end", "run mm"));
    for v in &r.options.speeds_kmh {
        s.push_str(&format!(" {:>9}", format!("{v} km/h")));
    }
    s.push_str(&format!(" {:>10} {:>9}  status\n", "at clear.", "margin"));
    for e in &r.ends {
        s.push_str(&format!(
            "{:<14} {:>9.3}",
            format!("{} {}", e.magnet, e.end),
            e.inferred.gap_mm
        ));
        for p in &e.predicted {
            s.push_str(&format!(" {:>9.3}", p.1.gap_mm));
        }
        let at = e
            .speed_at_clearance_kmh
            .map_or("–".to_string(), |v| format!("{v:.0}"));
        s.push_str(&format!(
            " {:>10} {:>+9.3}  {}\n",
            at,
            e.margin_mm,
            e.status.as_str()
        ));
    }
    if let Some(rows) = &r.baseline {
        let worse = crate::risk::worse_than_baseline(rows);
        if worse.is_empty() {
            s.push_str(&format!(
                "baseline: no unit of {} closer to the rail than in the baseline run\n",
                rows.len()
            ));
        } else {
            s.push_str(&format!(
                "baseline: closer to the rail than in the baseline run: {}\n",
                worse.join(", ")
            ));
        }
    }
    for (end, run, c) in contacts(r) {
        s.push_str(&format!(
            "contact predicted: {end} at {run}: {} events, {:.2} s, peak {:.2} kN\n",
            c.contact_events,
            c.contact_s,
            c.peak_contact_n / 1e3
        ));
    }
    s
}
