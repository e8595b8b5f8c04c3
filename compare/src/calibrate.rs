//! Calibration of named model parameters (the head/tail `load_split` above all) by
//! re-simulating the run, driven by its measured speed, inside a Gauss-Newton least-squares
//! loop. The residuals are whatever the caller measures (here: currents and offset-corrected
//! gaps on the fit part of the run); the covariance of the estimate comes from the Jacobian.

use crate::run_data::RunData;
use crate::trace::Trace;
use crate::CompareError;
use guidance_model::vehicle::sensor_offset_key;
use guidance_model::{simulate, Line, SimConfig, SpeedProfile, Vehicle};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};

/// What the calibration simulates: the vehicle (with its sensor offsets), the line, the
/// measured speed and the solver settings of the run being compared.
#[derive(Clone)]
pub struct ModelSetup {
    pub vehicle: Vehicle,
    pub line: Line,
    pub speed: SpeedProfile,
    pub config: SimConfig,
    simulations: std::sync::Arc<AtomicUsize>,
}

impl ModelSetup {
    pub fn new(vehicle: Vehicle, line: Line, speed: SpeedProfile, config: SimConfig) -> Self {
        ModelSetup {
            vehicle,
            line,
            speed,
            config,
            simulations: Default::default(),
        }
    }

    /// Front frame's arc position at t = 0 (m): the configured one, else where `simulate`
    /// starts by default (the vehicle's rear 1 m onto the line).
    pub fn start_s_m(&self) -> f64 {
        self.config
            .start_s_m
            .unwrap_or_else(|| self.vehicle.default_start_s_m())
    }

    /// Simulations run so far through this setup (and its clones).
    pub fn simulations(&self) -> usize {
        self.simulations.load(Ordering::Relaxed)
    }

    pub fn parameter(&self, name: &str) -> Result<f64, CompareError> {
        self.vehicle
            .table
            .get(name)
            .map(|p| p.value)
            .ok_or_else(|| {
                CompareError::Usage(format!(
                    "--calibrate {name}: the vehicle has no parameter of that name"
                ))
            })
    }

    /// Simulates with `overrides` applied on top of the setup's vehicle.
    /// Only the traces compare needs are kept, sample by sample.
    pub fn simulate(&self, overrides: &[(String, f64)]) -> Result<RunData, CompareError> {
        let v = self.with_overrides(overrides)?;
        let mut traces = crate::run_data::SimTraces::new(&v);
        self.simulations.fetch_add(1, Ordering::Relaxed);
        guidance_model::simulate_streamed(
            &v,
            &self.line,
            &self.speed,
            &self.config,
            |_| {},
            |s| traces.push(&s),
        )
        .map_err(|e| CompareError::Model(e.to_string()))?;
        Ok(traces.finish())
    }

    fn with_overrides(&self, overrides: &[(String, f64)]) -> Result<Vehicle, CompareError> {
        let mut v = self.vehicle.clone();
        for (k, x) in overrides {
            v.set(k, *x)
                .map_err(|e| CompareError::Usage(format!("{k}={x}: {e}")))?;
        }
        Ok(v)
    }

    /// The simulation itself (edges, bodies) and the vehicle it ran, at any speed profile.
    pub fn simulate_result(
        &self,
        overrides: &[(String, f64)],
        speed: &SpeedProfile,
    ) -> Result<(Vehicle, guidance_model::SimResult), CompareError> {
        let v = self.with_overrides(overrides)?;
        self.simulations.fetch_add(1, Ordering::Relaxed);
        let r = simulate(&v, &self.line, speed, &self.config, |_| {})
            .map_err(|e| CompareError::Model(e.to_string()))?;
        Ok((v, r))
    }
}

#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct CalibratedParameter {
    pub name: String,
    pub initial: f64,
    pub value: f64,
    /// 1-sigma: the larger of the least-squares one (scaled by the residual variance) and
    /// the split-half one, |fit part - held-out part| / sqrt 2, which also sees model misfit.
    pub sigma: f64,
    /// The same parameter re-estimated on the held-out part alone.
    pub held_out_value: Option<f64>,
    /// The prior's sigma (the vehicle file's, about the initial value; `None`: flat), and the
    /// data's alone (every widening above, before the prior joins: `sigma` is the posterior's).
    #[serde(default)]
    pub prior_sigma: Option<f64>,
    #[serde(default)]
    pub data_sigma: Option<f64>,
    /// Whether this run identified the parameter: its posterior sigma clearly below its prior
    /// (at most [`IDENTIFIED_BELOW`] of it) and, for a prior relative to its value, below the
    /// value's magnitude. `false` says "not identified by this run": the value is the prior's.
    #[serde(default = "yes")]
    pub identified: bool,
    /// Samples the fit counts as independent for this parameter (its Newey-West sigma against
    /// the independent-sample one), for the selection's test.
    #[serde(default)]
    pub effective_samples: Option<f64>,
}

fn yes() -> bool {
    true
}

/// See [`CalibratedParameter::identified`]: `relative` where the prior is a share of the value.
pub fn identified(value: f64, sigma: f64, prior: Option<f64>, relative: bool) -> bool {
    let below_prior = prior.map_or(true, |s| sigma <= IDENTIFIED_BELOW * s);
    let below_value = !relative || sigma < value.abs();
    below_prior && below_value
}

/// One measured sample the fit explains: unit, signal, instant, value and the noise scale its
/// residual is divided by.
#[derive(Clone, Debug)]
pub struct FitSample {
    pub unit: String,
    pub is_gap: bool,
    pub t_s: f64,
    pub value: f64,
    pub scale: f64,
    /// Not fitted: kept to re-estimate on the other part of the run (split-half check).
    pub held_out: bool,
}

/// The measured samples of the fit window, and how a simulated run misses them.
pub struct FitSamples<'a> {
    pub samples: Vec<FitSample>,
    pub measured: &'a RunData,
    pub lag_s: f64,
    /// Each sample's simulated instant, for runs of this distance trace: every re-simulation
    /// of one setup travels the same profile, so the time map is found once, not per run.
    sim_times: std::sync::OnceLock<(Trace, Vec<Option<f64>>)>,
}

impl<'a> FitSamples<'a> {
    pub fn new(samples: Vec<FitSample>, measured: &'a RunData, lag_s: f64) -> Self {
        FitSamples {
            samples,
            measured,
            lag_s,
            sim_times: Default::default(),
        }
    }

    fn times_for(&self, run: &RunData) -> Vec<Option<f64>> {
        let m = crate::align::TimeMap::new(self.measured, run, self.lag_s);
        self.samples.iter().map(|f| m.sim_time(f.t_s)).collect()
    }

    pub fn residuals(&self, run: &RunData) -> Vec<f64> {
        let (distance, cached) = self
            .sim_times
            .get_or_init(|| (run.distance_m.clone(), self.times_for(run)));
        let own;
        let times = if *distance == run.distance_m {
            cached
        } else {
            own = self.times_for(run);
            &own
        };
        self.samples
            .iter()
            .zip(times)
            .map(|(f, t)| {
                let tr = match run.units.get(&f.unit) {
                    Some(u) if f.is_gap => &u.gap_mm,
                    Some(u) => &u.current_a,
                    None => return 0.0,
                };
                // A sample the model cannot place counts as explained (it is in no run).
                let s = t.and_then(|x| tr.at(x)).unwrap_or(f.value);
                (f.value - s) / f.scale
            })
            .collect()
    }
}

/// A left/right pair of gap sensors: their offsets as common part c (moves both readings,
/// nothing else: the differential controller does not see it) and difference d = o_l - o_r
/// (moves the magnets sideways, which the currents and the other units show).
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct PairOffsets {
    pub left: String,
    pub right: String,
    pub common_mm: f64,
    pub common_sigma_mm: f64,
    pub difference_mm: f64,
    pub difference_sigma_mm: f64,
    /// 1-sigma of each sensor's offset c ± d/2, with the covariance of c and d.
    pub left_sigma_mm: f64,
    pub right_sigma_mm: f64,
    /// Common part and difference re-estimated on the held-out part alone.
    pub held_out_common_mm: Option<f64>,
    pub held_out_difference_mm: Option<f64>,
}

#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct Calibration {
    pub parameters: Vec<CalibratedParameter>,
    pub pairs: Vec<PairOffsets>,
    pub iterations: usize,
    pub simulations: usize,
    pub converged: bool,
    /// Robust (Huber) cost of the scaled residuals before and after, and how many.
    pub cost_initial: f64,
    pub cost_final: f64,
    /// The priors' share of the MAP objective at the estimate (`cost_final` is the data's).
    #[serde(default)]
    pub prior_cost: f64,
    /// Jacobians taken (1: the chord method throughout; more: re-linearized).
    #[serde(default)]
    pub jacobians: usize,
    /// The fewest effective samples of any unknown (see `CalibratedParameter::effective_samples`).
    #[serde(default)]
    pub effective_samples: f64,
    pub residuals: usize,
    /// Residuals of the held-out part, used only for the split-half check.
    pub held_out_residuals: usize,
}

/// Finite-difference step for a model parameter: 5 % of its size, or a fixed step where it
/// is 0.
pub(crate) fn fd_step(name: &str, value: f64) -> f64 {
    match name {
        "load_split" => 0.01,
        // 1e5 N m m is 250 N m on the bogies in the arc: about 0.1 A in their currents.
        "eddy_brake_yaw_nm_m" => 1e5,
        _ if value != 0.0 => 0.05 * value.abs(),
        _ => 1.0,
    }
}

/// Step of a pair's offset difference (mm) for its Jacobian column.
const DIFFERENCE_STEP_MM: f64 = 0.5;

/// How far along the vehicle, in unit positions, a pair's difference offset moves the residuals:
/// a magnet's ends hang on neighbouring bogies, so the magnets of the next pairs follow (the
/// measured reach is in benches/README.md). Pairs at least `2 * DIFFERENCE_REACH + 1` positions
/// apart share one Jacobian simulation, each taking the rows within its reach (Curtis-Powell-Reid
/// column grouping).
const DIFFERENCE_REACH: usize = 3;

/// Each unit's position along the vehicle, front first, as a rank (a left unit and its right
/// partner share one).
fn unit_positions(vehicle: &Vehicle) -> std::collections::HashMap<&str, usize> {
    let p = &vehicle.params;
    let x_of = |u: &guidance_model::vehicle::Unit| {
        let m = &vehicle.magnets[u.magnet];
        vehicle.frame_x_m[vehicle.bodies[m.body].frame] + u.half.sign() * p.magnet_length_m / 4.0
    };
    let mut xs: Vec<f64> = vehicle.units.iter().map(x_of).collect();
    xs.sort_by(|a, b| b.total_cmp(a));
    xs.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    vehicle
        .units
        .iter()
        .map(|u| {
            let x = x_of(u);
            let rank = xs.iter().position(|v| (v - x).abs() < 1e-6).unwrap_or(0);
            (u.name.as_str(), rank)
        })
        .collect()
}

/// One simulation of the Jacobian: the differences of a group of distant pairs stepped
/// together, or one named parameter.
enum JacobianRun {
    Differences(Vec<usize>),
    Parameter(usize),
}

/// Pairs (by index) whose difference columns can share a simulation: greedily, each pair into
/// the first group whose members are all far enough away.
fn difference_groups(positions: &[usize]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (k, &x) in positions.iter().enumerate() {
        let apart = |g: &Vec<usize>| {
            g.iter()
                .all(|&j| positions[j].abs_diff(x) > 2 * DIFFERENCE_REACH)
        };
        match groups.iter_mut().find(|g| apart(g)) {
            Some(g) => g.push(k),
            None => groups.push(vec![k]),
        }
    }
    groups
}
const HUBER_K: f64 = 3.0;

pub(crate) fn huber_cost(r: &[f64]) -> f64 {
    r.iter()
        .map(|x| {
            let a = x.abs();
            if a <= HUBER_K {
                0.5 * a * a
            } else {
                HUBER_K * a - 0.5 * HUBER_K * HUBER_K
            }
        })
        .sum()
}

/// The IRLS weight of a residual under Huber's loss.
pub(crate) fn huber_weight(x: f64) -> f64 {
    if x.abs() <= HUBER_K {
        1.0
    } else {
        HUBER_K / x.abs()
    }
}

/// Iteratively reweighted least squares step for r + J delta under Huber's loss.
///
/// Most rows keep weight 1 (a residual within `HUBER_K` noise units), so `J'WJ` is `J'J` less
/// the down-weighted rows' share, `(1 - w_i) J_i' J_i`: one full product per call instead of one
/// per iteration.
fn irls_step(jac: &DMatrix<f64>, r: &[f64]) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let none = MapPrior {
        sigma: vec![None; jac.ncols()],
        centre: vec![0.0; jac.ncols()],
    };
    irls_step_map(jac, r, &none, &vec![0.0; jac.ncols()], 0.0)
}

/// Each unknown's Gaussian prior (one sigma, `None`: flat) about its centre: the MAP
/// objective is the robust cost plus `0.5 ((theta - centre) / sigma)^2` per prior, the prior as
/// one more residual row, in noise units like the others.
pub(crate) struct MapPrior {
    pub sigma: Vec<Option<f64>>,
    pub centre: Vec<f64>,
}

impl MapPrior {
    /// The priors' share of the objective at `theta`.
    pub fn quadratic(&self, theta: &[f64]) -> f64 {
        self.sigma
            .iter()
            .zip(theta.iter().zip(&self.centre))
            .filter_map(|(s, (t, c))| s.map(|s| 0.5 * ((t - c) / s).powi(2)))
            .sum()
    }

    /// The MAP objective: robust cost of `r` plus the priors at `theta`.
    pub fn cost(&self, r: &[f64], theta: &[f64]) -> f64 {
        huber_cost(r) + self.quadratic(theta)
    }
}

/// The IRLS step of [`irls_step`] for the MAP objective at `theta` (each prior a Gaussian
/// row), damped by Levenberg's `lambda` in prior widths: `(A + lambda P) delta = -g`,
/// `A = J'WJ + P`, `g = J'Wr + P (theta - centre)`, `P` the priors' information (0 for an
/// unknown without one). Returns the step and the inverse of the damped matrix.
fn irls_step_map(
    jac: &DMatrix<f64>,
    r: &[f64],
    prior: &MapPrior,
    theta: &[f64],
    lambda: f64,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let (n, p) = jac.shape();
    let info: Vec<f64> = prior
        .sigma
        .iter()
        .map(|s| s.map_or(0.0, |s| 1.0 / (s * s)))
        .collect();
    let pull: Vec<f64> = (0..p)
        .map(|j| info[j] * (theta[j] - prior.centre[j]))
        .collect();
    let finish = |mut jtj: DMatrix<f64>, mut jtr: DVector<f64>| {
        for j in 0..p {
            jtj[(j, j)] += info[j];
            jtr[j] += pull[j];
        }
        // Levenberg's damping in prior widths, on the unknowns with a prior only: the sensor
        // offsets (nearly linear, well determined) keep their full step given the others'.
        if lambda > 0.0 {
            for j in 0..p {
                jtj[(j, j)] += lambda * info[j];
            }
        }
        (jtj, jtr)
    };
    let mut delta = DVector::zeros(p);
    let mut inv = DMatrix::zeros(p, p);
    let rv = DVector::from_column_slice(r);
    let jtj_all = jac.tr_mul(jac);
    let jtr_all = jac.tr_mul(&rv);
    for _ in 0..10 {
        let pred = &rv + jac * &delta;
        let light: Vec<(usize, f64)> = pred
            .iter()
            .enumerate()
            .map(|(i, x)| (i, 1.0 - huber_weight(*x)))
            .filter(|&(_, c)| c > 0.0)
            .collect();
        let (jtj, jtr) = if light.len() * 4 <= n {
            let (mut jtj, mut jtr) = (jtj_all.clone(), jtr_all.clone());
            for &(i, c) in &light {
                let row = jac.row(i);
                for a in 0..p {
                    let ca = c * row[a];
                    if ca == 0.0 {
                        continue;
                    }
                    jtr[a] -= ca * r[i];
                    for b in 0..p {
                        jtj[(a, b)] -= ca * row[b];
                    }
                }
            }
            finish(jtj, jtr)
        } else {
            // Mostly down-weighted: rows scaled by sqrt(w), whole-matrix products.
            let sw: Vec<f64> = pred.iter().map(|x| huber_weight(*x).sqrt()).collect();
            let mut jw = jac.clone();
            for (mut to, from) in jw.column_iter_mut().zip(jac.column_iter()) {
                for ((t, f), w) in to.iter_mut().zip(from.iter()).zip(&sw) {
                    *t = f * w;
                }
            }
            let rw = DVector::from_iterator(n, r.iter().zip(&sw).map(|(a, w)| a * w));
            finish(jw.tr_mul(&jw), jw.tr_mul(&rw))
        };
        inv = jtj.try_inverse()?;
        let next = -(&inv * jtr);
        let done = (&next - &delta).amax() < 1e-9;
        delta = next;
        if done {
            break;
        }
    }
    Some((delta, inv))
}

/// Levenberg-Marquardt: the damping's start and floor (prior informations added per unit of
/// lambda), the trust region's start and ceiling (prior widths a named parameter may move in
/// one step), the steps tried, the refusals in a row that end the search, and the Jacobians
/// (each one simulation per named parameter and per group of pairs) a calibration may take.
const LM_LAMBDA_START: f64 = 1e-3;
const LM_LAMBDA_MIN: f64 = 1e-7;
const TRUST_RADIUS_START: f64 = 2.0;
const TRUST_RADIUS_MAX: f64 = 8.0;
const MAX_STEPS: usize = 12;
const MAX_REFUSED: usize = 6;
const TRUST_RADIUS_MIN: f64 = 0.1;
pub const MAX_JACOBIANS: usize = 3;

/// A posterior sigma above this share of the prior's: the run did not identify the parameter.
pub const IDENTIFIED_BELOW: f64 = 0.7;

/// Blocks of the jackknife: eight stretches of the fit window.
const JACKKNIFE_BLOCKS: usize = 8;

/// Delete-one-block jackknife variance of each unknown: `(K-1)/K sum (d_k - mean d)^2`, with
/// `d_k` the IRLS step on the rows outside block `k` (blocks: equal spans of time).
fn jackknife_variance(
    jac: &DMatrix<f64>,
    r: &[f64],
    fit_rows: &[usize],
    fit: &FitSamples,
    blocks: usize,
) -> Option<Vec<f64>> {
    let t: Vec<f64> = fit_rows.iter().map(|&i| fit.samples[i].t_s).collect();
    let (t0, t1) = t
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(*x), b.max(*x))
        });
    if !(t1 > t0) {
        return None;
    }
    let block = |x: f64| (((x - t0) / (t1 - t0) * blocks as f64) as usize).min(blocks - 1);
    let steps: Vec<DVector<f64>> = (0..blocks)
        .into_par_iter()
        .filter_map(|k| {
            let keep: Vec<usize> = (0..t.len()).filter(|&i| block(t[i]) != k).collect();
            if keep.len() == t.len() {
                return None;
            }
            let jk = jac.select_rows(keep.iter());
            let rk: Vec<f64> = keep.iter().map(|&i| r[i]).collect();
            irls_step(&jk, &rk).map(|(d, _)| d)
        })
        .collect();
    let kk = steps.len();
    if kk < 3 {
        return None;
    }
    let p = jac.ncols();
    let mean: Vec<f64> = (0..p)
        .map(|j| steps.iter().map(|d| d[j]).sum::<f64>() / kk as f64)
        .collect();
    Some(
        (0..p)
            .map(|j| {
                (kk - 1) as f64 / kk as f64
                    * steps.iter().map(|d| (d[j] - mean[j]).powi(2)).sum::<f64>()
            })
            .collect(),
    )
}

/// The rows unknown `j` moves: where its Jacobian column is at least a tenth of its largest
/// entry, with that entry.
fn moved_rows(jac: &DMatrix<f64>, j: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
    let col = jac.column(j);
    let top = col.amax();
    col.into_iter()
        .copied()
        .enumerate()
        .filter(move |&(_, x)| top > 0.0 && x.abs() >= 0.1 * top)
}

/// Per unknown: the misfit beyond the noise on the rows it moves, over its mean squared
/// sensitivity there: `max(0, mean r^2 - 1) / mean J^2`.
fn model_error_variance(jac: &DMatrix<f64>, r: &[f64], p: usize) -> Vec<f64> {
    (0..p)
        .map(|j| {
            let (mut rr, mut jj, mut n) = (0.0, 0.0, 0usize);
            for (i, x) in moved_rows(jac, j) {
                rr += r[i] * r[i];
                jj += x * x;
                n += 1;
            }
            if n == 0 {
                return 0.0;
            }
            let excess = (rr / n as f64 - 1.0).max(0.0);
            excess / (jj / n as f64)
        })
        .collect()
}

/// Per unknown: the RMS of the Huber-bounded residuals (noise units) on the rows it moves:
/// 1 where the model fits those rows to their noise.
fn local_misfit_ratio(jac: &DMatrix<f64>, r: &[f64]) -> Vec<f64> {
    (0..jac.ncols())
        .map(|j| {
            let (mut ss, mut n) = (0.0, 0usize);
            for (i, _) in moved_rows(jac, j) {
                let psi = huber_weight(r[i]) * r[i];
                ss += psi * psi;
                n += 1;
            }
            if n == 0 {
                1.0
            } else {
                (ss / n as f64).sqrt()
            }
        })
        .collect()
}

/// Autocorrelation of `r` at `lag`.
fn autocorrelation(r: &[f64], lag: usize) -> f64 {
    let n = r.len();
    if lag >= n {
        return 0.0;
    }
    let m = r.iter().sum::<f64>() / n as f64;
    let var: f64 = r.iter().map(|x| (x - m) * (x - m)).sum();
    if var <= 0.0 {
        return 0.0;
    }
    (0..n - lag)
        .map(|i| (r[i] - m) * (r[i + lag] - m))
        .sum::<f64>()
        / var
}

/// Scales row and column `j` of `cov` so its variance reaches `v_j` where that is larger
/// (correlations kept).
fn widen_to(cov: &mut DMatrix<f64>, v: impl Iterator<Item = f64>) {
    let p = cov.ncols();
    for (j, v) in v.enumerate() {
        if v > cov[(j, j)] {
            let w = (v / cov[(j, j)].max(1e-300)).sqrt();
            for k in 0..p {
                cov[(j, k)] *= w;
                cov[(k, j)] *= w;
            }
        }
    }
}

/// Newey-West (Bartlett) covariance of the IRLS estimate: `A^-1 M A^-1` with `A^-1 = inv`
/// (`(J'WJ)^-1`) and `M` the score contributions `g_i = w_i r_i J_i` summed over lags within each
/// series (one unit and signal, rows contiguous and in time order), up to the lag where that
/// series' residual autocorrelation falls below 0.1 (at most half the series, at most 150).
/// Scaled by `n / (n - p)` as the independent-sample form is.
fn hac_covariance(
    jac: &DMatrix<f64>,
    r: &[f64],
    series: &[(&str, bool)],
    inv: &DMatrix<f64>,
    n: usize,
    p: usize,
) -> DMatrix<f64> {
    let mut meat = DMatrix::<f64>::zeros(p, p);
    let mut start = 0;
    while start < r.len() {
        let mut end = start + 1;
        while end < r.len() && series[end] == series[start] {
            end += 1;
        }
        let rs = &r[start..end];
        let ns = rs.len();
        let mut g = DMatrix::<f64>::zeros(ns, p);
        for i in 0..ns {
            let k = huber_weight(rs[i]) * rs[i];
            for j in 0..p {
                g[(i, j)] = k * jac[(start + i, j)];
            }
        }
        let max_lag = (ns / 2).min(150);
        let bandwidth = (1..=max_lag)
            .find(|&l| autocorrelation(rs, l) < 0.1)
            .unwrap_or(max_lag);
        meat += g.transpose() * &g;
        for l in 1..=bandwidth {
            let weight = 1.0 - l as f64 / (bandwidth + 1) as f64;
            let c = g.rows(0, ns - l).transpose() * g.rows(l, ns - l);
            meat += (&c + c.transpose()) * weight;
        }
        start = end;
    }
    inv * meat * inv * (n as f64 / (n - p) as f64)
}

/// Jointly fits every pair's offsets (common part and difference) and the named model
/// parameters to the fit samples, by re-simulating. The Jacobian is taken once, by finite
/// differences in parallel (one simulation per difference and parameter; the common parts
/// are exact and cost none), then reused while the step is iterated (chord method).
///
/// `first` is the model at the first estimate where the caller has it (validate's own
/// simulation, its readings moved by each pair's common part); else it is simulated.
///
/// Each named parameter has its vehicle file's prior ([`guidance_model::vehicle::Param::prior_sigma`]),
/// centred on the setup's value: the estimate is the MAP one, found by Levenberg-Marquardt
/// with a trust region in prior widths, each step taken only where it lowers the MAP
/// objective, the Jacobian taken again (up to [`MAX_JACOBIANS`] in all) where the linear
/// model forecast a step badly. The covariance is the data's (Newey-West, model error,
/// jackknife, misfit ratio, split half) joined with the priors' information.
pub fn calibrate(
    setup: &ModelSetup,
    pairs: &[(String, String, f64, f64)],
    names: &[String],
    fit: &FitSamples,
    first: Option<RunData>,
    start_values: &[(String, f64)],
    mut progress: impl FnMut(&str),
) -> Result<(Calibration, Vec<(String, f64)>, RunData), CompareError> {
    let start = setup.simulations();
    let np = pairs.len();
    let initial_params: Vec<f64> = names
        .iter()
        .map(|n| setup.parameter(n))
        .collect::<Result<_, _>>()?;
    // theta = [c_1..c_np, d_1..d_np, params...]
    let mut theta: Vec<f64> = pairs.iter().map(|p| p.2).collect();
    theta.extend(pairs.iter().map(|p| p.3));
    // Each named parameter from `start_values` where given (a previous fit), else its value in
    // the setup; its prior is centred on the setup's value either way.
    theta.extend(names.iter().zip(&initial_params).map(|(name, v)| {
        start_values
            .iter()
            .find(|(k, _)| k == name)
            .map_or(*v, |(_, x)| *x)
    }));
    let p = theta.len();
    let mut centre = theta.clone();
    centre[2 * np..].copy_from_slice(&initial_params);
    let overrides = |theta: &[f64]| -> Vec<(String, f64)> {
        let mut o = Vec::new();
        for (k, (l, r, _, _)) in pairs.iter().enumerate() {
            let (c, d) = (theta[k], theta[np + k]);
            o.push((sensor_offset_key(l), c + d / 2.0));
            o.push((sensor_offset_key(r), c - d / 2.0));
        }
        for (j, n) in names.iter().enumerate() {
            o.push((n.clone(), theta[2 * np + j]));
        }
        o
    };
    progress("calibration: model at the first estimate");
    let fit_rows: Vec<usize> = (0..fit.samples.len())
        .filter(|&i| !fit.samples[i].held_out)
        .collect();
    let held_rows: Vec<usize> = (0..fit.samples.len())
        .filter(|&i| fit.samples[i].held_out)
        .collect();
    let rows =
        |all: &[f64], which: &[usize]| -> Vec<f64> { which.iter().map(|&i| all[i]).collect() };
    let mut run = match first {
        Some(run) => run,
        None => setup.simulate(&overrides(&theta))?,
    };
    let mut r_all = fit.residuals(&run);
    let mut r = rows(&r_all, &fit_rows);
    let n = r.len();
    if n <= p {
        return Err(CompareError::Data(format!(
            "calibration has {n} residuals for {p} unknowns: too little overlap between the fit window and the model"
        )));
    }
    let cost_initial = huber_cost(&r);
    let n_all = r_all.len();
    // The prior of each unknown: none for the sensor offsets, the vehicle file's for each named
    // parameter, centred on its value in the setup.
    let prior: Vec<Option<f64>> = (0..p)
        .map(|j| {
            (j >= 2 * np)
                .then(|| setup.vehicle.table.get(&names[j - 2 * np]))
                .flatten()
                .and_then(|q| q.prior_sigma())
        })
        .collect();
    let map_prior = MapPrior {
        sigma: prior.clone(),
        centre,
    };
    // Difference columns by groups of distant pairs, then one column per named parameter.
    let positions = unit_positions(&setup.vehicle);
    let pair_at: Vec<usize> = pairs
        .iter()
        .map(|p| positions.get(p.0.as_str()).copied().unwrap_or(0))
        .collect();
    let row_at: Vec<Option<usize>> = fit
        .samples
        .iter()
        .map(|f| positions.get(f.unit.as_str()).copied())
        .collect();
    // One simulation per group of distant pairs' differences, one per named parameter.
    let mut runs: Vec<JacobianRun> = difference_groups(&pair_at)
        .into_iter()
        .map(JacobianRun::Differences)
        .collect();
    runs.extend((0..names.len()).map(JacobianRun::Parameter));
    let jacobian_at = |theta: &[f64], r_all: &[f64]| -> Result<DMatrix<f64>, CompareError> {
        let mut jac_all = DMatrix::<f64>::zeros(n_all, p);
        // Common parts: exact, -1/scale on the pair's gap samples.
        for (k, (l, rr, _, _)) in pairs.iter().enumerate() {
            for (i, f) in fit.samples.iter().enumerate() {
                if f.is_gap && (&f.unit == l || &f.unit == rr) {
                    jac_all[(i, k)] = -1.0 / f.scale;
                }
            }
        }
        let step_of = |j: usize| fd_step(&names[j], theta[2 * np + j]);
        let changes: Vec<Result<Vec<f64>, CompareError>> = runs
            .par_iter()
            .map(|run| {
                let mut t = theta.to_vec();
                match run {
                    JacobianRun::Differences(g) => {
                        g.iter().for_each(|&k| t[np + k] += DIFFERENCE_STEP_MM)
                    }
                    JacobianRun::Parameter(j) => t[2 * np + j] += step_of(*j),
                }
                let rj = fit.residuals(&setup.simulate(&overrides(&t))?);
                Ok(rj.iter().zip(r_all).map(|(a, b)| a - b).collect())
            })
            .collect();
        for (run, change) in runs.iter().zip(changes) {
            let change = change?;
            match run {
                JacobianRun::Parameter(j) => {
                    let h = step_of(*j);
                    for (i, v) in change.iter().enumerate() {
                        jac_all[(i, 2 * np + j)] = v / h;
                    }
                }
                // Each row to the pair within reach of it (at most one is).
                JacobianRun::Differences(g) => {
                    for (i, v) in change.iter().enumerate() {
                        let Some(x) = row_at[i] else { continue };
                        if let Some(&k) = g
                            .iter()
                            .find(|&&k| pair_at[k].abs_diff(x) <= DIFFERENCE_REACH)
                        {
                            jac_all[(i, np + k)] = v / DIFFERENCE_STEP_MM;
                        }
                    }
                }
            }
        }
        Ok(jac_all)
    };
    progress(&format!(
        "calibration: Jacobian ({} simulations)",
        runs.len()
    ));
    let mut jac_all = jacobian_at(&theta, &r_all)?;
    let mut jac = jac_all.select_rows(fit_rows.iter());
    let mut jacobians = 1;
    // Re-linearizing costs a Jacobian's simulations: at most this many in all, and only where
    // the linear model forecast a step badly (or two steps in a row were refused).
    let max_jacobians = if names.is_empty() { 1 } else { MAX_JACOBIANS };
    let mut converged = false;
    let mut iterations = 0;
    // Levenberg-Marquardt on the MAP objective (the robust cost plus each prior's quadratic
    // term): Marquardt's damping lambda diag(A), and a trust region in prior widths on the
    // named parameters' step. A step is taken only where it lowers that objective.
    let mut lambda = LM_LAMBDA_START;
    let mut radius = TRUST_RADIUS_START;
    let mut refused_in_a_row = 0;
    // Whether the estimate moved since the Jacobian was taken.
    let mut stale = false;
    let singular = || {
        CompareError::Data(format!(
            "calibration: the data do not determine the unknowns (singular normal matrix) for {}",
            if names.is_empty() {
                "the sensor offsets".to_string()
            } else {
                names.join(", ")
            }
        ))
    };
    for it in 0..MAX_STEPS {
        iterations = it + 1;
        // The trust region: no named parameter moves more than `radius` prior widths a step;
        // the damping grows until the step fits (the offsets follow the parameters' step).
        let widest = |d: &DVector<f64>| {
            (0..p)
                .filter_map(|j| prior[j].map(|s| d[j].abs() / s))
                .fold(0.0, f64::max)
        };
        let mut delta = None;
        for _ in 0..30 {
            let Some((d, _)) = irls_step_map(&jac, &r, &map_prior, &theta, lambda) else {
                return Err(singular());
            };
            if widest(&d) <= radius {
                delta = Some(d);
                break;
            }
            lambda = (4.0 * lambda).max(1.0);
        }
        let Some(delta) = delta else {
            converged = false;
            break;
        };
        let cost_now = map_prior.cost(&r, &theta);
        let Some((_, inv)) = irls_step_map(&jac, &r, &map_prior, &theta, 0.0) else {
            return Err(singular());
        };
        let s2 = 2.0 * huber_cost(&r) / (n - p) as f64;
        let sig: Vec<f64> = (0..p).map(|j| (s2 * inv[(j, j)]).sqrt()).collect();
        let small = (0..p).all(|j| delta[j].abs() <= 0.05 * sig[j].max(1e-9));
        // The linear model's own forecast of the step's gain: below the 0.1 % that ends the
        // search after a step, it is not worth the simulation that would confirm it.
        let cand: Vec<f64> = (0..p).map(|j| theta[j] + delta[j]).collect();
        let forecast = {
            let moved = &jac * &delta;
            let r_lin: Vec<f64> = r.iter().zip(moved.iter()).map(|(a, b)| a + b).collect();
            cost_now - map_prior.cost(&r_lin, &cand)
        };
        if it > 0 && (small || forecast < 1e-3 * cost_now) {
            converged = true;
            break;
        }
        progress(&format!("calibration: step {iterations}"));
        // A step the model refuses (a mass below 0, say) is a step refused.
        let tried = setup
            .simulate(&overrides(&cand))
            .ok()
            .map(|run_c| {
                let r_all_c = fit.residuals(&run_c);
                let r_c = rows(&r_all_c, &fit_rows);
                (run_c, r_all_c, r_c)
            });
        let gain = tried
            .as_ref()
            .map_or(f64::NEG_INFINITY, |(_, _, r_c)| {
                cost_now - map_prior.cost(r_c, &cand)
            });
        if std::env::var_os("GUIDANCE_DEBUG_CALIBRATION").is_some() {
            eprintln!(
                "calibration step {iterations}: cost {cost_now:.1}, forecast {forecast:.1}, gain {gain:.1}, lambda {lambda:.2e}, radius {radius:.2}, jacobians {jacobians}"
            );
        }
        if gain >= 0.0 {
            let (run_c, r_all_c, r_c) = tried.expect("simulated");
            refused_in_a_row = 0;
            theta = cand;
            run = run_c;
            r = r_c;
            r_all = r_all_c;
            let quality = if forecast > 0.0 { gain / forecast } else { 1.0 };
            if quality > 0.75 {
                lambda = (lambda / 3.0).max(LM_LAMBDA_MIN);
                radius = (2.0 * radius).min(TRUST_RADIUS_MAX);
            } else if quality < 0.25 {
                lambda *= 2.0;
                radius *= 0.5;
            }
            // Converged once a step buys less than 0.1 % of the cost.
            if gain < 1e-3 * cost_now || small {
                converged = true;
                break;
            }
            stale = true;
            if quality < 0.5 && jacobians < max_jacobians {
                progress("calibration: Jacobian again (the linear forecast missed)");
                jac_all = jacobian_at(&theta, &r_all)?;
                jac = jac_all.select_rows(fit_rows.iter());
                jacobians += 1;
                stale = false;
            }
        } else {
            refused_in_a_row += 1;
            lambda *= 4.0;
            radius = 0.25 * radius.min(widest(&delta));
            if radius < TRUST_RADIUS_MIN {
                if stale && jacobians < max_jacobians {
                    // The chord Jacobian was taken elsewhere: linearize here and go on.
                    progress("calibration: Jacobian again (no step of the old one helps)");
                    jac_all = jacobian_at(&theta, &r_all)?;
                    jac = jac_all.select_rows(fit_rows.iter());
                    jacobians += 1;
                    stale = false;
                    refused_in_a_row = 0;
                    radius = 1.0;
                    continue;
                }
                // No step of a tenth of a prior width lowers the objective: at its minimum, as
                // closely as the priors resolve it.
                converged = true;
                break;
            }
            if refused_in_a_row >= MAX_REFUSED {
                converged = forecast < 1e-2 * cost_now;
                break;
            }
            if refused_in_a_row == 2 && stale && jacobians < max_jacobians {
                progress("calibration: Jacobian again (two steps refused)");
                jac_all = jacobian_at(&theta, &r_all)?;
                jac = jac_all.select_rows(fit_rows.iter());
                jacobians += 1;
                stale = false;
            }
        }
    }
    // The data's own information on the unknowns (the prior left out, but for a ridge a
    // millionth of it so that an unknown the run does not see stays finite): every variance
    // term below is the data's; the prior joins them at the end.
    let ridge = MapPrior {
        sigma: prior.iter().map(|s| s.map(|s| s * 1e3)).collect(),
        centre: theta.clone(),
    };
    let Some((_, cov_unscaled)) = irls_step_map(&jac, &r, &ridge, &theta, 0.0) else {
        return Err(singular());
    };
    // Residuals of one unit and signal are correlated in time wherever the model misses
    // smoothly (a slow bus samples smooth dynamics): the independent-sample covariance
    // `s2 (J'WJ)^-1` then counts too many independent samples. The Newey-West form sums the
    // score contributions over each series' correlation length.
    let series: Vec<(&str, bool)> = fit_rows
        .iter()
        .map(|&i| (fit.samples[i].unit.as_str(), fit.samples[i].is_gap))
        .collect();
    let s2 = 2.0 * huber_cost(&r) / (n - p) as f64;
    let iid = &cov_unscaled * s2;
    let hac = hac_covariance(&jac, &r, &series, &cov_unscaled, n, p);
    let mut cov = hac.clone();
    // Model error: where the calibrated model still misses by more than the noise (residuals
    // are in noise units, an exact model's mean square is 1), the unexplained part could be
    // traded for a change of each unknown as large as that misfit over the unknown's own
    // sensitivity on the samples it moves. It is added in quadrature: no correlation in time
    // can show a bias that the whole run shares.
    let model_var = model_error_variance(&jac, &r, p);
    for (j, v) in model_var.iter().enumerate() {
        cov[(j, j)] += v;
    }
    // Delete-one-block jackknife over the fit window cut in time into blocks (each block a
    // stretch of line: straight, transition, arc): a model that misses differently along the
    // line moves the estimate from block to block, which no single-block statistic shows.
    // One linear step per deleted block from the final estimate; no new simulation.
    if let Some(jack) = jackknife_variance(&jac, &r, &fit_rows, fit, JACKKNIFE_BLOCKS) {
        widen_to(&mut cov, jack.into_iter());
    }
    // Never below the independent-sample figure (a short series can under-count).
    widen_to(&mut cov, (0..p).map(|j| iid[(j, j)]));
    // Where the calibrated model still misses the rows an unknown moves by more than their
    // noise, the fit is inconsistent there and its sigma is scaled by the misfit ratio (the
    // Birge ratio, the Particle Data Group's scale factor, taken per unknown on its own rows):
    // a bias that the model error projects onto the unknown shows in no resampling.
    let ratio = local_misfit_ratio(&jac, &r);
    let scaled: Vec<f64> = (0..p)
        .map(|j| cov[(j, j)] * ratio[j].max(1.0).powi(2))
        .collect();
    widen_to(&mut cov, scaled.into_iter());
    // Split-half check: one linear step on the held-out part alone from the final estimate.
    // The gap between the two halves' estimates sees what the covariance cannot (model misfit
    // correlated in time); each sigma is widened to it, correlations kept.
    let held = if held_rows.len() > p {
        let jh = jac_all.select_rows(held_rows.iter());
        irls_step(&jh, &rows(&r_all, &held_rows)).map(|(d, _)| d)
    } else {
        None
    };
    if let Some(dh) = &held {
        let widen: Vec<f64> = (0..p)
            .map(|j| {
                let stat = cov[(j, j)].max(0.0).sqrt();
                let split = dh[j].abs() / std::f64::consts::SQRT_2;
                if stat > 0.0 {
                    (split / stat).max(1.0)
                } else {
                    1.0
                }
            })
            .collect();
        for a in 0..p {
            for b in 0..p {
                cov[(a, b)] *= widen[a] * widen[b];
            }
        }
    }
    // Each unknown's effective sample count, as its Newey-West and independent-sample variances
    // have it (correlated residuals count as fewer samples): `n iid / hac`, within 1..n.
    let n_eff: Vec<f64> = (0..p)
        .map(|j| {
            let (a, b) = (iid[(j, j)], hac[(j, j)]);
            if a > 0.0 && b > 0.0 {
                (n as f64 * a / b).clamp(1.0, n as f64)
            } else {
                n as f64
            }
        })
        .collect();
    let data_sigma: Vec<f64> = (0..p).map(|j| cov[(j, j)].max(0.0).sqrt()).collect();
    // The posterior: the data's information (the inverse of the covariance above, every
    // widening in it) plus each prior's, 1 / sigma^2, on the named parameters.
    if prior.iter().any(Option::is_some) {
        if let Some(mut info) = cov.clone().try_inverse() {
            for (j, s) in prior.iter().enumerate() {
                if let Some(s) = s {
                    info[(j, j)] += 1.0 / (s * s);
                }
            }
            if let Some(post) = info.try_inverse() {
                if (0..p).all(|j| post[(j, j)].is_finite() && post[(j, j)] > 0.0) {
                    cov = post;
                }
            }
        }
    }
    let held_value = |j: usize| held.as_ref().map(|d| theta[j] + d[j]);
    let sd = |j: usize| cov[(j, j)].max(0.0).sqrt();
    let pair_offsets = pairs
        .iter()
        .enumerate()
        .map(|(k, (l, rr, _, _))| {
            let (c, d) = (k, np + k);
            let side = |sign: f64| {
                (cov[(c, c)] + 0.25 * cov[(d, d)] + sign * cov[(c, d)])
                    .max(0.0)
                    .sqrt()
            };
            PairOffsets {
                left: l.clone(),
                right: rr.clone(),
                common_mm: theta[c],
                common_sigma_mm: sd(c),
                difference_mm: theta[d],
                difference_sigma_mm: sd(d),
                left_sigma_mm: side(1.0),
                right_sigma_mm: side(-1.0),
                held_out_common_mm: held_value(c),
                held_out_difference_mm: held_value(d),
            }
        })
        .collect();
    let parameters = names
        .iter()
        .enumerate()
        .map(|(j, name)| CalibratedParameter {
            name: name.clone(),
            initial: initial_params[j],
            value: theta[2 * np + j],
            sigma: sd(2 * np + j),
            held_out_value: held_value(2 * np + j),
            prior_sigma: prior[2 * np + j],
            data_sigma: Some(data_sigma[2 * np + j]),
            identified: identified(theta[2 * np + j], sd(2 * np + j), prior[2 * np + j], setup.vehicle.table.get(name).is_some_and(|q| q.sigma.is_none())),
            effective_samples: Some(n_eff[2 * np + j]),
        })
        .collect();
    Ok((
        Calibration {
            parameters,
            pairs: pair_offsets,
            iterations,
            simulations: setup.simulations() - start,
            converged,
            cost_initial,
            cost_final: huber_cost(&r),
            prior_cost: map_prior.quadratic(&theta),
            effective_samples: n_eff.iter().copied().fold(n as f64, f64::min),
            jacobians,
            residuals: n,
            held_out_residuals: held_rows.len(),
        },
        overrides(&theta),
        run,
    ))
}

#[cfg(test)]
mod hac_tests {
    use super::*;

    /// SplitMix64 to uniform, Box-Muller to normal: a fixed, dependency-free noise source.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (a, b) = (self.uniform().max(1e-300), self.uniform());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        }
    }

    /// Huber IRLS by the book: every iteration the weighted normal equations from scratch.
    fn irls_by_the_book(jac: &DMatrix<f64>, r: &[f64]) -> DVector<f64> {
        let mut delta = DVector::zeros(jac.ncols());
        for _ in 0..10 {
            let pred = DVector::from_column_slice(r) + jac * &delta;
            let w = DMatrix::from_diagonal(&pred.map(huber_weight));
            let a = jac.transpose() * &w * jac;
            let b = jac.transpose() * &w * DVector::from_column_slice(r);
            delta = -(a.try_inverse().unwrap() * b);
        }
        delta
    }

    #[test]
    fn the_misfit_ratio_is_the_bounded_rms_on_the_rows_an_unknown_moves() {
        // Column 0 moves rows 0-3 (row 4 at 5 % of its largest entry is left out); column 1
        // moves rows 2-4. Residuals in noise units; Huber bounds 10 to k = 3.
        let jac =
            DMatrix::from_row_slice(5, 2, &[1.0, 0.0, -2.0, 0.0, 1.0, 1.0, 0.5, 1.0, 0.1, 1.0]);
        let r = [2.0, -2.0, 2.0, 2.0, 10.0];
        let m = local_misfit_ratio(&jac, &r);
        assert!((m[0] - 2.0).abs() < 1e-12, "{m:?}");
        // sqrt((4 + 4 + 9) / 3) by hand
        assert!((m[1] - (17.0f64 / 3.0).sqrt()).abs() < 1e-12, "{m:?}");
        // A fit to the noise: ratio at most 1, so no sigma is scaled.
        assert!(local_misfit_ratio(&jac, &[0.5, -1.0, 0.2, 0.9, 0.0])
            .iter()
            .all(|&x| x <= 1.0));
    }

    #[test]
    fn irls_with_few_or_many_outliers_is_the_textbook_step() {
        let mut rng = Rng(3);
        let (n, p) = (400, 5);
        let jac = DMatrix::from_fn(n, p, |_, _| rng.normal());
        for share in [0.02, 0.6] {
            // Residuals of noise size, a share of them gross (beyond Huber's k).
            let r: Vec<f64> = (0..n)
                .map(|i| {
                    rng.normal()
                        + if (i as f64) < share * n as f64 {
                            40.0
                        } else {
                            0.0
                        }
                })
                .collect();
            let (d, _) = irls_step(&jac, &r).unwrap();
            let want = irls_by_the_book(&jac, &r);
            assert!(
                (d - &want).amax() < 1e-8 * want.amax().max(1.0),
                "share {share}"
            );
        }
    }

    #[test]
    fn correlated_residuals_widen_the_sigma_to_the_true_spread() {
        // The mean of an AR(1) series (rho = 0.9, n = 400): its true variance is about
        // sigma^2 / n (1 + rho) / (1 - rho), 19 times the independent-sample figure.
        let (n, rho) = (400usize, 0.9f64);
        let mut rng = Rng(7);
        let (mut estimates, mut hac_var, mut iid_var) = (Vec::new(), 0.0, 0.0);
        let reps = 300;
        for _ in 0..reps {
            let mut x = 0.0;
            let e: Vec<f64> = (0..n)
                .map(|_| {
                    x = rho * x + (1.0 - rho * rho).sqrt() * rng.normal() * 0.1;
                    x
                })
                .collect();
            let mean = e.iter().sum::<f64>() / n as f64;
            estimates.push(mean);
            // r + J delta with J = -1: delta estimates the mean; residuals at the estimate.
            let r: Vec<f64> = e.iter().map(|v| v - mean).collect();
            let jac = DMatrix::from_element(n, 1, -1.0);
            let inv = DMatrix::from_element(1, 1, 1.0 / n as f64);
            let series = vec![("u", true); n];
            hac_var += hac_covariance(&jac, &r, &series, &inv, n, 1)[(0, 0)] / reps as f64;
            iid_var +=
                r.iter().map(|v| v * v).sum::<f64>() / (n - 1) as f64 / n as f64 / reps as f64;
        }
        let m = estimates.iter().sum::<f64>() / reps as f64;
        let true_var = estimates.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (reps - 1) as f64;
        let (hac_ratio, iid_ratio) = ((hac_var / true_var).sqrt(), (iid_var / true_var).sqrt());
        assert!(
            iid_ratio < 0.35,
            "independent-sample sigma {iid_ratio:.2} of the true spread"
        );
        assert!(
            (0.7..1.3).contains(&hac_ratio),
            "Newey-West sigma {hac_ratio:.2} of the true spread"
        );
    }

    #[test]
    fn independent_residuals_keep_the_least_squares_sigma() {
        let n = 2000;
        let mut rng = Rng(11);
        let r: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let jac = DMatrix::from_element(n, 1, -1.0);
        let inv = DMatrix::from_element(1, 1, 1.0 / n as f64);
        let series = vec![("u", true); n];
        let hac = hac_covariance(&jac, &r, &series, &inv, n, 1)[(0, 0)];
        let iid = r.iter().map(|v| v * v).sum::<f64>() / (n - 1) as f64 / n as f64;
        assert!(
            ((hac / iid).sqrt() - 1.0).abs() < 0.15,
            "{}",
            (hac / iid).sqrt()
        );
    }
}

#[cfg(test)]
mod grouping_tests {
    use super::*;

    #[test]
    fn units_are_ranked_front_to_back_and_partners_share_a_position() {
        let v = Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml").unwrap();
        let pos = unit_positions(&v);
        // TR08 by hand: six magnets a side, two halves each, front first.
        let order = ["t1", "j1", "t2", "t3", "j3", "t4"];
        for (m, name) in order.iter().enumerate() {
            for (h, half) in ["f", "b"].iter().enumerate() {
                let want = 2 * m + h;
                assert_eq!(
                    pos[format!("{name}-l{half}").as_str()],
                    want,
                    "{name}-l{half}"
                );
                assert_eq!(
                    pos[format!("{name}-r{half}").as_str()],
                    want,
                    "{name}-r{half}"
                );
            }
        }
    }

    #[test]
    fn grouped_pairs_are_out_of_each_others_reach() {
        let positions: Vec<usize> = (0..12).collect();
        let groups = difference_groups(&positions);
        // Twelve pairs one position apart, reach 3: by hand {0,7} {1,8} {2,9} {3,10} {4,11} {5} {6}.
        assert_eq!(
            groups,
            vec![
                vec![0, 7],
                vec![1, 8],
                vec![2, 9],
                vec![3, 10],
                vec![4, 11],
                vec![5],
                vec![6]
            ]
        );
        // Any order, gaps included: every pair once, members more than twice the reach apart.
        let positions = [11, 0, 5, 9, 3, 20, 14, 7];
        let groups = difference_groups(&positions);
        let mut seen: Vec<usize> = groups.iter().flatten().copied().collect();
        seen.sort();
        assert_eq!(seen, (0..positions.len()).collect::<Vec<_>>());
        for g in &groups {
            for &a in g {
                for &b in g {
                    assert!(a == b || positions[a].abs_diff(positions[b]) > 2 * DIFFERENCE_REACH);
                }
            }
        }
    }
}
