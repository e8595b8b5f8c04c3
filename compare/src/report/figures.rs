//! The interactive figures of the validation and risk reports, built from what the PNGs are
//! drawn from (see `interactive` for the page side).

use super::interactive::{
    common_grid, envelope_indices, Figure, FigureKind, Marker, Panel, Series, Span, XMode, BUCKETS,
};
use crate::align::Paired;
use crate::compare::Comparison;
use crate::risk::Risk;
use crate::run_data::RunData;
use std::collections::BTreeMap;

const MEASURED: &str = "#c81e1e";
const MODEL: &str = "#143cb4";

fn at2(t: f64, d: f64) -> BTreeMap<String, f64> {
    BTreeMap::from([("t".to_string(), t), ("d".to_string(), d)])
}

/// Arc position of the vehicle's front at measured time `t` (m).
fn front_s(measured: &RunData, start_s_m: f64, t: f64) -> f64 {
    start_s_m + measured.distance_m.at(t).unwrap_or(f64::NAN)
}

/// Where a point `x` m ahead of the front (a unit; 0: the front) enters each segment, on time
/// (plus `lag_s`, the units' clock) and on the front's arc position; the segment the run
/// starts on is marked at the run's start.
fn segment_markers(
    measured: &RunData,
    place: &crate::compare::LinePlacement,
    x: f64,
    lag_s: f64,
) -> Vec<Marker> {
    let to_go = |s0: f64| s0 - place.start_s_m - x;
    let t_first = measured.distance_m.t_first();
    place
        .segments
        .iter()
        .enumerate()
        .filter_map(|(k, (name, s0))| {
            let next_ahead = place.segments.get(k + 1).is_none_or(|n| to_go(n.1) > 0.0);
            let t = if to_go(*s0) <= 0.0 && next_ahead {
                t_first
            } else {
                measured.distance_m.first_time_at(to_go(*s0))? + lag_s
            };
            // On distance through the same map as the traces (time on the units' clock to the
            // front's arc position), so a marker sits where its unit's samples are drawn.
            let d = front_s(
                measured,
                place.start_s_m,
                t.clamp(t_first, measured.distance_m.t_last()),
            );
            Some(Marker {
                label: name.clone(),
                at: at2(t, d),
            })
        })
        .collect()
}

/// A panel of one paired signal, decimated, on time and distance.
fn paired_panel(fig: &mut Figure, title: String, y_label: &str, p: &Paired) -> Panel {
    let keep = envelope_indices(&p.t_s, &[&p.measured, &p.simulated], BUCKETS);
    let xt = fig.array(keep.iter().map(|&i| p.t_s[i]));
    let meas = fig.array(keep.iter().map(|&i| p.measured[i]));
    let model = fig.array(keep.iter().map(|&i| p.simulated[i]));
    Panel {
        title,
        y_label: y_label.into(),
        // distance: from the figure's time-to-distance map (`x_derived`)
        x: BTreeMap::from([("t".to_string(), xt)]),
        series: vec![
            Series {
                label: "measured".into(),
                color: MEASURED.into(),
                data: meas,
                sigma: None,
                points: false,
            },
            Series {
                label: "model".into(),
                color: MODEL.into(),
                data: model,
                sigma: None,
                points: false,
            },
        ],
        ..Panel::default()
    }
}

/// Every unit's gap and current, measured (offset-corrected) and calibrated model, under one
/// zoom and cursor, with the speed on top; segment starts and the fit window marked.
pub fn validate_units(c: &Comparison, measured: &RunData) -> Figure {
    let mut fig = Figure::new(
        "units",
        "Measured and model, every unit: drag to zoom, all panels follow",
        FigureKind::Series,
        vec![
            XMode::new("t", "run time (s)"),
            XMode::new("d", "front's arc position on the line (m)"),
        ],
    );
    let place = &c.placement;
    let v = &measured.speed_mps;
    let keep = envelope_indices(&v.t_s, &[&v.value], BUCKETS);
    let t: Vec<f64> = keep.iter().map(|&i| v.t_s[i]).collect();
    let d: Vec<f64> = t
        .iter()
        .map(|&t| front_s(measured, place.start_s_m, t))
        .collect();
    let (xt, xd) = (fig.array(t), fig.array(d));
    // Every panel's distance from its time, through the front's arc position at the speed's
    // samples (smooth: linear interpolation between them is within centimetres).
    fig.x_derived.insert("d".into(), ("t".into(), xt, xd));
    let kmh = fig.array(keep.iter().map(|&i| v.value[i] * 3.6));
    let front_markers = segment_markers(measured, place, 0.0, 0.0);
    fig.panels.push(Panel {
        title: "speed (front at each segment's start)".into(),
        y_label: "km/h".into(),
        x: BTreeMap::from([("t".to_string(), xt)]),
        series: vec![Series {
            label: "measured speed".into(),
            color: "#333".into(),
            data: kmh,
            sigma: None,
            points: false,
        }],
        markers: front_markers,
        ..Panel::default()
    });
    for u in &c.units {
        let Some(s) = c.series.get(&u.unit) else {
            continue;
        };
        let x = place.unit_x_m.get(&u.unit).copied().unwrap_or(0.0);
        let markers = segment_markers(measured, place, x, c.lag.lag_s);
        let spans: Vec<Span> = u
            .windows
            .iter()
            .filter(|w| w.name == "fit")
            .map(|w| Span {
                label: "fit window".into(),
                from: at2(w.t0_s, front_s(measured, place.start_s_m, w.t0_s)),
                to: at2(w.t1_s, front_s(measured, place.start_s_m, w.t1_s)),
            })
            .collect();
        let verdict = if u.pass { "pass" } else { "FAIL" };
        for (signal, unit_label, p) in [("gap", "mm", &s.gap), ("current", "A", &s.current)] {
            let mut panel = paired_panel(
                &mut fig,
                format!("{} {signal} ({verdict})", u.unit),
                unit_label,
                p,
            );
            panel.markers = markers.clone();
            panel.spans = spans.clone();
            fig.panels.push(panel);
        }
    }
    fig
}

/// The risk report's figures: each end's gap along the line per speed, each end's margin
/// against speed (fig. 19), and the line in plan with the closest ends.
pub fn risk(r: &Risk) -> Vec<Figure> {
    let mut out = Vec::new();
    let clearance = r.options.clearance_mm;
    let mut order: Vec<usize> = (0..r.ends.len()).collect();
    order.sort_by(|a, b| r.ends[*a].margin_mm.total_cmp(&r.ends[*b].margin_mm));

    // Margin against speed: the run (inferred, at the speed where each end came closest) and
    // the planned speeds; measured sensor minima beside them.
    let mut margin = Figure::new(
        "margin-speed",
        "Margin of each magnet end against speed (fig. 19): click a legend entry to hide it",
        FigureKind::Series,
        vec![XMode::new("v", "speed (km/h)")],
    );
    let mut speeds: Vec<f64> = r.options.speeds_kmh.clone();
    speeds.extend(r.ends.iter().map(|e| e.inferred.speed_kmh));
    speeds.extend(r.units.iter().map(|u| u.at_speed_kmh));
    speeds.retain(|v| v.is_finite());
    speeds.sort_by(f64::total_cmp);
    speeds.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let slot = |v: f64| speeds.iter().position(|s| (s - v).abs() < 1e-9);
    let xv = margin.array(speeds.iter().copied());
    let mut series = Vec::new();
    for (rank, &k) in order.iter().enumerate() {
        let e = &r.ends[k];
        let mut y = vec![f64::NAN; speeds.len()];
        if let Some(i) = slot(e.inferred.speed_kmh) {
            y[i] = e.inferred.gap_mm - clearance;
        }
        for (v, c) in &e.predicted {
            if let Some(i) = slot(*v) {
                y[i] = c.gap_mm - clearance;
            }
        }
        let hue = 360.0 * rank as f64 / order.len().max(1) as f64;
        series.push(Series {
            label: format!("{} {} ({})", e.magnet, e.end, e.status.as_str()),
            color: format!("hsl({hue:.0},70%,40%)"),
            data: margin.array(y),
            sigma: None,
            points: true,
        });
    }
    let mut sensed = vec![f64::NAN; speeds.len()];
    for u in &r.units {
        if let Some(i) = slot(u.at_speed_kmh) {
            let m = u.min_gap_mm - clearance;
            if !(sensed[i] <= m) {
                sensed[i] = m;
            }
        }
    }
    series.push(Series {
        label: "measured: least sensor margin".into(),
        color: "#000".into(),
        data: margin.array(sensed),
        sigma: None,
        points: true,
    });
    margin.panels.push(Panel {
        title: "end gap − clearance".into(),
        y_label: "margin (mm)".into(),
        x: BTreeMap::from([("v".to_string(), xv)]),
        series,
        y_refs: vec![
            ("clearance (margin 0)".into(), 0.0),
            ("rail contact (gap 0)".into(), -clearance),
        ],
        ..Panel::default()
    });
    out.push(margin);

    // Gap along the line per end, closest ends first, on one zoom.
    let mut along = Figure::new(
        "ends-along-line",
        "End gap along the line, closest ends first, per speed",
        FigureKind::Series,
        vec![XMode::new("s", "arc position of the end (m)")],
    );
    for &k in order.iter().take(6) {
        let e = &r.ends[k];
        let curves: Vec<&[(f64, f64)]> = r.curves.iter().map(|c| c.points[k].as_slice()).collect();
        let (x, ys) = common_grid(&curves, BUCKETS);
        let xs = along.array(x);
        let n = r.curves.len().max(1);
        let series = r
            .curves
            .iter()
            .zip(ys)
            .enumerate()
            .map(|(j, (c, y))| Series {
                label: c.label.clone(),
                color: if j == 0 {
                    "#000".into()
                } else {
                    format!("hsl({:.0},80%,45%)", 223.0 * (1.0 - j as f64 / n as f64))
                },
                data: along.array(y),
                sigma: None,
                points: false,
            })
            .collect();
        along.panels.push(Panel {
            title: format!("{} {} end ({})", e.magnet, e.end, e.status.as_str()),
            y_label: "end gap (mm)".into(),
            x: BTreeMap::from([("s".to_string(), xs)]),
            series,
            y_refs: vec![("clearance".into(), clearance)],
            ..Panel::default()
        });
    }
    along.replaces = vec!["closest-ends".into()];
    out.push(along);

    if r.plan.len() >= 2 {
        let mut plan = Figure::new(
            "plan",
            "The line in plan, with where each of the closest ends came closest",
            FigureKind::Plan,
            vec![XMode::new("x", "x (m)")],
        );
        let x = plan.array(r.plan.iter().map(|p| p.1));
        let y = plan.array(r.plan.iter().map(|p| p.2));
        let place = |s: f64| {
            let k = r.plan.partition_point(|p| p.0 < s).min(r.plan.len() - 1);
            (r.plan[k].1, r.plan[k].2)
        };
        let markers = order
            .iter()
            .take(4)
            .map(|&k| {
                let e = &r.ends[k];
                let (px, py) = place(e.inferred.s_m);
                Marker {
                    label: format!(
                        "{} {}: {:.2} mm at {:.0} m ({})",
                        e.magnet,
                        e.end,
                        e.inferred.gap_mm,
                        e.inferred.s_m,
                        e.status.as_str()
                    ),
                    at: BTreeMap::from([("x".to_string(), px), ("y".to_string(), py)]),
                }
            })
            .collect();
        plan.panels.push(Panel {
            title: "plan view".into(),
            y_label: "y (m)".into(),
            x: BTreeMap::from([("x".to_string(), x)]),
            series: vec![Series {
                label: "line".into(),
                color: "#333".into(),
                data: y,
                sigma: None,
                points: false,
            }],
            markers,
            ..Panel::default()
        });
        out.push(plan);
    }
    out
}
