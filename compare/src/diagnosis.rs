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
//! about half a run's time. `--calibrate auto` keeps the leading candidates' paused runs: a
//! trial of one starts its Jacobian with them.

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
    /// The leading candidates' runs (at most [`KEPT_RUNS`], where columns are kept and the run
    /// is short enough), each with the overrides it ran with.
    #[serde(skip)]
    pub runs: std::collections::BTreeMap<String, (Vec<(String, f64)>, PartRun)>,
}

/// Paused runs the diagnosis keeps, of its leading candidates: as many as the selection can
/// try (it adds at most four and stops at the first it refuses).
pub const KEPT_RUNS: usize = crate::selection::MAX_SELECTED + 1;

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
    type Kept = Option<(Vec<(String, f64)>, PartRun)>;
    type Row = Option<(Sensitivity, Option<Vec<f32>>, Kept)>;
    let rows: Vec<Result<Row, CompareError>> = candidates
        .par_iter()
        .map(|(name, value, unit)| {
            let prior = setup.vehicle.table.get(name).and_then(|q| q.prior_sigma());
            let h = fd_step(name, *value, prior);
            let mut o = calibrated.to_vec();
            o.retain(|(n, _)| n != name);
            o.push((name.clone(), value + h));
            // A step the model refuses (a parameter that must stay positive, say) is no lead.
            let Ok(run) = setup.simulate_part(&o, until) else {
                return Ok(None);
            };
            let rp = fit.fit_part_residuals(&run.data);
            let kept = keep_runs.then(|| (o, run));
            let column: Vec<f64> = (0..r.len()).map(|i| (rp[i] - r[i]) / h).collect();
            let (mut g, mut hh) = (0.0, 0.0);
            for i in 0..r.len() {
                g += w[i] * column[i] * r[i];
                hh += w[i] * column[i] * column[i];
            }
            let column = keep_columns.then(|| column.iter().map(|&x| x as f32).collect());
            if !(hh > 0.0) {
                let none = Sensitivity {
                    parameter: name.clone(),
                    unit: unit.clone(),
                    value: *value,
                    suggested: *value,
                    cost_reduction: 0.0,
                };
                return Ok(Some((none, column, kept)));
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
            };
            Ok(Some((found, column, kept)))
        })
        .collect();
    let mut parameters = Vec::new();
    let mut columns = std::collections::BTreeMap::new();
    let mut runs = std::collections::BTreeMap::new();
    for row in rows {
        if let Some((s, column, kept)) = row? {
            if let Some(c) = column {
                columns.insert(s.parameter.clone(), c);
            }
            if let Some(k) = kept {
                runs.insert(s.parameter.clone(), k);
            }
            parameters.push(s);
        }
    }
    parameters.sort_by(|a, b| {
        b.cost_reduction
            .total_cmp(&a.cost_reduction)
            .then_with(|| a.parameter.cmp(&b.parameter))
    });
    let leading: Vec<&str> = parameters
        .iter()
        .filter(|s| s.cost_reduction > 0.0)
        .take(KEPT_RUNS)
        .map(|s| s.parameter.as_str())
        .collect();
    runs.retain(|name, _| leading.contains(&name.as_str()));
    Ok(Diagnosis {
        simulations: candidates.len(),
        parameters,
        cost,
        run_share,
        columns,
        runs,
    })
}
