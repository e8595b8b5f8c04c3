//! The comparison pipeline: align, estimate sensor offsets, calibrate, score every unit and
//! signal per window, and gate the scores into a verdict.

use crate::align::{estimate_lag, pair, LagEstimate, Paired, TimeMap};
use crate::calibrate::{Calibration, ModelSetup};
use crate::metrics::Scores;
use crate::offsets::{self, SensorOffset};
use crate::robust::{difference_noise, spikes, NOISE_FLOOR_CURRENT_A, NOISE_FLOOR_GAP_MM};
use crate::run_data::RunData;
use crate::thresholds::Thresholds;
use crate::trace::{uniform_grid, Trace};
use crate::windows::{event_windows, unit_x_m, EventWindow};
use crate::CompareError;
use guidance_model::vehicle::sensor_offset_key;
use guidance_model::Vehicle;
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Clone, Debug)]
pub struct CompareOptions {
    /// Parameters to calibrate by re-simulation (empty: none).
    pub calibrate: Vec<String>,
    /// Lag search window ± and step (s).
    pub max_lag_s: f64,
    pub lag_step_s: f64,
    pub thresholds: Thresholds,
    /// Run the sensitivity table of the uncalibrated parameters (one simulation each).
    pub diagnose: bool,
    /// `--calibrate auto`: add parameters from the diagnosis ranking while each lowers the
    /// cost by more than noise would (`calibrate/selection.rs`).
    pub auto: bool,
    /// The simulated run is the setup's own simulation at the vehicle file's values (validate
    /// just made it): calibration starts from it, each pair's readings moved by its first
    /// common part (which changes nothing else: the controllers see only differences), and
    /// saves that simulation.
    pub simulated_by_setup: bool,
}

impl Default for CompareOptions {
    fn default() -> Self {
        CompareOptions {
            calibrate: vec!["load_split".into()],
            max_lag_s: 2.0,
            lag_step_s: 0.02,
            thresholds: Thresholds::default(),
            diagnose: false,
            auto: false,
            simulated_by_setup: false,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Skipped {
    pub unit: String,
    pub reason: String,
}

/// Time span of one window for one unit (measured clock).
#[derive(Clone, Debug, Serialize)]
pub struct WindowSpan {
    pub name: String,
    pub t0_s: f64,
    pub t1_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SignalReport {
    /// Standard deviation of the measured signal over the run, spikes left out (its own units).
    pub measured_std: f64,
    /// The measurement's noise level: the difference-based estimate on the residuals (spikes
    /// left out), its own units; `None` with fewer than two samples.
    pub noise: Option<f64>,
    /// The run's RMSE over that noise level: about 1 for an exact model.
    pub misfit_over_noise: Option<f64>,
    /// Scores by window: `run`, each event window, `fit` and `held_out`.
    pub windows: BTreeMap<String, Scores>,
    /// Samples whose residual exceeded 8 robust sigmas (CAN spikes): left out of the scores.
    pub outliers: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct UnitReport {
    pub unit: String,
    pub offset: Option<SensorOffset>,
    pub lag_s: Option<f64>,
    /// One sigma of the unit's own lag, and whether it differs from the run's lag by more than
    /// four (combined) sigmas: a unit whose timing is not the bus's. Four, not two or three:
    /// on exact synthetic runs the units' |z| reach 2.4-3.4 (the AR(1) widening is a little
    /// short where the mismatch is smooth), and a flag must not fire on the right model.
    pub lag_sigma_s: Option<f64>,
    pub lag_differs: bool,
    /// Smallest offset-corrected measured gap, outliers left out, and the model's (mm).
    pub min_gap_measured_mm: f64,
    pub min_gap_model_mm: f64,
    /// `gap_mm_raw`, `current_a_raw` (against the simulated run as given), `gap_mm`,
    /// `current_a` (offset-corrected, against the calibrated model).
    pub signals: BTreeMap<String, SignalReport>,
    pub windows: Vec<WindowSpan>,
    pub pass: bool,
    pub failures: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Verdict {
    pub pass: bool,
    pub units_passed: usize,
    pub units_failed: usize,
    pub units_skipped: usize,
    pub reasons: Vec<String>,
}

/// Paired series kept for the plots.
#[derive(Clone, Debug, Default)]
pub struct UnitSeries {
    pub gap_raw: Paired,
    pub gap: Paired,
    pub current: Paired,
}

#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    /// Lag against the model as given, from the gaps alone (used to calibrate).
    pub first_lag: LagEstimate,
    /// Lag against the calibrated model, gaps and currents (used to score).
    pub lag: LagEstimate,
    pub offsets: Vec<SensorOffset>,
    pub calibration: Calibration,
    /// Parameters set in the calibrated model (calibrated ones and the sensor offsets).
    pub calibrated_parameters: BTreeMap<String, f64>,
    pub fit_window: String,
    pub score_window: String,
    pub event_windows: Vec<EventWindow>,
    pub units: Vec<UnitReport>,
    pub skipped: Vec<Skipped>,
    pub dropped_samples: BTreeMap<String, usize>,
    pub verdict: Verdict,
    /// Where the calibrated model could still move (`--diagnose`).
    pub diagnosis: Option<crate::diagnosis::Diagnosis>,
    /// `--calibrate auto`: the parameters chosen, step by step.
    pub selection: Option<crate::selection::Selection>,
    #[serde(skip)]
    pub series: BTreeMap<String, UnitSeries>,
    #[serde(skip)]
    pub calibrated: Option<RunData>,
    /// Where the run sits on the line, for the report's plots.
    #[serde(skip)]
    pub placement: LinePlacement,
}

/// The line's segments and the front's arc position at the run's first speed sample: what
/// places a measured instant on the line.
#[derive(Clone, Debug, Default)]
pub struct LinePlacement {
    pub start_s_m: f64,
    /// (name, start arc position m) of every segment, in order.
    pub segments: Vec<(String, f64)>,
    /// Each unit's position behind the front (m).
    pub unit_x_m: BTreeMap<String, f64>,
}

/// The line's stretch (event window) where a signal misses most, RMSE against its noise:
/// "T1 (RMSE 0.412, 8.3x noise)"; the run, fit and held-out windows are not stretches.
fn worst_window(s: &SignalReport) -> Option<String> {
    let noise = s.noise?;
    s.windows
        .iter()
        .filter(|(name, _)| !["run", "fit", "held_out"].contains(&name.as_str()))
        .max_by(|a, b| a.1.error.rmse.total_cmp(&b.1.error.rmse))
        .map(|(name, w)| {
            format!(
                "{name} (RMSE {:.3}, {:.1}x noise)",
                w.error.rmse,
                w.error.rmse / noise
            )
        })
}

fn std_dev(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    if v.is_empty() {
        return 0.0;
    }
    let m = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt()
}

/// Scores one signal in one time window: error statistics on the measured instants, ISO on a
/// uniform grid at the measured median interval.
fn score_window(
    measured: &Trace,
    simulated: &Trace,
    map: &TimeMap,
    paired: &Paired,
    shift: f64,
    t0: f64,
    t1: f64,
) -> Option<Scores> {
    let idx: Vec<usize> = (0..paired.len())
        .filter(|&k| paired.t_s[k] >= t0 && paired.t_s[k] <= t1)
        .collect();
    if idx.len() < 3 {
        return None;
    }
    let m: Vec<f64> = idx.iter().map(|&k| paired.measured[k] - shift).collect();
    let s: Vec<f64> = idx.iter().map(|&k| paired.simulated[k] - shift).collect();
    // The ISO rating is taken on the uniform grid below, not on these irregular instants.
    let mut out = Scores {
        error: crate::metrics::error_stats(&m, &s).ok()?,
        iso: None,
    };
    let (a, b) = (paired.t_s[idx[0]], paired.t_s[*idx.last().unwrap()]);
    let dt = crate::iso18571::grid_interval(a, b, measured.median_interval());
    let mut gm = Vec::new();
    let mut gs = Vec::new();
    for t in uniform_grid(a, b, dt) {
        if let (Some(x), Some(y)) = (
            measured.at(t),
            map.sim_time(t).and_then(|ts| simulated.at(ts)),
        ) {
            gm.push(x - shift);
            gs.push(y - shift);
        }
    }
    out.iso = crate::iso18571::rate(&gm, &gs).ok();
    Some(out)
}

/// A unit's sensor offset in the model as simulated (mm).
fn simulated_offset_mm(vehicle: &Vehicle, unit: &str) -> f64 {
    vehicle.sensor_offset_m[vehicle.unit_index(unit).expect("vehicle unit")] * 1e3
}

/// `simulated` as the model with each pair's sensor offsets at (common `c`, difference as
/// simulated): both readings of the pair moved by `c` less the simulated common part.
fn with_common_parts(
    simulated: &RunData,
    pairs: &[(String, String, f64, f64)],
    vehicle: &Vehicle,
) -> RunData {
    let mut run = simulated.clone();
    for (l, r, c, _) in pairs {
        let shift = c - 0.5 * (simulated_offset_mm(vehicle, l) + simulated_offset_mm(vehicle, r));
        for u in [l, r] {
            if let Some(t) = run.units.get_mut(u) {
                t.gap_mm.value.iter_mut().for_each(|v| *v += shift);
            }
        }
    }
    run
}

/// A unit's own lag against the run's, beyond four sigmas of both.
fn lag_differs(lag: &LagEstimate, unit: &str) -> bool {
    match (lag.per_unit_s.get(unit), lag.per_unit_sigma_s.get(unit)) {
        (Some(l), Some(s)) if s.is_finite() => {
            let both = (s * s + lag.sigma_s.min(1e3).powi(2)).sqrt();
            (l - lag.lag_s).abs() > 4.0 * both
        }
        _ => false,
    }
}

/// The comparison, stage by stage: [`select_units`], [`check_overlap`], the first lag,
/// [`first_pair_offsets`], [`fit_samples`], the calibration ([`crate::calibrate::search`], then
/// the selection or [`crate::calibrate::Searched::conclude`]; and `--diagnose`), the lag again,
/// [`score_unit`] for each unit, [`verdict`].
pub fn compare(
    measured: &RunData,
    simulated: &RunData,
    model: &ModelSetup,
    opts: &CompareOptions,
    mut progress: impl FnMut(&str),
) -> Result<Comparison, CompareError> {
    let vehicle = &model.vehicle;
    for (what, r) in [("measured", measured), ("simulated", simulated)] {
        if r.units.values().all(|u| u.gap_mm.is_empty()) {
            return Err(CompareError::Data(format!(
                "{} run {}: no unit samples",
                what,
                r.dir.display()
            )));
        }
        if r.speed_mps.len() < 2 {
            return Err(CompareError::Data(format!(
                "{} run {}: needs at least two speed samples to align in distance",
                what,
                r.dir.display()
            )));
        }
    }
    let (names, skipped) = select_units(measured, simulated, vehicle);
    check_overlap(measured, simulated, &names)?;

    progress("align");
    let first_lag = estimate_lag(
        measured,
        simulated,
        &names,
        opts.max_lag_s,
        opts.lag_step_s,
        false,
    );
    let map = TimeMap::new(measured, simulated, first_lag.lag_s);

    progress("sensor offsets");
    let pair_init = first_pair_offsets(measured, simulated, &map, vehicle, &names);

    // Fit on the first half of the distance, score on the rest.
    let total = measured.distance_m.value.last().copied().unwrap_or(0.0);
    let t_split = measured
        .distance_m
        .first_time_at(0.5 * total)
        .unwrap_or(measured.speed_mps.t_first())
        + first_lag.lag_s;
    let (samples, stride) = fit_samples(measured, simulated, &map, &names, t_split);
    let fit = crate::calibrate::FitSamples::new(samples, measured, first_lag.lag_s, stride);
    let first = opts
        .simulated_by_setup
        .then(|| with_common_parts(simulated, &pair_init, vehicle));
    // With `--calibrate auto` the base fit's search is handed to the selection, which
    // concludes it only where it is the answer or a trial needs its held-out columns.
    let first = first.map(crate::calibrate::PartRun::whole);
    let base = crate::calibrate::search(
        model,
        &pair_init,
        &opts.calibrate,
        &fit,
        first,
        &[],
        None,
        &mut progress,
    )?;
    let mut calibrated_names = opts.calibrate.clone();
    let (selection, (calibration, calibrated_values, calibrated)) = if opts.auto {
        let (s, c, v, run, names) =
            crate::selection::select(model, base, &opts.calibrate, &fit, &mut progress)?;
        calibrated_names = names;
        (Some(s), (c, v, run))
    } else {
        let (c, v, run, _) = base.conclude(model, &fit, None)?;
        (None, (c, v, run))
    };
    let diagnosis = if opts.diagnose {
        progress("diagnosis: one simulation per uncalibrated parameter");
        Some(crate::diagnosis::diagnose(
            model,
            &calibrated_values,
            &calibrated_names,
            &fit,
            &calibrated,
            false,
        )?)
    } else {
        None
    };

    progress("align again");
    // The lag again, now the model carries offsets and calibration: the currents count too.
    let mut lag = estimate_lag(
        measured,
        &calibrated,
        &names,
        opts.max_lag_s,
        opts.lag_step_s,
        true,
    );
    // Where the calibrated model still misses by more than the noise, the lag's curvature
    // sigma (the noise's alone) is scaled by the misfit ratio, as each offset's is: sqrt(2 x
    // the mean robust misfit per sample at the lag), 1 for a model that fits to the noise.
    lag.misfit_ratio = (2.0 * lag.misfit).sqrt().max(1.0);
    if lag.sigma_s.is_finite() {
        lag.sigma_s *= lag.misfit_ratio;
    }

    progress("score");
    let final_offsets = offsets::from_pairs(&calibration.pairs, &names);
    let calibrated_parameters: BTreeMap<String, f64> = calibrated_values.into_iter().collect();
    let windows_def = event_windows(&model.line);
    let scoring = Scoring {
        measured,
        simulated,
        calibrated: &calibrated,
        model,
        map: TimeMap::new(measured, simulated, lag.lag_s),
        map_cal: TimeMap::new(measured, &calibrated, lag.lag_s),
        lag: &lag,
        unit_x_m: unit_x_m(vehicle),
        windows: &windows_def,
        // The run's span as the fit window's: at the first lag.
        t_run: (
            measured.speed_mps.t_first(),
            measured.speed_mps.t_last() + first_lag.lag_s,
        ),
        t_split,
        offsets: &final_offsets,
        calibrated_parameters: &calibrated_parameters,
        thresholds: &opts.thresholds,
    };
    // Each unit's score is its own (ISO 18571 on each signal and window): on every core, in
    // vehicle order.
    let scored: Vec<_> = {
        use rayon::prelude::*;
        names.par_iter().map(|u| score_unit(&scoring, u)).collect()
    };
    let mut units = Vec::new();
    let mut series = BTreeMap::new();
    for (u, (report, s)) in names.iter().zip(scored) {
        units.push(report);
        series.insert(u.clone(), s);
    }
    let verdict = verdict(&units, skipped.len(), &opts.thresholds);
    let mut dropped_samples = measured.dropped.clone();
    for (k, v) in &simulated.dropped {
        dropped_samples.insert(format!("simulated {k}"), *v);
    }
    Ok(Comparison {
        first_lag,
        lag,
        offsets: final_offsets,
        calibration,
        calibrated_parameters,
        fit_window: format!(
            "first half of the distance: t < {:.1} s ({:.0} m of {:.0} m)",
            t_split,
            0.5 * total,
            total
        ),
        score_window: format!("held-out second half: t >= {t_split:.1} s"),
        event_windows: windows_def,
        units,
        skipped,
        dropped_samples,
        verdict,
        series,
        calibrated: Some(calibrated),
        diagnosis,
        selection,
        placement: LinePlacement {
            start_s_m: model.start_s_m(),
            segments: model
                .line
                .segments
                .iter()
                .map(|g| (g.name.clone(), g.s0))
                .collect(),
            unit_x_m: vehicle
                .units
                .iter()
                .zip(unit_x_m(vehicle))
                .map(|(u, x)| (u.name.clone(), x))
                .collect(),
        },
    })
}

/// The vehicle's units with at least 3 gap samples in both runs, in vehicle order; every other
/// unit (and a measured unit the vehicle does not have) skipped with its reason.
pub fn select_units(
    measured: &RunData,
    simulated: &RunData,
    vehicle: &Vehicle,
) -> (Vec<String>, Vec<Skipped>) {
    let mut skipped = Vec::new();
    let mut names = Vec::new();
    for u in &vehicle.units {
        let reason = match (measured.units.get(&u.name), simulated.units.get(&u.name)) {
            (Some(m), Some(s)) if m.gap_mm.len() >= 3 && s.gap_mm.len() >= 3 => {
                names.push(u.name.clone());
                continue;
            }
            (None, _) => "no samples in the measured run".to_string(),
            (_, None) => "no samples in the simulated run".to_string(),
            _ => "fewer than 3 gap samples".to_string(),
        };
        skipped.push(Skipped {
            unit: u.name.clone(),
            reason,
        });
    }
    for name in measured.units.keys() {
        if vehicle.unit_index(name).is_none() {
            skipped.push(Skipped {
                unit: name.clone(),
                reason: format!("not a unit of vehicle {}", vehicle.name),
            });
        }
    }
    (names, skipped)
}

/// The measured run must travel within the simulated one: some unit pairs samples at zero lag.
fn check_overlap(
    measured: &RunData,
    simulated: &RunData,
    names: &[String],
) -> Result<(), CompareError> {
    let map0 = TimeMap::new(measured, simulated, 0.0);
    let overlap = names
        .iter()
        .any(|u| pair(&measured.units[u].gap_mm, &simulated.units[u].gap_mm, &map0).len() >= 3);
    if overlap {
        return Ok(());
    }
    Err(CompareError::Data(format!(
        "no overlap: the measured run ({:.1}-{:.1} s, {:.1} m) and the simulated run ({:.1}-{:.1} s, {:.1} m) share no unit samples",
        measured.speed_mps.t_first(),
        measured.speed_mps.t_last(),
        measured.distance_m.value.last().copied().unwrap_or(0.0),
        simulated.speed_mps.t_first(),
        simulated.speed_mps.t_last(),
        simulated.distance_m.value.last().copied().unwrap_or(0.0),
    )))
}

/// First estimate per left/right pair (left, right, common part, difference; mm): the common
/// part from the gap residuals (either reading shows it: the controller balances them), the
/// difference the simulation already carries. A pair with one unit missing still has its
/// offsets fitted: the missing sensor still steers the controller.
pub fn first_pair_offsets(
    measured: &RunData,
    simulated: &RunData,
    map: &TimeMap,
    vehicle: &Vehicle,
    names: &[String],
) -> Vec<(String, String, f64, f64)> {
    let mut pair_init = Vec::new();
    for u in vehicle
        .units
        .iter()
        .filter(|u| vehicle.magnets[u.magnet].side == guidance_model::vehicle::Side::Left)
    {
        let (l, r) = (&u.name, &vehicle.units[u.partner].name);
        if !(names.contains(l) || names.contains(r)) {
            continue;
        }
        let g: Vec<f64> = [l, r]
            .iter()
            .filter_map(|u| offsets::gap_residual(measured, simulated, map, u))
            .map(|e| e.value)
            .collect();
        if g.is_empty() {
            continue;
        }
        let (ol, or) = (
            simulated_offset_mm(vehicle, l),
            simulated_offset_mm(vehicle, r),
        );
        let g_mean = g.iter().sum::<f64>() / g.len() as f64;
        pair_init.push((l.clone(), r.clone(), g_mean + 0.5 * (ol + or), ol - or));
    }
    pair_init
}

/// The calibration's samples: every unit's gaps and currents, each scaled by its robust noise
/// level against the model as given, CAN spikes left out; those from `t_split` on held out.
/// Returns them with the stride they were thinned by (1 up to [`MAX_FIT_SAMPLES`]).
pub fn fit_samples(
    measured: &RunData,
    simulated: &RunData,
    map: &TimeMap,
    names: &[String],
    t_split: f64,
) -> (Vec<crate::calibrate::FitSample>, usize) {
    // Every series' samples first, then every `stride`-th of each kept: the calibration's
    // Jacobians hold a row per sample and unknown, so a long run's would outgrow memory.
    let mut series = Vec::new();
    for u in names {
        let unit_name: std::sync::Arc<str> = u.as_str().into();
        for (is_gap, mt, st) in [
            (true, &measured.units[u].gap_mm, &simulated.units[u].gap_mm),
            (
                false,
                &measured.units[u].current_a,
                &simulated.units[u].current_a,
            ),
        ] {
            let p = pair(mt, st, map);
            let r = p.residuals();
            let Some(noise) = difference_noise(&r) else {
                continue;
            };
            let scale = noise.max(if is_gap {
                NOISE_FLOOR_GAP_MM
            } else {
                NOISE_FLOOR_CURRENT_A
            });
            let spike = if is_gap {
                spikes(&r, scale)
            } else {
                vec![false; r.len()]
            };
            let kept: Vec<crate::calibrate::FitSample> = (0..p.len())
                .filter(|&k| !spike[k])
                .map(|k| crate::calibrate::FitSample {
                    unit: unit_name.clone(),
                    is_gap,
                    t_s: p.t_s[k],
                    value: p.measured[k],
                    scale,
                    held_out: p.t_s[k] >= t_split,
                })
                .collect();
            series.push(kept);
        }
    }
    // Each series keeps ceil(len / stride) samples: the least stride whose sum fits.
    let kept = |stride: usize| -> usize { series.iter().map(|s| s.len().div_ceil(stride)).sum() };
    let total: usize = series.iter().map(Vec::len).sum();
    let mut stride = total.div_ceil(MAX_FIT_SAMPLES).max(1);
    while kept(stride) > MAX_FIT_SAMPLES {
        stride += 1;
    }
    let samples = series
        .into_iter()
        .flat_map(|s| s.into_iter().step_by(stride))
        .collect();
    (samples, stride)
}

/// Most measured samples the calibration fits (fit and held-out parts together): a run at
/// the sample's bus rate (24 units every 100-200 ms, gap and current: 48 series at 5-10 Hz)
/// reaches it after 9-17 minutes. Beyond it every series is thinned to every k-th sample: its sigmas are those of
/// the thinned set (wider, never too narrow), and its Jacobians stay near 50 MB.
pub const MAX_FIT_SAMPLES: usize = 250_000;

/// What scoring a unit needs: the runs, their time maps at the final lag, the windows and gates.
pub struct Scoring<'a> {
    pub measured: &'a RunData,
    pub simulated: &'a RunData,
    pub calibrated: &'a RunData,
    pub model: &'a ModelSetup,
    /// Measured to simulated, and to calibrated, at the final lag.
    pub map: TimeMap<'a>,
    pub map_cal: TimeMap<'a>,
    pub lag: &'a LagEstimate,
    /// Each unit's position along the vehicle (m), in vehicle order.
    pub unit_x_m: Vec<f64>,
    pub windows: &'a [EventWindow],
    /// The run's span and the fit/held-out split (measured clock, lag added).
    pub t_run: (f64, f64),
    pub t_split: f64,
    pub offsets: &'a [SensorOffset],
    pub calibrated_parameters: &'a BTreeMap<String, f64>,
    pub thresholds: &'a Thresholds,
}

/// One unit's scores in every window (raw and calibrated gap and current), its noise levels,
/// its gates' failures, and the paired series for the plots.
pub fn score_unit(c: &Scoring, u: &str) -> (UnitReport, UnitSeries) {
    let (mu, su, cu) = (
        &c.measured.units[u],
        &c.simulated.units[u],
        &c.calibrated.units[u],
    );
    let lag = c.lag;
    let o_model = c
        .calibrated_parameters
        .get(&sensor_offset_key(u))
        .copied()
        .unwrap_or(0.0);
    let (t_lo, t_hi) = c.t_run;
    let mut spans = vec![WindowSpan {
        name: "run".into(),
        t0_s: t_lo,
        t1_s: t_hi,
    }];
    let x = c.unit_x_m[c.model.vehicle.unit_index(u).expect("vehicle unit")];
    for w in c.windows {
        let at = |s_m: f64| {
            c.measured
                .distance_m
                .first_time_at(s_m - c.model.start_s_m() - x)
        };
        if let (Some(a), Some(b)) = (at(w.s0_m), at(w.s1_m)) {
            spans.push(WindowSpan {
                name: w.name.clone(),
                t0_s: a + lag.lag_s,
                t1_s: b + lag.lag_s,
            });
        }
    }
    spans.push(WindowSpan {
        name: "fit".into(),
        t0_s: t_lo,
        t1_s: c.t_split,
    });
    spans.push(WindowSpan {
        name: "held_out".into(),
        t0_s: c.t_split,
        t1_s: t_hi,
    });
    let gap_raw = pair(&mu.gap_mm, &su.gap_mm, &c.map);
    let gap = pair(&mu.gap_mm, &cu.gap_mm, &c.map_cal);
    let current_raw = pair(&mu.current_a, &su.current_a, &c.map);
    let current = pair(&mu.current_a, &cu.current_a, &c.map_cal);
    let mut signals = BTreeMap::new();
    let mut min_meas = f64::INFINITY;
    for (key, st, p, shift, m) in [
        ("gap_mm_raw", &su.gap_mm, &gap_raw, 0.0, &c.map),
        ("gap_mm", &cu.gap_mm, &gap, o_model, &c.map_cal),
        ("current_a_raw", &su.current_a, &current_raw, 0.0, &c.map),
        ("current_a", &cu.current_a, &current, 0.0, &c.map_cal),
    ] {
        // Single-frame CAN spikes are counted and left out of the scores: one bad frame
        // must not fail a unit.
        let spike = spikes(&p.residuals(), 1e-6);
        let outliers = spike.iter().filter(|s| **s).count();
        let clean = p.without(&spike);
        let clean_trace = Trace {
            t_s: clean.t_s.as_slice().into(),
            value: clean.measured.clone(),
        };
        if key == "gap_mm" {
            for v in &clean.measured {
                min_meas = min_meas.min(v - shift);
            }
        }
        let mut w = BTreeMap::new();
        for span in &spans {
            if let Some(s) = score_window(&clean_trace, st, m, &clean, shift, span.t0_s, span.t1_s)
            {
                w.insert(span.name.clone(), s);
            }
        }
        let floor = if key.starts_with("gap") {
            NOISE_FLOOR_GAP_MM
        } else {
            NOISE_FLOOR_CURRENT_A
        };
        let noise = difference_noise(&clean.residuals()).map(|n| n.max(floor));
        let misfit_over_noise = match (w.get("run"), noise) {
            (Some(s), Some(n)) => Some(s.error.rmse / n),
            _ => None,
        };
        signals.insert(
            key.to_string(),
            SignalReport {
                measured_std: std_dev(&clean.measured),
                noise,
                misfit_over_noise,
                windows: w,
                outliers,
            },
        );
    }
    let min_model = cu.gap_mm.value.iter().fold(f64::INFINITY, |a, b| a.min(*b)) - o_model;
    let failures = gate_failures(&signals, c.thresholds);
    let report = UnitReport {
        unit: u.to_string(),
        offset: c.offsets.iter().find(|o| o.unit == u).cloned(),
        lag_s: lag.per_unit_s.get(u).copied(),
        lag_sigma_s: lag
            .per_unit_sigma_s
            .get(u)
            .copied()
            .filter(|s| s.is_finite()),
        lag_differs: lag_differs(lag, u),
        min_gap_measured_mm: min_meas,
        min_gap_model_mm: min_model,
        signals,
        windows: spans,
        pass: failures.is_empty(),
        failures,
    };
    (
        report,
        UnitSeries {
            gap_raw,
            gap,
            current,
        },
    )
}

/// Each failed gate of a unit's calibrated gap and current over the run, with where the
/// signal fits worst.
fn gate_failures(signals: &BTreeMap<String, SignalReport>, thresholds: &Thresholds) -> Vec<String> {
    let mut failures = Vec::new();
    for (key, gates) in [
        ("gap_mm", &thresholds.gap_mm),
        ("current_a", &thresholds.current_a),
    ] {
        match signals
            .get(key)
            .and_then(|s| s.windows.get("run").map(|w| (s, w)))
        {
            Some((s, w)) => {
                let level = crate::thresholds::SignalLevel {
                    std: s.measured_std,
                    noise: s.noise,
                };
                let worst = worst_window(s);
                for f in gates.failures(w, level) {
                    failures.push(match &worst {
                        Some(where_) => format!("{key}: {f}; worst on {where_}"),
                        None => format!("{key}: {f}"),
                    });
                }
            }
            None => failures.push(format!("{key}: not scored (no overlapping samples)")),
        }
    }
    failures
}

/// The run passes when every scored unit passes and no more units were skipped than allowed.
pub fn verdict(units: &[UnitReport], skipped: usize, thresholds: &Thresholds) -> Verdict {
    let failed = units.iter().filter(|u| !u.pass).count();
    let mut reasons = Vec::new();
    if failed > 0 {
        reasons.push(format!(
            "{failed} of {} units fail their gates: {}",
            units.len(),
            units
                .iter()
                .filter(|u| !u.pass)
                .map(|u| u.unit.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if skipped > thresholds.max_skipped_units {
        reasons.push(format!(
            "{skipped} units skipped (allowed: {})",
            thresholds.max_skipped_units
        ));
    }
    Verdict {
        pass: reasons.is_empty(),
        units_passed: units.len() - failed,
        units_failed: failed,
        units_skipped: skipped,
        reasons,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_data::UnitTraces;
    use std::sync::Arc;

    /// Two units on a straight run at 10 m/s, sampled every `dt_s` for `n` samples; the
    /// measured readings carry a deterministic noise (a linear congruential sequence).
    fn runs(n: usize, dt_s: f64) -> (RunData, RunData) {
        let t: Arc<[f64]> = (0..n).map(|k| k as f64 * dt_s).collect();
        let mut state = 12345u64;
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.1
        };
        let mut make = |noisy: bool| {
            let mut units = BTreeMap::new();
            for u in ["a-lf", "a-rf"] {
                let mut trace = |base: f64| Trace {
                    t_s: t.clone(),
                    value: (0..n)
                        .map(|_| base + if noisy { noise() } else { 0.0 })
                        .collect(),
                };
                let gap_mm = trace(10.0);
                let current_a = trace(20.0);
                units.insert(u.to_string(), UnitTraces { gap_mm, current_a });
            }
            let speed_mps = Trace {
                t_s: t.clone(),
                value: vec![10.0; n],
            };
            RunData {
                dir: Default::default(),
                distance_m: speed_mps.integral(),
                units,
                speed_mps,
                manifest: None,
                dropped: BTreeMap::new(),
                extremes: None,
            }
        };
        (make(true), make(false))
    }

    #[test]
    fn a_long_run_is_thinned_to_the_cap_and_a_short_one_kept_whole() {
        let names = vec!["a-lf".to_string(), "a-rf".to_string()];
        // 4 series of 80,000 samples: 320,000, above the cap, so every 2nd is fitted.
        let (m, s) = runs(80_000, 0.1);
        let map = TimeMap::new(&m, &s, 0.0);
        let split = 4000.0;
        let (fit, stride) = fit_samples(&m, &s, &map, &names, split);
        assert_eq!(stride, 2);
        assert!(fit.len() <= MAX_FIT_SAMPLES, "{}", fit.len());
        // Each series keeps every 2nd of its samples, in time order: about 40,000 each.
        for u in &names {
            for gap in [true, false] {
                let t: Vec<f64> = fit
                    .iter()
                    .filter(|f| &*f.unit == u && f.is_gap == gap)
                    .map(|f| f.t_s)
                    .collect();
                assert!(
                    (39_900..=40_000).contains(&t.len()),
                    "{u} {gap}: {}",
                    t.len()
                );
                assert!(t.windows(2).all(|w| w[1] > w[0]));
                // The time step of a series is twice the bus's (a spike dropped makes one wider).
                let steps = t.windows(2).filter(|w| (w[1] - w[0] - 0.2).abs() < 1e-9);
                assert!(steps.count() >= t.len() - 100);
            }
        }
        // Held out: the samples at or after the split time, thinned alike.
        assert!(fit.iter().all(|f| f.held_out == (f.t_s >= split)));
        let held = fit.iter().filter(|f| f.held_out).count() as f64;
        assert!((held / fit.len() as f64 - 0.5).abs() < 0.01);
        // A short run: every sample (less the gap spikes, none in this noise) fitted.
        let (m, s) = runs(5_000, 0.1);
        let map = TimeMap::new(&m, &s, 0.0);
        let (fit, stride) = fit_samples(&m, &s, &map, &names, 250.0);
        assert_eq!(stride, 1);
        let n = fit.len();
        assert!((19_900..=20_000).contains(&n), "{n}");
    }
}
