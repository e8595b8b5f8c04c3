//! The report's content, once, as blocks that the Markdown and HTML writers render: both
//! carry the same numbers by construction.

use super::RunFacts;
use crate::compare::{Comparison, UnitReport};
use crate::metrics::Scores;

#[derive(Clone)]
pub enum Block {
    Heading(u8, String),
    Para(String),
    /// Items of a bullet list.
    List(Vec<String>),
    Table(Vec<String>, Vec<Vec<String>>),
    /// Plot key (see `report::write`) and caption.
    Image(String, String),
    /// Where an interactive figure (`interactive::Figure` key) is drawn; HTML only.
    Interactive(String),
}

fn f(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

fn run_scores<'a>(u: &'a UnitReport, signal: &str, window: &str) -> Option<&'a Scores> {
    u.signals.get(signal).and_then(|s| s.windows.get(window))
}

fn iso_cell(s: Option<&Scores>) -> String {
    match s.and_then(|s| s.iso) {
        Some(i) => format!("{:.3} {}", i.overall, i.grade.as_str()),
        None => "–".into(),
    }
}

/// A signal's noise level or misfit over it, "–" where not estimated.
fn noise_cell(
    u: &crate::compare::UnitReport,
    signal: &str,
    pick: impl Fn(&crate::compare::SignalReport) -> Option<f64>,
    digits: usize,
) -> String {
    u.signals
        .get(signal)
        .and_then(pick)
        .map_or("–".into(), |v| f(v, digits))
}

fn fit_cell(s: Option<&Scores>) -> String {
    s.map_or("–".into(), |s| f(s.error.nrmse_fit_pct, 1))
}

/// The table of all units: what a test engineer reads first after the verdict.
pub fn unit_rows(c: &Comparison) -> (Vec<String>, Vec<Vec<String>>) {
    let head = [
        "unit",
        "offset mm",
        "±",
        "l/r split",
        "lag s",
        "gap fit %",
        "gap ISO",
        "gap RMSE mm",
        "gap noise mm",
        "gap misfit ×noise",
        "current fit %",
        "current ISO",
        "current RMSE A",
        "current noise A",
        "current misfit ×noise",
        "min gap meas / model mm",
        "verdict",
    ]
    .map(String::from)
    .to_vec();
    let rows = c
        .units
        .iter()
        .map(|u| {
            let g = run_scores(u, "gap_mm", "run");
            let i = run_scores(u, "current_a", "run");
            vec![
                u.unit.clone(),
                u.offset
                    .as_ref()
                    .map_or("–".into(), |o| format!("{:+.3}", o.offset_mm)),
                u.offset.as_ref().map_or("–".into(), |o| f(o.sigma_mm, 3)),
                u.offset.as_ref().map_or("–".into(), |o| {
                    if o.separated { "separated" } else { "sum only" }.into()
                }),
                u.lag_s.map_or("–".into(), |l| {
                    let sigma = u
                        .lag_sigma_s
                        .map_or(String::new(), |s| format!(" ± {s:.3}"));
                    let flag = if u.lag_differs { " ≠ run" } else { "" };
                    format!("{l:+.3}{sigma}{flag}")
                }),
                fit_cell(g),
                iso_cell(g),
                g.map_or("–".into(), |s| f(s.error.rmse, 3)),
                noise_cell(u, "gap_mm", |s| s.noise, 3),
                noise_cell(u, "gap_mm", |s| s.misfit_over_noise, 2),
                fit_cell(i),
                iso_cell(i),
                i.map_or("–".into(), |s| f(s.error.rmse, 3)),
                noise_cell(u, "current_a", |s| s.noise, 3),
                noise_cell(u, "current_a", |s| s.misfit_over_noise, 2),
                format!(
                    "{} / {}",
                    f(u.min_gap_measured_mm, 2),
                    f(u.min_gap_model_mm, 2)
                ),
                if u.pass {
                    "pass".into()
                } else {
                    format!("FAIL: {}", u.failures.join("; "))
                },
            ]
        })
        .collect();
    (head, rows)
}

fn mean_over_units(
    c: &Comparison,
    signal: &str,
    window: &str,
    pick: impl Fn(&Scores) -> Option<f64>,
) -> f64 {
    let v: Vec<f64> = c
        .units
        .iter()
        .filter_map(|u| run_scores(u, signal, window).and_then(&pick))
        .filter(|v| v.is_finite())
        .collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

pub fn build(c: &Comparison, facts: &RunFacts, plots: &[(String, String)]) -> Vec<Block> {
    use Block::*;
    let mut b = Vec::new();
    b.push(Heading(1, "Guidance model validation".into()));
    b.push(Heading(
        2,
        format!("Verdict: {}", if c.verdict.pass { "PASS" } else { "FAIL" }),
    ));
    let mut v = vec![format!(
        "{} units passed, {} failed, {} skipped",
        c.verdict.units_passed, c.verdict.units_failed, c.verdict.units_skipped
    )];
    v.extend(c.verdict.reasons.iter().cloned());
    b.push(List(v));

    b.push(Heading(2, "Run".into()));
    let mut facts_list = vec![
        format!("measured run: `{}`", facts.measured_dir),
        format!(
            "simulated run: `{}` (vehicle {}{}, line {})",
            facts.simulated_dir,
            facts.vehicle,
            facts
                .vehicle_sha256
                .as_ref()
                .map_or(String::new(), |h| format!(", file sha256 `{h}`")),
            facts.line.as_deref().unwrap_or("?")
        ),
    ];
    if let (Some(l), Some(h)) = (&facts.source_log, &facts.source_sha256) {
        facts_list.push(format!("source log: `{l}`, sha256 `{h}`"));
    }
    facts_list.push(format!(
        "duration {:.1} s, distance {:.1} m, speed {:.1}–{:.1} km/h",
        facts.duration_s, facts.distance_m, facts.speed_min_kmh, facts.speed_max_kmh
    ));
    if !facts.counts.is_empty() {
        let g = |k: &str| facts.counts.get(k).copied().unwrap_or(0);
        facts_list.push(format!(
            "{} frames ({} decoded, {} undecoded), {} rejected lines, {} lost frames (rolling counters), {} timestamps backwards",
            g("frames"), g("decoded_frames"), g("undecoded_frames"), g("rejected"), g("lost_frames"), g("timestamps_backwards")
        ));
    }
    b.push(List(facts_list));
    let img = |key: &str| plots.iter().find(|(k, _)| k == key);
    if let Some((k, cap)) = img("speed") {
        b.push(Image(k.clone(), cap.clone()));
    }

    b.push(Heading(2, "Units".into()));
    b.push(Para(format!(
        "Scores over the whole run: gaps offset-corrected against the calibrated model, currents against the calibrated model. \
         Fit % is MATLAB's NRMSE fit, 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖); ISO is the ISO/TS 18571 rating R with its grade. \
         Lag: each unit's own best lag ± one sigma; the run applies one lag to all units, {:+.3} ± {:.3} s; \
         \"≠ run\" marks a unit whose own lag differs from it by more than four sigmas ({} of {}).",
        c.lag.lag_s,
        c.lag.sigma_s,
        c.units.iter().filter(|u| u.lag_differs).count(),
        c.units.len()
    )));
    let (h, rows) = unit_rows(c);
    b.push(Table(h, rows));

    b.push(Heading(
        2,
        "Measured and model, unit by unit (fig. 21–24)".into(),
    ));
    b.push(Interactive("units".into()));
    for (k, cap) in plots
        .iter()
        .filter(|(k, _)| k != "speed" && k != "all-units")
    {
        b.push(Image(k.clone(), cap.clone()));
    }
    if let Some((k, cap)) = img("all-units") {
        b.push(Heading(2, "The model, every unit (fig. 18)".into()));
        b.push(Image(k.clone(), cap.clone()));
    }

    b.push(Heading(2, "Alignment".into()));
    b.push(List(vec![
        "Both runs are put on the measured timestamps through the distance each run's speed integrates to, then shifted by one residual lag.".into(),
        format!(
            "Lag {:+.3} ± {:.3} s (searched ±{} s in {} s steps, refined by a parabola): mean robust misfit {:.3} per sample (noise units), {:.3} at zero lag; its sigma scaled by the misfit ratio {:.2}.",
            c.lag.lag_s, c.lag.sigma_s, c.lag.window_s, c.lag.step_s, c.lag.misfit, c.lag.misfit_at_zero, c.lag.misfit_ratio
        ),
    ]));

    b.push(Heading(2, "Calibration".into()));
    {
        let cal = &c.calibration;
        let mut l = Vec::new();
        for p in &cal.parameters {
            l.push(format!(
                "`{}` = {:.4} ± {:.4} (from {:.4}, prior ± {}{}; the held-out part alone says {})",
                p.name,
                p.value,
                p.sigma,
                p.initial,
                p.prior_sigma.map_or("none (flat)".into(), |s| format!("{s:.4}")),
                if p.identified {
                    String::new()
                } else {
                    "; **not identified by this run**: the posterior sigma is not clearly below the prior's, the value stays near the prior".into()
                },
                p.held_out_value
                    .map_or("nothing: too few samples".into(), |v| format!("{v:.4}"))
            ));
        }
        if cal.parameters.is_empty() {
            l.push(
                "No model parameter calibrated (`--no-calibrate`); the sensor offsets were fitted."
                    .into(),
            );
        }
        l.push(format!(
            "Fitted jointly with {} sensor-pair offsets (common part and difference each), each named parameter with its vehicle file's prior (MAP, Levenberg-Marquardt): {} simulations, {} iterations, {} Jacobian{}, {}; robust cost {:.1} → {:.1} over {} residuals (each in noise units), prior term {:.2}.",
            cal.pairs.len(),
            cal.simulations,
            cal.iterations,
            cal.jacobians,
            if cal.jacobians == 1 { "" } else { "s" },
            if cal.converged { "converged" } else { "NOT converged" },
            cal.cost_initial,
            cal.cost_final,
            cal.residuals,
            cal.prior_cost
        ));
        l.push(format!(
            "Fitted on the {}; scored on the {}.",
            c.fit_window, c.score_window
        ));
        b.push(List(l));
    }
    if let Some(sel) = &c.selection {
        b.push(Heading(
            2,
            "Automatic selection (`--calibrate auto`)".into(),
        ));
        b.push(Para(format!(
            "From {}, the diagnosis ranked the other parameters; each was added in turn and every unknown re-fitted: {}. At most {} parameters are added. Chosen: {}. MAP cost after each step: {}. {} simulations.",
            sel.base.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", "),
            sel.rule,
            sel.max_parameters,
            if sel.chosen.is_empty() { "none".to_string() } else { sel.chosen.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ") },
            sel.costs.iter().map(|x| format!("{x:.1}")).collect::<Vec<_>>().join(" → "),
            sel.simulations
        )));
        let rows = sel
            .steps
            .iter()
            .map(|st| {
                vec![
                    format!("`{}`", st.parameter),
                    format!("{:.1} %", 100.0 * st.forecast_reduction),
                    st.joint_forecast.map_or("–".into(), |x| format!("{x:.1}")),
                    format!("{:.1}", st.cost_before),
                    st.cost_after
                        .map_or("not fitted".into(), |x| format!("{x:.1}")),
                    format!("{:.1}", st.threshold),
                    match (st.value, st.sigma) {
                        (Some(v), Some(sg)) => format!("{v:.5e} ± {sg:.3e}"),
                        (Some(v), None) => format!("{v:.5e}"),
                        _ => "–".into(),
                    },
                    st.prior_sigma.map_or("–".into(), |x| format!("{x:.3e}")),
                    if st.accepted {
                        "kept"
                    } else if st.ended_short {
                        "not kept (its fit fell short of what it needs)"
                    } else {
                        "not kept"
                    }
                    .into(),
                ]
            })
            .collect();
        b.push(Table(
            [
                "candidate",
                "diagnosis forecast",
                "forecast beside the chosen",
                "cost before",
                "cost after",
                "reduction needed",
                "value ± sigma",
                "prior sigma",
                "",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        ));
    }
    match &c.diagnosis {
        Some(d) => {
            b.push(Heading(
                2,
                "Diagnosis: where the model could still move".into(),
            ));
            b.push(Para(format!(
                "Each uncalibrated parameter of the vehicle file stepped once from the calibrated model ({} simulations): \
                 the robust cost a one-parameter fit (one Gauss-Newton step) would remove, as a share of the calibrated cost {:.1}, \
                 and the value it would set. Local and one at a time: a lead for `--calibrate NAME`, not a result.",
                d.simulations, d.cost
            )));
            let rows = d
                .parameters
                .iter()
                .take(12)
                .map(|p| {
                    vec![
                        format!("`{}`", p.parameter),
                        format!("{:.4e}", p.value),
                        format!("{:.4e}", p.suggested),
                        p.unit.clone(),
                        format!("{:.1} %", 100.0 * p.cost_reduction),
                    ]
                })
                .collect();
            b.push(Table(
                [
                    "parameter",
                    "value",
                    "one-parameter fit",
                    "unit",
                    "cost removed",
                ]
                .map(String::from)
                .to_vec(),
                rows,
            ));
            let idle: Vec<String> = d
                .parameters
                .iter()
                .filter_map(|p| {
                    let why = p.not_exercised.as_ref()?;
                    Some(format!("`{}` ({why})", p.parameter))
                })
                .collect();
            if !idle.is_empty() {
                b.push(Para(format!(
                    "Not simulated, as this run never reaches where they act (a step of them changes nothing): {}.",
                    idle.join(", ")
                )));
            }
        }
        None => {
            let worst = c
                .units
                .iter()
                .flat_map(|u| u.signals.iter().filter(|(k, _)| !k.ends_with("_raw")))
                .filter_map(|(_, s)| s.misfit_over_noise)
                .fold(0.0, f64::max);
            if worst > 2.0 {
                b.push(Para(format!(
                    "The calibrated model misses by up to {worst:.1}x the noise: `--diagnose` ranks the uncalibrated parameters by how much of that they could explain."
                )));
            }
        }
    }
    let row = |name: &str, signal: &str| {
        let mut r = vec![name.to_string()];
        for w in ["fit", "held_out", "run"] {
            r.push(f(
                mean_over_units(c, signal, w, |s| Some(s.error.nrmse_fit_pct)),
                1,
            ));
            r.push(f(
                mean_over_units(c, signal, w, |s| s.iso.map(|i| i.overall)),
                3,
            ));
        }
        r
    };
    b.push(Para("Mean over units, fit part against held-out part (a held-out score far below the fit part's would mean the calibration fits noise):".into()));
    b.push(Table(
        [
            "signal",
            "fit-part fit %",
            "fit-part ISO",
            "held-out fit %",
            "held-out ISO",
            "run fit %",
            "run ISO",
        ]
        .map(String::from)
        .to_vec(),
        vec![
            row("gap, corrected", "gap_mm"),
            row("gap, raw", "gap_mm_raw"),
            row("current, calibrated", "current_a"),
            row("current, as simulated", "current_a_raw"),
        ],
    ));

    b.push(Heading(2, "Event windows".into()));
    b.push(Para(format!(
        "ISO R per curved segment each unit passes ({}), gap corrected / current calibrated.",
        c.event_windows
            .iter()
            .map(|w| format!("{} {} {:.0}–{:.0} m", w.name, w.kind, w.s0_m, w.s1_m))
            .collect::<Vec<_>>()
            .join(", ")
    )));
    let mut head = vec!["unit".to_string()];
    for w in &c.event_windows {
        head.push(format!("{} gap", w.name));
        head.push(format!("{} current", w.name));
    }
    let rows = c
        .units
        .iter()
        .map(|u| {
            let mut r = vec![u.unit.clone()];
            for w in &c.event_windows {
                r.push(iso_cell(run_scores(u, "gap_mm", &w.name)));
                r.push(iso_cell(run_scores(u, "current_a", &w.name)));
            }
            r
        })
        .collect();
    b.push(Table(head, rows));

    b.push(Heading(2, "Deviations the paper names (section VI)".into()));
    let mut dev = Vec::new();
    let sig: Vec<String> = c
        .offsets
        .iter()
        .filter(|o| o.offset_mm.abs() >= 0.1 && o.offset_mm.abs() > 3.0 * o.sigma_mm)
        .map(|o| format!("{} {:+.2} mm", o.unit, o.offset_mm))
        .collect();
    dev.push(format!(
        "Gap-sensor installation offsets: {} of {} sensors off by ≥ 0.1 mm{}{}.",
        sig.len(),
        c.offsets.len(),
        if sig.is_empty() { "" } else { ": " },
        sig.join(", ")
    ));
    let unsplit: Vec<&str> = c
        .offsets
        .iter()
        .filter(|o| !o.separated)
        .map(|o| o.unit.as_str())
        .collect();
    if !unsplit.is_empty() {
        dev.push(format!(
            "Left and right offsets could not be separated from a true lateral shift for {}: the gaps fix only each pair's sum (the controller balances the two readings), and the currents on straight track did not pin the split; each is given half the sum.",
            unsplit.join(", ")
        ));
    }
    let cal = |name: &str| c.calibration.parameters.iter().find(|p| p.name == name);
    dev.push(match cal("load_split") {
        Some(p) => format!(
            "Uneven head/tail load: load_split {:+.4} ± {:.4} (front pendulums carry {:.1} % of nominal, back {:.1} %).",
            p.value, p.sigma, 100.0 * (1.0 + p.value), 100.0 * (1.0 - p.value)
        ),
        None => "Uneven head/tail load: not calibrated (add `--calibrate load_split`).".into(),
    });
    dev.push(match cal("eddy_brake_yaw_nm_m") {
        Some(p) => format!("Eddy-current brake yaw torque: {:.1} ± {:.1} N·m·m.", p.value, p.sigma),
        None => "Eddy-current brake: not calibrated (add `--calibrate eddy_brake_yaw_nm_m` to estimate its yaw torque).".into(),
    });
    b.push(List(dev));

    if !c.skipped.is_empty() || !c.dropped_samples.is_empty() {
        b.push(Heading(2, "Skipped".into()));
        let mut l: Vec<String> = c
            .skipped
            .iter()
            .map(|s| format!("unit {}: {}", s.unit, s.reason))
            .collect();
        l.extend(
            c.dropped_samples
                .iter()
                .map(|(k, n)| format!("{k}: {n} samples without a finite time or value left out")),
        );
        b.push(List(l));
    }
    b
}
