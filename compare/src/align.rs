//! Putting a simulated run onto a measured run's timestamps: first in distance (each run's
//! integrated speed, so runs with different timing meet at the same place on the line), then by
//! a residual lag between the units' signals and the speed, found by cross-correlation.
//!
//! Both runs describe the same vehicle, so a unit at x_k behind the front sees the track at
//! s + x_k in both: aligning the front's distance aligns every unit.

use crate::run_data::{RunData, UnitTraces};
use crate::trace::Trace;
use serde::Serialize;
use std::collections::BTreeMap;

/// Measured time to simulated time through the distance travelled.
pub struct TimeMap<'a> {
    measured_distance: &'a Trace,
    simulated_distance: &'a Trace,
    /// Units' signals are this late against the speed (s).
    pub lag_s: f64,
}

impl<'a> TimeMap<'a> {
    pub fn new(measured: &'a RunData, simulated: &'a RunData, lag_s: f64) -> Self {
        TimeMap {
            measured_distance: &measured.distance_m,
            simulated_distance: &simulated.distance_m,
            lag_s,
        }
    }

    /// The simulated instant a unit sample stamped `t_meas` shows; `None` off either run.
    /// Moving, the instant the model reaches the same distance; standing, the time since the
    /// vehicle stopped carries on (the controllers keep settling while the train stands).
    pub fn sim_time(&self, t_meas: f64) -> Option<f64> {
        let t = t_meas - self.lag_s;
        let d = self.measured_distance.at(t)?;
        let arrived_measured = self.measured_distance.first_time_at(d)?;
        let arrived_model = self.simulated_distance.first_time_at(d)?;
        Some(arrived_model + (t - arrived_measured))
    }

    /// The measured run's distance at `t_meas`, lag removed.
    pub fn distance_m(&self, t_meas: f64) -> Option<f64> {
        self.measured_distance.at(t_meas - self.lag_s)
    }
}

/// Measured samples of one signal with the simulated value that belongs to each.
#[derive(Clone, Debug, Default)]
pub struct Paired {
    pub t_s: Vec<f64>,
    pub measured: Vec<f64>,
    pub simulated: Vec<f64>,
}

impl Paired {
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// The samples not flagged in `drop`.
    pub fn without(&self, drop: &[bool]) -> Paired {
        let keep = |v: &[f64]| -> Vec<f64> {
            v.iter()
                .zip(drop)
                .filter(|(_, d)| !**d)
                .map(|(x, _)| *x)
                .collect()
        };
        Paired {
            t_s: keep(&self.t_s),
            measured: keep(&self.measured),
            simulated: keep(&self.simulated),
        }
    }

    /// measured - simulated, sample by sample.
    pub fn residuals(&self) -> Vec<f64> {
        self.measured
            .iter()
            .zip(&self.simulated)
            .map(|(a, b)| a - b)
            .collect()
    }
}

/// Pairs every measured sample that falls inside the simulated run.
pub fn pair(measured: &Trace, simulated: &Trace, map: &TimeMap) -> Paired {
    let mut p = Paired::default();
    for (t, m) in measured.t_s.iter().zip(&measured.value) {
        if let Some(s) = map.sim_time(*t).and_then(|ts| simulated.at(ts)) {
            p.t_s.push(*t);
            p.measured.push(*m);
            p.simulated.push(s);
        }
    }
    p
}

#[derive(Clone, Debug, Serialize)]
pub struct LagEstimate {
    /// Units' signals late against the speed (s), applied to every unit.
    pub lag_s: f64,
    /// Mean robust misfit per sample (in noise units, Huber loss) at that lag and at zero.
    pub misfit: f64,
    pub misfit_at_zero: f64,
    /// The window searched, ± s, and its step.
    pub window_s: f64,
    pub step_s: f64,
    /// Each unit's own best lag: a spread far beyond the step says the lag is not one bus delay.
    pub per_unit_s: BTreeMap<String, f64>,
    /// Each unit's lag uncertainty (1 sigma, s), and the run's: from the curvature of the
    /// robust misfit (in noise units it is a negative log-likelihood), widened by the
    /// residuals' lag-1 autocorrelation (correlated samples carry less information).
    pub per_unit_sigma_s: BTreeMap<String, f64>,
    pub sigma_s: f64,
    /// The factor `sigma_s` was scaled by for the calibrated model's misfit (1: none; set by
    /// the pipeline on the final lag).
    pub misfit_ratio: f64,
    /// Whether the currents counted (the final estimate, against the calibrated model) or
    /// the gaps alone.
    pub with_current: bool,
}

/// Robust misfit of one unit at one lag: residuals less their mean, in units of the noise
/// scale found at zero lag, under Huber's loss (CAN spikes count linearly, not squared).
fn unit_misfit(
    m: &UnitTraces,
    s: &UnitTraces,
    map: &TimeMap,
    scales: &[f64; 2],
    with_current: bool,
) -> Option<(f64, usize)> {
    let mut cost = 0.0;
    let mut n = 0;
    for (k, (mt, st)) in [(&m.gap_mm, &s.gap_mm), (&m.current_a, &s.current_a)]
        .into_iter()
        .enumerate()
    {
        if k == 1 && !with_current {
            continue;
        }
        let p = pair(mt, st, map);
        if p.len() < 3 || !(scales[k] > 0.0) {
            continue;
        }
        let r = p.residuals();
        let mean = r.iter().sum::<f64>() / r.len() as f64;
        for v in r {
            let z = ((v - mean) / scales[k]).abs();
            cost += if z <= 3.0 { 0.5 * z * z } else { 3.0 * z - 4.5 };
        }
        n += p.len();
    }
    (n > 0).then_some((cost, n))
}

/// Lag-1 autocorrelation of a unit's residuals (less their mean) at one lag, over its gap
/// and, where counted, current series.
fn residual_rho(m: &UnitTraces, s: &UnitTraces, map: &TimeMap, with_current: bool) -> Option<f64> {
    let (mut num, mut den) = (0.0, 0.0);
    for (k, (mt, st)) in [(&m.gap_mm, &s.gap_mm), (&m.current_a, &s.current_a)]
        .into_iter()
        .enumerate()
    {
        if k == 1 && !with_current {
            continue;
        }
        let r = pair(mt, st, map).residuals();
        if r.len() < 3 {
            continue;
        }
        let mean = r.iter().sum::<f64>() / r.len() as f64;
        let d: Vec<f64> = r.iter().map(|v| v - mean).collect();
        let var: f64 = d.iter().map(|v| v * v).sum();
        if var > 0.0 {
            num += d.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / var;
            den += 1.0;
        }
    }
    (den > 0.0).then(|| (num / den).clamp(0.0, 0.99))
}

/// One sigma of a lag from the robust cost `c` (total, noise units) on the grid around its
/// minimum at `k`, widened for correlated residuals (AR(1): n / n_eff = (1 + rho) / (1 - rho)).
fn lag_sigma(c: &[f64], k: usize, step: f64, rho: f64) -> f64 {
    if k == 0 || k + 1 >= c.len() || !(c[k - 1].is_finite() && c[k + 1].is_finite()) {
        return f64::INFINITY;
    }
    let curvature = (c[k - 1] - 2.0 * c[k] + c[k + 1]) / (step * step);
    if !(curvature > 0.0) {
        return f64::INFINITY;
    }
    ((1.0 + rho) / (1.0 - rho) / curvature).sqrt()
}

/// Lags tried on the coarse pass of the lag search: every COARSE-th step of the grid.
const COARSE: i64 = 5;

/// Per lag, the misfit per paired sample over every unit (NaN where none was evaluated).
fn mean_cost(per_tau: &[Vec<Option<(f64, usize)>>]) -> Vec<f64> {
    per_tau
        .iter()
        .map(|row| {
            let (c, n) = row
                .iter()
                .flatten()
                .fold((0.0, 0usize), |(c, n), x| (c + x.0, n + x.1));
            if n == 0 {
                f64::NAN
            } else {
                c / n as f64
            }
        })
        .collect()
}

/// The grid index of the least finite cost.
fn argmin(c: &[f64]) -> usize {
    (0..c.len())
        .filter(|&k| c[k].is_finite())
        .min_by(|&a, &b| c[a].total_cmp(&c[b]))
        .unwrap_or(c.len() / 2)
}

/// Noise scale (1.4826 MAD of sample-to-sample residual differences / sqrt 2) of a unit's gap
/// and current at zero lag: what one sample's misfit is measured in.
fn noise_scales(m: &UnitTraces, s: &UnitTraces, map: &TimeMap) -> [f64; 2] {
    let mut out = [0.0; 2];
    for (k, (mt, st)) in [(&m.gap_mm, &s.gap_mm), (&m.current_a, &s.current_a)]
        .into_iter()
        .enumerate()
    {
        // Below a µm or a mA the noise is quantisation: floor it.
        if let Some(n) = crate::robust::difference_noise(&pair(mt, st, map).residuals()) {
            out[k] = n.max(1e-3);
        }
    }
    out
}

/// Vertex of the parabola through three equally spaced points, as an offset in steps.
fn parabolic_peak(a: f64, b: f64, c: f64) -> f64 {
    let den = a - 2.0 * b + c;
    if den < 0.0 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

fn refine(grid: &[f64], r: &[f64], step: f64) -> (f64, f64) {
    let k = (0..r.len())
        .filter(|&k| r[k].is_finite())
        .max_by(|&a, &b| r[a].total_cmp(&r[b]))
        .unwrap_or(r.len() / 2);
    let lag = if k > 0 && k + 1 < r.len() && r[k - 1].is_finite() && r[k + 1].is_finite() {
        grid[k] + step * parabolic_peak(r[k - 1], r[k], r[k + 1])
    } else {
        grid[k]
    };
    (lag, r[k])
}

/// The lag that best explains every unit's gap and current (least robust misfit, each
/// residual series less its mean so constant offsets do not matter), searched over ±`window_s`.
/// Against a model not yet calibrated use the gaps alone: offsets and load leave the gap
/// residuals nearly constant but bend the current residuals, which would pull the lag.
pub fn estimate_lag(
    measured: &RunData,
    simulated: &RunData,
    units: &[String],
    window_s: f64,
    step_s: f64,
    with_current: bool,
) -> LagEstimate {
    use rayon::prelude::*;
    let steps = (window_s / step_s).round() as i64;
    let grid: Vec<f64> = (-steps..=steps).map(|k| k as f64 * step_s).collect();
    let map0 = TimeMap::new(measured, simulated, 0.0);
    let scales: Vec<[f64; 2]> = units
        .iter()
        .map(|u| noise_scales(&measured.units[u], &simulated.units[u], &map0))
        .collect();
    let misfits = |lag: f64| -> Vec<Option<(f64, usize)>> {
        let map = TimeMap::new(measured, simulated, lag);
        units
            .iter()
            .zip(&scales)
            .map(|(u, sc)| {
                unit_misfit(
                    &measured.units[u],
                    &simulated.units[u],
                    &map,
                    sc,
                    with_current,
                )
            })
            .collect()
    };
    // per_tau[k][u]: misfit of unit u at lag grid[k], per sample; all None where not
    // evaluated. Coarse to fine: every COARSE-th lag first, then the full step around the
    // run's and each unit's coarse minimum (the misfit is smooth over a coarse step: the
    // dynamics the bus samples are slower than 0.1 s).
    let mut per_tau: Vec<Vec<Option<(f64, usize)>>> = vec![vec![None; units.len()]; grid.len()];
    let coarse: Vec<usize> = (0..grid.len())
        .filter(|&k| (k as i64 - steps) % COARSE == 0 || k == 0 || k + 1 == grid.len())
        .collect();
    let rows: Vec<_> = coarse.par_iter().map(|&k| misfits(grid[k])).collect();
    for (&k, row) in coarse.iter().zip(rows) {
        per_tau[k] = row;
    }
    let mut fine = std::collections::BTreeSet::new();
    let mut around = |centre: usize| {
        let reach = COARSE as usize + 1;
        for k in centre.saturating_sub(reach)..=(centre + reach).min(grid.len() - 1) {
            if per_tau[k].iter().all(Option::is_none) {
                fine.insert(k);
            }
        }
    };
    around(argmin(&mean_cost(&per_tau)));
    for u in 0..units.len() {
        let c: Vec<f64> = per_tau
            .iter()
            .map(|row| row[u].map_or(f64::NAN, |(c, n)| c / n as f64))
            .collect();
        around(argmin(&c));
    }
    let fine: Vec<usize> = fine.into_iter().collect();
    let rows: Vec<_> = fine.par_iter().map(|&k| misfits(grid[k])).collect();
    for (&k, row) in fine.iter().zip(rows) {
        per_tau[k] = row;
    }
    let total: Vec<f64> = mean_cost(&per_tau).iter().map(|c| -c).collect();
    let (lag_s, best) = refine(&grid, &total, step_s);
    // Resolved to 1 ms (a twentieth of a model sample): finer is below what the data say, and
    // a perfect model then gets exactly zero.
    let lag_s = (lag_s * 1e3).round() / 1e3;
    let mut per_unit_s = BTreeMap::new();
    let mut per_unit_sigma_s = BTreeMap::new();
    let mut rhos = Vec::new();
    let mut run_cost = vec![0.0; grid.len()];
    for (u, name) in units.iter().enumerate() {
        let r: Vec<f64> = per_tau
            .iter()
            .map(|row| row[u].map_or(f64::NAN, |(c, n)| -c / n as f64))
            .collect();
        if r.iter().any(|v| v.is_finite()) {
            let unit_lag = refine(&grid, &r, step_s).0;
            per_unit_s.insert(name.clone(), unit_lag);
            let cost: Vec<f64> = per_tau
                .iter()
                .map(|row| row[u].map_or(f64::NAN, |(c, _)| c))
                .collect();
            for (acc, c) in run_cost.iter_mut().zip(&cost) {
                *acc += c;
            }
            let k = argmin(&cost);
            let map = TimeMap::new(measured, simulated, grid[k]);
            let rho = residual_rho(
                &measured.units[name],
                &simulated.units[name],
                &map,
                with_current,
            )
            .unwrap_or(0.0);
            rhos.push(rho);
            per_unit_sigma_s.insert(name.clone(), lag_sigma(&cost, k, step_s, rho));
        }
    }
    let rho_run = if rhos.is_empty() {
        0.0
    } else {
        rhos.iter().sum::<f64>() / rhos.len() as f64
    };
    let sigma_s = lag_sigma(&run_cost, argmin(&run_cost), step_s, rho_run);
    LagEstimate {
        lag_s,
        misfit: -best,
        misfit_at_zero: -total[steps as usize],
        window_s,
        step_s,
        per_unit_s,
        per_unit_sigma_s,
        sigma_s,
        misfit_ratio: 1.0,
        with_current,
    }
}
