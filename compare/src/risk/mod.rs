//! Friction risk: how close each magnet end comes to its rail, measured (the sensors, offsets
//! removed), inferred (the calibrated model driven by the run's speed: the ends no sensor sees)
//! and predicted (the same line at the planned speeds), against a clearance.

use crate::calibrate::ModelSetup;
use crate::run_data::RunData;
use crate::windows::unit_x_m;
use crate::CompareError;
use guidance_model::line::SegmentKind;
use guidance_model::{SimResult, SpeedProfile, Vehicle};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

pub use crate::calibration_file::CalibrationFile;
pub use options::RiskOptions;

mod closest;
mod measured;
mod options;

pub use closest::ClearanceSpeedMethod;
use closest::{closest_points, speed_at_clearance};
use measured::corrected_unit;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Watch,
    Risk,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Watch => "watch",
            Status::Risk => "risk",
        }
    }
}

/// The smallest gap of one magnet end over one run, and where.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Closest {
    pub gap_mm: f64,
    /// Arc position of the end on the line (m) and the speed then.
    pub s_m: f64,
    pub speed_kmh: f64,
    pub t_s: f64,
    /// Where the end touches the rail in this run: times it started to, time in contact (s)
    /// and the peak contact force (N); zero when it stays clear.
    pub contact_events: u32,
    pub contact_s: f64,
    pub peak_contact_n: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct EndRisk {
    pub magnet: String,
    pub end: String,
    /// The calibrated model driven by the run's own speed.
    pub inferred: Closest,
    /// The calibrated model at each planned constant speed.
    pub predicted: Vec<(f64, Closest)>,
    /// The speed at which the end reaches the clearance, and how it was found.
    pub speed_at_clearance_kmh: Option<f64>,
    pub speed_at_clearance_how: Option<ClearanceSpeedMethod>,
    pub margin_mm: f64,
    pub status: Status,
}

#[derive(Clone, Debug, Serialize)]
pub struct UnitMeasured {
    pub unit: String,
    pub offset_mm: f64,
    /// Smallest offset-corrected sensor gap, spikes left out, where and at what speed.
    pub min_gap_mm: f64,
    pub at_s_m: f64,
    pub at_speed_kmh: f64,
    /// The calibrated model's smallest true gap at the same sensor, and the RMSE between them:
    /// the measured and inferred pictures agree when this is at the noise level.
    pub model_min_gap_mm: f64,
    pub rmse_mm: f64,
    pub spikes: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct BaselineUnit {
    pub unit: String,
    /// The stretch of line both runs covered at this unit (m).
    pub s0_m: f64,
    pub s1_m: f64,
    pub new_min_gap_mm: f64,
    pub baseline_min_gap_mm: f64,
    pub worse: bool,
}

/// End gap along the line for one run, for the fig. 19 plot.
#[derive(Clone, Debug, Default)]
pub struct EndCurve {
    pub label: String,
    /// (s of the end, gap) per magnet end, indexed like `Risk::ends`.
    pub points: Vec<Vec<(f64, f64)>>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Risk {
    pub options: RiskOptions,
    pub calibrated: bool,
    pub calibration_parameters: BTreeMap<String, f64>,
    pub ends: Vec<EndRisk>,
    pub units: Vec<UnitMeasured>,
    pub baseline: Option<Vec<BaselineUnit>>,
    pub status: Status,
    pub notes: Vec<String>,
    pub simulations: usize,
    #[serde(skip)]
    pub curves: Vec<EndCurve>,
    /// Each magnet's longitudinal position behind the front (m) and side (+1 left).
    #[serde(skip)]
    pub layout: Vec<(String, f64, f64)>,
    /// The line in plan: (arc position, x, y) every ~1 m, for the report's plan view.
    #[serde(skip)]
    pub plan: Vec<(f64, f64, f64)>,
}

/// The line's centre in plan, at most 4,001 points.
fn plan_view(line: &guidance_model::line::Line) -> Vec<(f64, f64, f64)> {
    let len = line.length();
    let n = (len.ceil() as usize).clamp(1, 4000);
    (0..=n)
        .map(|i| {
            let p = line.at(len * i as f64 / n as f64);
            (p.s, p.x, p.y)
        })
        .collect()
}

/// Arc position offset of each magnet end behind the front frame: [front, back].
fn constant_speed(
    setup: &ModelSetup,
    start_s: f64,
    kmh: f64,
) -> Result<SpeedProfile, CompareError> {
    SpeedProfile::constant_to_line_end(&setup.vehicle, &setup.line, kmh / 3.6, start_s)
        .map_err(|e| CompareError::Usage(e.to_string()))
}

fn status(margin: f64, watch: f64) -> Status {
    if margin < 0.0 {
        Status::Risk
    } else if margin < watch {
        Status::Watch
    } else {
        Status::Ok
    }
}

/// `setup` is driven by the run's measured speed and starts where the run started.
pub fn risk(
    measured: &RunData,
    setup: &ModelSetup,
    calibration: Option<&CalibrationFile>,
    opts: &RiskOptions,
    baseline: Option<(&RunData, &ModelSetup)>,
) -> Result<Risk, CompareError> {
    opts.check().map_err(CompareError::Usage)?;
    let vehicle = &setup.vehicle;
    let mut notes = Vec::new();
    if let Some(c) = calibration {
        if c.vehicle != vehicle.name {
            return Err(CompareError::Data(format!(
                "the calibration is of vehicle {:?}, the model is {:?}: calibrate this vehicle first",
                c.vehicle, vehicle.name
            )));
        }
    } else {
        notes.push("No calibration: sensor offsets and load split are the vehicle file's (run `guidance validate` and pass its calibration.json).".into());
    }
    let overrides: Vec<(String, f64)> = calibration
        .map(|c| c.parameters.iter().map(|(k, v)| (k.clone(), *v)).collect())
        .unwrap_or_default();
    let lag = calibration.map_or(0.0, |c| c.lag_s);
    let start_s = setup.start_s_m();
    if measured.speed_mps.len() < 2 {
        return Err(CompareError::Data(format!(
            "{}: the run needs a speed to place it on the line",
            measured.dir.display()
        )));
    }
    // The run must reach a curve, or nothing it measured says anything about friction there.
    let travelled = measured.distance_m.value.last().copied().unwrap_or(0.0);
    let (rear, front) = vehicle.extent_m();
    let (lo, hi) = (start_s + rear, start_s + travelled + front);
    let curved = setup
        .line
        .segments
        .iter()
        .any(|s| s.kind != SegmentKind::Straight && s.s0 < hi && s.s0 + s.length > lo);
    if !curved {
        return Err(CompareError::Data(format!(
            "{}: the run covers {lo:.1}-{hi:.1} m of line {}, which has no curve there: no friction risk to check",
            measured.dir.display(),
            setup.line.name
        )));
    }

    // Inferred (run speed) and predicted (planned speeds), in parallel.
    let mut profiles: Vec<(String, Option<f64>, SpeedProfile)> =
        vec![("run".into(), None, setup.speed.clone())];
    for &v in &opts.speeds_kmh {
        profiles.push((
            format!("{v} km/h"),
            Some(v),
            constant_speed(setup, start_s, v)?,
        ));
    }
    let sims: Vec<Result<(String, Option<f64>, Vehicle, SimResult), CompareError>> = profiles
        .into_par_iter()
        .map(|(label, v, sp)| {
            let (veh, r) = setup.simulate_result(&overrides, &sp)?;
            Ok((label, v, veh, r))
        })
        .collect();
    let sims: Vec<_> = sims.into_iter().collect::<Result<_, _>>()?;
    let (_, _, cal_vehicle, run_sim) = &sims[0];
    let model_run = RunData::from_sim(cal_vehicle, run_sim);
    let mut curves = Vec::new();
    let mut per_sim = Vec::new();
    for (label, v, veh, r) in &sims {
        let (best, pts) = closest_points(veh, r);
        curves.push(EndCurve {
            label: label.clone(),
            points: pts,
        });
        per_sim.push((*v, best));
    }
    let ends = end_risks(vehicle, &per_sim, opts);

    // Measured, per unit, against the inferred picture.
    let xs = unit_x_m(vehicle);
    let offset = |u: &str| calibration.map_or(0.0, |c| c.offset_mm(u));
    let mut units = Vec::new();
    let mut corrected: BTreeMap<String, Vec<(f64, f64, f64)>> = BTreeMap::new();
    for (k, u) in vehicle.units.iter().enumerate() {
        let Some(c) = corrected_unit(
            measured,
            &model_run,
            &u.name,
            offset(&u.name),
            lag,
            start_s,
            xs[k],
        ) else {
            notes.push(format!(
                "unit {}: no measured gap samples on the model's span",
                u.name
            ));
            continue;
        };
        let min = c
            .samples
            .iter()
            .copied()
            .fold((f64::INFINITY, f64::NAN, f64::NAN), |a, s| {
                if s.1 < a.0 {
                    (s.1, s.0, s.2)
                } else {
                    a
                }
            });
        units.push(UnitMeasured {
            unit: u.name.clone(),
            offset_mm: offset(&u.name),
            min_gap_mm: min.0,
            at_s_m: min.1,
            at_speed_kmh: min.2,
            model_min_gap_mm: c.model_min,
            rmse_mm: c.rmse,
            spikes: c.spikes,
        });
        corrected.insert(u.name.clone(), c.samples);
    }

    let mut simulations = sims.len();
    let baseline = match baseline {
        None => None,
        Some((b, b_setup)) => {
            simulations += 1;
            Some(baseline_rows(
                vehicle,
                b,
                b_setup,
                &overrides,
                &corrected,
                |u: &str| offset(u),
                lag,
                &xs,
                opts,
            )?)
        }
    };
    let mut status = ends.iter().map(|e| e.status).max().unwrap_or(Status::Ok);
    // A unit closer to the rail than in the baseline run is worth a look even where every
    // end keeps its margin.
    let worse = baseline
        .as_deref()
        .map(worse_than_baseline)
        .unwrap_or_default();
    if !worse.is_empty() {
        let said = if status == Status::Ok {
            status = Status::Watch;
            "Watch"
        } else {
            "Also"
        };
        notes.push(format!(
            "{said}: closer to the rail than in the baseline run: {}.",
            worse.join(", ")
        ));
    }
    let layout = vehicle
        .magnets
        .iter()
        .map(|m| {
            (
                m.name.clone(),
                vehicle.frame_x_m[vehicle.bodies[m.body].frame],
                m.side.sign(),
            )
        })
        .collect();
    Ok(Risk {
        options: opts.clone(),
        calibrated: calibration.is_some(),
        calibration_parameters: calibration
            .map(|c| c.parameters.clone())
            .unwrap_or_default(),
        ends,
        units,
        baseline,
        status,
        notes,
        simulations,
        curves,
        layout,
        plan: plan_view(&setup.line),
    })
}

/// The units that came closer to the rail than in the baseline, each with by how much,
/// closest first: `t1-lf (0.120 mm closer)`.
pub fn worse_than_baseline(rows: &[BaselineUnit]) -> Vec<String> {
    let mut worse: Vec<&BaselineUnit> = rows.iter().filter(|u| u.worse).collect();
    worse.sort_by(|a, b| {
        let closer = |u: &BaselineUnit| u.baseline_min_gap_mm - u.new_min_gap_mm;
        closer(b).total_cmp(&closer(a))
    });
    worse
        .iter()
        .map(|u| {
            format!(
                "{} ({:.3} mm closer)",
                u.unit,
                u.baseline_min_gap_mm - u.new_min_gap_mm
            )
        })
        .collect()
}

/// Against an earlier run of the same vehicle: per unit, over the stretch of line both runs
/// cover, the new and the old smallest offset-corrected gap, and whether the new is worse.
#[allow(clippy::too_many_arguments)]
fn baseline_rows(
    vehicle: &Vehicle,
    b: &RunData,
    b_setup: &ModelSetup,
    overrides: &[(String, f64)],
    corrected: &BTreeMap<String, Vec<(f64, f64, f64)>>,
    offset: impl Fn(&str) -> f64,
    lag: f64,
    xs: &[f64],
    opts: &RiskOptions,
) -> Result<Vec<BaselineUnit>, CompareError> {
    let (bv, br) = b_setup.simulate_result(&overrides, &b_setup.speed)?;
    let b_model = RunData::from_sim(&bv, &br);
    let b_start = b_setup.start_s_m();
    let mut rows = Vec::new();
    for (k, u) in vehicle.units.iter().enumerate() {
        let (Some(new), Some(old)) = (
            corrected.get(&u.name),
            corrected_unit(b, &b_model, &u.name, offset(&u.name), lag, b_start, xs[k]),
        ) else {
            continue;
        };
        let span = |v: &[(f64, f64, f64)]| {
            v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, s| {
                (a.0.min(s.0), a.1.max(s.0))
            })
        };
        let (a0, a1) = span(new);
        let (b0, b1) = span(&old.samples);
        let (s0, s1) = (a0.max(b0), a1.min(b1));
        if !(s1 > s0) {
            continue;
        }
        let min_in = |v: &[(f64, f64, f64)]| {
            v.iter()
                .filter(|s| s.0 >= s0 && s.0 <= s1)
                .map(|s| s.1)
                .fold(f64::INFINITY, f64::min)
        };
        let (nm, bm) = (min_in(new), min_in(&old.samples));
        rows.push(BaselineUnit {
            unit: u.name.clone(),
            s0_m: s0,
            s1_m: s1,
            new_min_gap_mm: nm,
            baseline_min_gap_mm: bm,
            worse: nm < bm - opts.baseline_tolerance_mm,
        });
    }
    Ok(rows)
}

/// Each magnet end's risk: its closest approach at the run's speed (inferred) and at each
/// planned speed (predicted, `per_sim[1..]`), the speed at which it reaches the clearance,
/// its margin and status.
fn end_risks(
    vehicle: &Vehicle,
    per_sim: &[(Option<f64>, Vec<[Closest; 2]>)],
    opts: &RiskOptions,
) -> Vec<EndRisk> {
    let mut ends = Vec::new();
    for (m, mag) in vehicle.magnets.iter().enumerate() {
        for (k, end) in guidance_model::magnet::END_NAMES.into_iter().enumerate() {
            let inferred = per_sim[0].1[m][k];
            let predicted: Vec<(f64, Closest)> = per_sim[1..]
                .iter()
                .map(|(v, b)| (v.expect("planned speed"), b[m][k]))
                .collect();
            let (speed_at, how) = speed_at_clearance(
                &predicted
                    .iter()
                    .map(|(v, c)| (*v, c.gap_mm))
                    .collect::<Vec<_>>(),
                opts.clearance_mm,
            );
            let min = predicted
                .iter()
                .map(|p| p.1.gap_mm)
                .fold(inferred.gap_mm, f64::min);
            let margin = min - opts.clearance_mm;
            ends.push(EndRisk {
                magnet: mag.name.clone(),
                end: end.into(),
                inferred,
                predicted,
                speed_at_clearance_kmh: speed_at,
                speed_at_clearance_how: how,
                margin_mm: margin,
                status: status(margin, opts.watch_mm),
            });
        }
    }

    ends
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_units_worse_than_the_baseline_are_named_closest_first() {
        let row = |unit: &str, new, old, worse| BaselineUnit {
            unit: unit.into(),
            s0_m: 0.0,
            s1_m: 1.0,
            new_min_gap_mm: new,
            baseline_min_gap_mm: old,
            worse,
        };
        let rows = [
            row("t1-lf", 9.9, 10.0, true),
            row("t2-rb", 9.0, 10.0, false),
            row("t4-lb", 9.5, 10.0, true),
        ];
        assert_eq!(
            worse_than_baseline(&rows),
            ["t4-lb (0.500 mm closer)", "t1-lf (0.100 mm closer)"]
        );
        assert!(worse_than_baseline(&rows[1..2]).is_empty());
    }

    #[test]
    fn speed_at_clearance_by_hand() {
        let p = [(25.0, 7.0), (50.0, 5.0), (75.0, 3.0), (100.0, 1.0)];
        assert_eq!(
            speed_at_clearance(&p, 4.0),
            (Some(62.5), Some(ClearanceSpeedMethod::Interpolated))
        );
        assert_eq!(
            speed_at_clearance(&p, 8.0),
            (Some(25.0), Some(ClearanceSpeedMethod::AtOrBelowLowest))
        );
        let (v, how) = speed_at_clearance(&p[..2], 4.0);
        assert_eq!(
            (v, how),
            (Some(62.5), Some(ClearanceSpeedMethod::Extrapolated))
        );
        assert_eq!(
            speed_at_clearance(&[(25.0, 7.0), (50.0, 7.5)], 3.0),
            (None, None)
        );
    }

    #[test]
    fn status_bands() {
        assert_eq!(status(-0.1, 1.0), Status::Risk);
        assert_eq!(status(0.5, 1.0), Status::Watch);
        assert_eq!(status(1.0, 1.0), Status::Ok);
    }
}
