//! What the calibration simulates (`ModelSetup`), the samples it fits and what it reports.

use crate::run_data::RunData;
use crate::trace::Trace;
use crate::CompareError;
use guidance_model::{simulate, Line, SimConfig, SpeedProfile, Vehicle};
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
        Ok(self.simulate_part(overrides, None)?.data)
    }

    pub(super) fn count_simulation(&self) {
        self.simulations.fetch_add(1, Ordering::Relaxed);
    }

    pub(super) fn with_overrides(
        &self,
        overrides: &[(String, f64)],
    ) -> Result<Vehicle, CompareError> {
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

pub(super) fn yes() -> bool {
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
    /// Shared by the unit's samples (a one-hour run has over a million).
    pub unit: std::sync::Arc<str>,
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
    /// Every `stride`-th measured sample of each series is fitted (1: all of them; see
    /// [`crate::compare::MAX_FIT_SAMPLES`]).
    pub stride: usize,
    /// Each sample's simulated instant, for runs of this distance trace: every re-simulation
    /// of one setup travels the same profile, so the time map is found once, not per run.
    sim_times: std::sync::OnceLock<(Trace, Vec<Option<f64>>)>,
}

impl<'a> FitSamples<'a> {
    pub fn new(samples: Vec<FitSample>, measured: &'a RunData, lag_s: f64, stride: usize) -> Self {
        FitSamples {
            samples,
            measured,
            lag_s,
            stride,
            sim_times: Default::default(),
        }
    }

    fn times_for(&self, run: &RunData) -> Vec<Option<f64>> {
        let m = crate::align::TimeMap::new(self.measured, run, self.lag_s);
        self.samples.iter().map(|f| m.sim_time(f.t_s)).collect()
    }

    /// The latest simulated instant a fit sample (not held out) reads in `run`: a run that
    /// ends a little after it gives every fit residual.
    pub fn fit_end_s(&self, run: &RunData) -> Option<f64> {
        self.times_for(run)
            .iter()
            .zip(&self.samples)
            .filter(|(_, f)| !f.held_out)
            .filter_map(|(t, _)| *t)
            .reduce(f64::max)
    }

    /// The residuals of the fit part alone (the held-out samples left out), in sample order:
    /// the rows of a calibration's fit Jacobian and of the diagnosis's columns.
    pub fn fit_part_residuals(&self, run: &RunData) -> Vec<f64> {
        self.residuals(run)
            .into_iter()
            .zip(&self.samples)
            .filter(|(_, s)| !s.held_out)
            .map(|(r, _)| r)
            .collect()
    }

    pub fn residuals(&self, run: &RunData) -> Vec<f64> {
        let (distance, cached) = self
            .sim_times
            .get_or_init(|| (run.distance_m.clone(), self.times_for(run)));
        let own;
        // A paused run's distance is the beginning of the whole run's: its rows map to the
        // same instants, and those past its end read nothing from it either way.
        let n = run.distance_m.len();
        let bits = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        let begins = n <= distance.len()
            && bits(&run.distance_m.t_s, &distance.t_s[..n])
            && bits(&run.distance_m.value, &distance.value[..n]);
        let times = if begins {
            cached
        } else {
            own = self.times_for(run);
            &own
        };
        self.samples
            .iter()
            .zip(times)
            .map(|(f, t)| {
                let tr = match run.units.get(&*f.unit) {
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
    /// Every `sample_stride`-th measured sample of each series was fitted (a long run's are
    /// thinned, see [`crate::compare::MAX_FIT_SAMPLES`]).
    #[serde(default = "one")]
    pub sample_stride: usize,
}

fn one() -> usize {
    1
}

impl Calibration {
    /// Each pair's names, common offset and difference: where a later fit starts.
    pub fn pair_starts(&self) -> Vec<(String, String, f64, f64)> {
        self.pairs
            .iter()
            .map(|q| {
                (
                    q.left.clone(),
                    q.right.clone(),
                    q.common_mm,
                    q.difference_mm,
                )
            })
            .collect()
    }
}

/// A posterior sigma above this share of the prior's: the run did not identify the parameter.
pub const IDENTIFIED_BELOW: f64 = 0.7;
