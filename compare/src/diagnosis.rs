//! Where to look when the calibrated model still misfits: the local sensitivity of the robust
//! cost to each parameter of the vehicle file that was not calibrated.
//!
//! One simulation per parameter (in parallel), a step from the calibrated model, gives the
//! Jacobian column J of the fit residuals (noise units). With the Huber weights w of the
//! calibrated residuals r, a one-parameter Gauss-Newton fit moves the parameter by
//! -(J'Wr)/(J'WJ) and lowers the cost by (J'Wr)^2 / (2 J'WJ): the table ranks by that
//! reduction. It is local (one linear step), so it says where to look, not what is true;
//! `--calibrate NAME` then fits the parameter properly.
//!
//! The fit samples are the run's first half (by distance), so each simulation pauses at the
//! last of them ([`ModelSetup::simulate_part`]): the same fit residuals, bit for bit, for
//! about half a run's time. `--calibrate auto` keeps the leading candidate's paused run: its
//! trial, the first, starts its Jacobian with it.

use crate::calibrate::{fd_step, huber_cost, huber_weight, FitSamples, ModelSetup, PartRun};
use crate::CompareError;
use guidance_model::vehicle::sensor_offset_unit;
use rayon::prelude::*;
use serde::Serialize;

/// Parameters the diagnosis leaves alone: constants of nature and of the layout, not model
/// properties a test could get wrong.
const FIXED: [&str; 3] = ["gravity_mps2", "frame_spacing_m", "nominal_gap_m"];

#[derive(Clone, Debug, Serialize)]
pub struct Sensitivity {
    pub parameter: String,
    pub unit: String,
    pub value: f64,
    /// The value a one-parameter fit (one Gauss-Newton step) would set.
    pub suggested: f64,
    /// The robust cost that step would remove, as a fraction of the calibrated cost.
    pub cost_reduction: f64,
    /// Why it was not simulated: the calibrated run never reached the threshold past which it
    /// acts, so a step of it changes nothing (its reduction is exactly 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_exercised: Option<String>,
}

impl Sensitivity {
    /// A parameter whose step removes nothing: its value is its own suggestion.
    fn unmoved(parameter: &str, unit: &str, value: f64, not_exercised: Option<String>) -> Self {
        Sensitivity {
            parameter: parameter.to_string(),
            unit: unit.to_string(),
            value,
            suggested: value,
            cost_reduction: 0.0,
            not_exercised,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Diagnosis {
    /// Ranked, largest reduction first.
    pub parameters: Vec<Sensitivity>,
    pub cost: f64,
    pub simulations: usize,
    /// The share of the run each of its simulations covered.
    pub run_share: f64,
    /// Each ranked parameter's Jacobian column on the fit rows (noise units per unit of the
    /// parameter), where asked for: `--calibrate auto` forecasts from it what a candidate adds
    /// to the parameters chosen before it, with no simulation.
    #[serde(skip)]
    pub columns: std::collections::BTreeMap<String, Vec<f32>>,
    /// The leading candidate's run (where columns are kept and the run is short enough), with
    /// the overrides it ran with: the selection's first trial starts from the same estimate,
    /// and its Jacobian takes it as the candidate's column. A later trial starts elsewhere.
    #[serde(skip)]
    pub leading_run: Option<LeadingRun>,
}

/// A candidate's paused run: its name, the overrides it ran with, the run.
pub type LeadingRun = (String, Vec<(String, f64)>, PartRun);

/// Why stepping `name` by `h` (to `value + h`) changes no evaluation of the calibrated run
/// (`extremes`: what its evaluations came closest to; `value_of`: the calibrated model's
/// parameters), where that is sure: the parameter acts only past a threshold the run never
/// reached, and the branch that would use it is taken on the same state either way, so the
/// stepped run is the calibrated one bit for bit. `None`: simulate it.
fn unexercised(
    name: &str,
    value: f64,
    h: f64,
    vehicle: &guidance_model::Vehicle,
    extremes: Option<&guidance_model::Extremes>,
    value_of: impl Fn(&str) -> Option<f64>,
) -> Option<&'static str> {
    use guidance_model::vehicle::SecondarySprings;
    if name == "secondary_longitudinal_n_per_m"
        && vehicle.secondary_springs == SecondarySprings::AlongRod
    {
        return Some(
            "the secondary springs act along the pendulum rods (no longitudinal stiffness)",
        );
    }
    let e = extremes?;
    // A magnet end is in contact below the skid clearance (`system.rs`).
    const OFF_RAIL: &str = "no magnet end came within the skid clearance";
    let off_rail = |clearance: f64| e.closest_end_gap_m >= clearance;
    match name {
        "contact_stiffness_n_per_m" | "contact_damping_ns_per_m" | "friction_coefficient"
            if off_rail(value_of("skid_clearance_m")?) =>
        {
            Some(OFF_RAIL)
        }
        "skid_clearance_m" if h > 0.0 && off_rail(value + h) => Some(OFF_RAIL),
        // The limit raised: still never reached.
        "chopper_limit_v" if h > 0.0 && e.peak_demand_v < value => {
            Some("the control law never asked for the chopper's limit")
        }
        _ => None,
    }
}

/// The sensitivity table around the calibrated model (`calibrated`: its overrides).
pub fn diagnose(
    setup: &ModelSetup,
    calibrated: &[(String, f64)],
    calibrated_names: &[String],
    fit: &FitSamples,
    calibrated_run: &crate::RunData,
    keep_columns: bool,
) -> Result<Diagnosis, CompareError> {
    let r = fit.fit_part_residuals(calibrated_run);
    let w: Vec<f64> = r.iter().map(|x| huber_weight(*x)).collect();
    let cost = huber_cost(&r);
    let candidates: Vec<(String, f64, String)> = setup
        .vehicle
        .table
        .iter()
        .filter(|(name, _)| {
            !FIXED.contains(&name.as_str())
                && !calibrated_names.contains(name)
                && sensor_offset_unit(name).is_none()
        })
        .map(|(name, p)| {
            let value = calibrated
                .iter()
                .find(|(n, _)| n == name)
                .map_or(p.value, |(_, v)| *v);
            (name.clone(), value, p.unit.clone())
        })
        .collect();
    let until = fit
        .fit_end_s(calibrated_run)
        .filter(|t| *t < setup.speed.t_end());
    let run_share = until.map_or(1.0, |t| {
        (t - setup.speed.t_start()) / (setup.speed.t_end() - setup.speed.t_start())
    });
    let keep_runs = keep_columns && setup.keeps_paused_runs();
    let value_of = |name: &str| {
        calibrated
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
            .or_else(|| setup.vehicle.table.get(name).map(|q| q.value))
    };
    let simulated = std::sync::atomic::AtomicUsize::new(0);
    // The best run so far (by the ranking's order), the others dropped as they come.
    let best: std::sync::Mutex<Option<(f64, LeadingRun)>> = Default::default();
    let offer = |reduction: f64, name: &str, o: Vec<(String, f64)>, run: PartRun| {
        if !(keep_runs && reduction > 0.0) {
            return;
        }
        let mut b = best.lock().expect("not poisoned");
        let better = b
            .as_ref()
            .is_none_or(|(r, (n, _, _))| reduction > *r || (reduction == *r && name < n.as_str()));
        if better {
            *b = Some((reduction, (name.to_string(), o, run)));
        }
    };
    type Row = Option<(Sensitivity, Option<Vec<f32>>)>;
    let rows: Vec<Result<Row, CompareError>> = candidates
        .par_iter()
        .map(|(name, value, unit)| {
            let prior = setup.vehicle.table.get(name).and_then(|q| q.prior_sigma());
            let h = fd_step(name, *value, prior);
            if let Some(why) = unexercised(
                name,
                *value,
                h,
                &setup.vehicle,
                calibrated_run.extremes.as_ref(),
                value_of,
            ) {
                let none = Sensitivity::unmoved(name, unit, *value, Some(why.to_string()));
                return Ok(Some((none, None)));
            }
            let mut o = calibrated.to_vec();
            o.retain(|(n, _)| n != name);
            o.push((name.clone(), value + h));
            simulated.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            // A step the model refuses (a parameter that must stay positive, say) is no lead.
            let Ok(run) = setup.simulate_part(&o, until) else {
                return Ok(None);
            };
            let rp = fit.fit_part_residuals(&run.data);
            let column: Vec<f64> = (0..r.len()).map(|i| (rp[i] - r[i]) / h).collect();
            let (mut g, mut hh) = (0.0, 0.0);
            for i in 0..r.len() {
                g += w[i] * column[i] * r[i];
                hh += w[i] * column[i] * column[i];
            }
            let column = keep_columns.then(|| column.iter().map(|&x| x as f32).collect());
            if !(hh > 0.0) {
                let none = Sensitivity::unmoved(name, unit, *value, None);
                return Ok(Some((none, column)));
            }
            let found = Sensitivity {
                parameter: name.clone(),
                unit: unit.clone(),
                value: *value,
                suggested: value - g / hh,
                cost_reduction: if cost > 0.0 {
                    (g * g / (2.0 * hh) / cost).min(1.0)
                } else {
                    0.0
                },
                not_exercised: None,
            };
            offer(found.cost_reduction, name, o, run);
            Ok(Some((found, column)))
        })
        .collect();
    let mut parameters = Vec::new();
    let mut columns = std::collections::BTreeMap::new();
    for row in rows {
        if let Some((s, column)) = row? {
            if let Some(c) = column {
                columns.insert(s.parameter.clone(), c);
            }
            parameters.push(s);
        }
    }
    parameters.sort_by(|a, b| {
        b.cost_reduction
            .total_cmp(&a.cost_reduction)
            .then_with(|| a.parameter.cmp(&b.parameter))
    });
    let leading_run = best.into_inner().expect("not poisoned").map(|(_, run)| run);
    debug_assert!(leading_run
        .as_ref()
        .is_none_or(|(n, _, _)| parameters.first().is_some_and(|p| p.parameter == *n)));
    Ok(Diagnosis {
        simulations: simulated.into_inner(),
        parameters,
        cost,
        run_share,
        columns,
        leading_run,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use guidance_model::{Line, SimConfig, SpeedProfile, Vehicle};
    use std::path::Path;

    fn setup(overrides: &[(&str, f64)]) -> ModelSetup {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
        for (k, v) in overrides {
            vehicle.set(k, *v).unwrap();
        }
        let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
        // Into the first transition at 40 km/h.
        let speed = SpeedProfile::from_samples(&[(0.0, 11.0), (8.0, 11.0)], 10.0).unwrap();
        let cfg = SimConfig {
            settle_s: 0.5,
            start_s_m: Some(120.0),
            ..SimConfig::default()
        };
        ModelSetup::new(vehicle, line, speed, cfg)
    }

    /// The rule's verdict for `name` on `setup`'s run, and whether stepping it changed the run.
    fn judged(setup: &ModelSetup, name: &str) -> (Option<&'static str>, bool) {
        let base = setup.simulate(&[]).unwrap();
        let value = setup.parameter(name).unwrap();
        let h = fd_step(name, value, setup.vehicle.table[name].prior_sigma());
        let value_of = |n: &str| setup.vehicle.table.get(n).map(|q| q.value);
        let why = unexercised(
            name,
            value,
            h,
            &setup.vehicle,
            base.extremes.as_ref(),
            value_of,
        );
        let stepped = setup.simulate(&[(name.to_string(), value + h)]).unwrap();
        let changed = format!("{:?}", stepped.units) != format!("{:?}", base.units);
        (why, changed)
    }

    #[test]
    fn a_parameter_left_out_as_unexercised_changes_nothing_and_one_exercised_is_simulated() {
        // The file's vehicle: no end near the rail, the chopper far from its limit.
        let quiet = setup(&[]);
        for name in [
            "contact_stiffness_n_per_m",
            "contact_damping_ns_per_m",
            "friction_coefficient",
            "skid_clearance_m",
            "chopper_limit_v",
            "secondary_longitudinal_n_per_m",
        ] {
            let (why, changed) = judged(&quiet, name);
            assert!(why.is_some(), "{name} is not exercised here");
            assert!(!changed, "{name}: left out, yet its step changed the run");
        }
        // Exercised, the same parameters are simulated, and their steps do change the run: a
        // skid clearance over the nominal gap puts the ends on the rail, a chopper limit just
        // over the bias voltage saturates it in the transition.
        let touching = setup(&[("skid_clearance_m", 0.0101)]);
        for name in [
            "contact_stiffness_n_per_m",
            "friction_coefficient",
            "skid_clearance_m",
        ] {
            let (why, changed) = judged(&touching, name);
            assert_eq!(why, None, "{name}");
            assert!(changed, "{name}: in contact, its step moves the run");
        }
        let saturated = setup(&[("chopper_limit_v", 31.0)]);
        let (why, changed) = judged(&saturated, "chopper_limit_v");
        assert_eq!(why, None);
        assert!(changed);
    }
}
