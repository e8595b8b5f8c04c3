//! The closest approach of each magnet end over a simulated run, and the speed at which the
//! closest comes within the clearance.

use super::Closest;
use guidance_model::{SimResult, Vehicle};

pub(super) fn end_x_m(v: &Vehicle) -> Vec<[f64; 2]> {
    v.magnets
        .iter()
        .map(|m| {
            let x = v.frame_x_m[v.bodies[m.body].frame];
            let h = v.params.magnet_length_m / 2.0;
            [x + h, x - h]
        })
        .collect()
}

pub(super) fn closest_points(
    v: &Vehicle,
    r: &SimResult,
) -> (Vec<[Closest; 2]>, Vec<Vec<(f64, f64)>>) {
    let xs = end_x_m(v);
    let none = Closest {
        gap_mm: f64::INFINITY,
        s_m: f64::NAN,
        speed_kmh: f64::NAN,
        t_s: f64::NAN,
        contact_events: 0,
        contact_s: 0.0,
        peak_contact_n: 0.0,
    };
    let mut best = vec![[none; 2]; v.magnets.len()];
    let mut curves = vec![Vec::new(); 2 * v.magnets.len()];
    let mut tally = guidance_model::ContactTally::new(v);
    for (k, s) in r.samples.iter().enumerate() {
        tally.push(s);
        for (m, e) in s.obs.edge_gap_m.iter().enumerate() {
            for end in 0..2 {
                let g = e[end] * 1e3;
                let pos = s.obs.s_front_m + xs[m][end];
                if k % 5 == 0 {
                    curves[2 * m + end].push((pos, g));
                }
                if g < best[m][end].gap_mm {
                    best[m][end] = Closest {
                        gap_mm: g,
                        s_m: pos,
                        speed_kmh: s.obs.speed_mps * 3.6,
                        t_s: s.t_s,
                        ..none
                    };
                }
            }
        }
    }
    for (m, ends) in best.iter_mut().enumerate() {
        for (k, b) in ends.iter_mut().enumerate() {
            let c = tally.end(m, k);
            (b.contact_events, b.contact_s, b.peak_contact_n) = (c.events, c.time_s, c.peak_n);
        }
    }
    (best, curves)
}

/// How the speed at which an end reaches the clearance was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ClearanceSpeedMethod {
    /// Between two planned speeds.
    Interpolated,
    /// Beyond the fastest planned speed, along the last two (at most twice that speed).
    Extrapolated,
    /// Already at the slowest planned speed: the speed is an upper bound.
    AtOrBelowLowest,
}

/// Where the end's gap falls to the clearance, from the planned speeds' closest gaps.
pub(super) fn speed_at_clearance(
    points: &[(f64, f64)],
    clearance: f64,
) -> (Option<f64>, Option<ClearanceSpeedMethod>) {
    let mut p = points.to_vec();
    p.sort_by(|a, b| a.0.total_cmp(&b.0));
    if p.is_empty() {
        return (None, None);
    }
    if p[0].1 <= clearance {
        return (Some(p[0].0), Some(ClearanceSpeedMethod::AtOrBelowLowest));
    }
    for w in p.windows(2) {
        let ((v0, g0), (v1, g1)) = (w[0], w[1]);
        if g1 <= clearance {
            return (
                Some(v0 + (clearance - g0) * (v1 - v0) / (g1 - g0)),
                Some(ClearanceSpeedMethod::Interpolated),
            );
        }
    }
    if p.len() >= 2 {
        let ((v0, g0), (v1, g1)) = (p[p.len() - 2], p[p.len() - 1]);
        let slope = (g1 - g0) / (v1 - v0);
        let v = v1 + (clearance - g1) / slope;
        // A straight line carried past twice the fastest planned speed says nothing.
        if slope < 0.0 && v <= 2.0 * v1 {
            return (Some(v), Some(ClearanceSpeedMethod::Extrapolated));
        }
    }
    (None, None)
}
