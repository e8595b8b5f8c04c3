//! `--calibrate auto`: which parameters the run can calibrate, chosen one at a time.
//!
//! From the calibration of the named parameters (the load split by default), the diagnosis
//! ranks every other parameter of the vehicle file by the robust cost a one-parameter step
//! would remove (`diagnosis.rs`, one simulation each to the end of the fit half, once). The
//! candidates are then tried in that order: each is added to the calibrated set and every
//! unknown re-fitted jointly (MAP, `calibrate/step.rs`), starting from the previous estimate
//! (its model, in hand: not simulated again). A candidate is kept when
//!
//!   2 (C_before - C_after) / (s2 n / n_eff) > ln n_eff
//!
//! with C the MAP objective (robust cost in noise units plus the priors' terms), s2 =
//! max(1, 2 C_data / (n - p)) the misfit of the fit before it, n the residuals and n_eff the
//! effective samples of the new parameter (its Newey-West against its independent-sample
//! variance, as its sigma counts them): a likelihood-ratio test on the quasi-likelihood
//! with the BIC's penalty for one more parameter, at the sample size the sigmas use. Noise
//! alone passes it with a probability of P(chi2_1 > ln n_eff): 0.14 % at n_eff = 26,500,
//! 1.3 % at 500. The kept parameter must also be identified (posterior sigma at most 0.7 of
//! its prior). The first candidate that fails ends the search, and at most
//! [`MAX_SELECTED`] parameters are added: each costs a calibration.

use crate::calibrate::{calibrate, Calibration, FitSamples, Linearization, ModelSetup};
use crate::run_data::RunData;
use crate::CompareError;
use serde::Serialize;

/// At most this many parameters are added by `--calibrate auto`.
pub const MAX_SELECTED: usize = 4;

/// A candidate whose diagnosis forecast is below this share of the threshold is not fitted
/// (the forecast is a one-step linear one: it may be short, so only a wide miss skips).
const FORECAST_SKIP: f64 = 0.25;

#[derive(Clone, Debug, Serialize)]
pub struct SelectionStep {
    pub parameter: String,
    /// The diagnosis's forecast of the cost it removes (share of the cost before).
    pub forecast_reduction: f64,
    /// MAP objective (robust cost plus the priors' terms) before and after adding it (after:
    /// `None` where the forecast was too small to fit it).
    pub cost_before: f64,
    pub cost_after: Option<f64>,
    /// The reduction it needed: s2 (n / n_eff) ln(n_eff) / 2.
    pub threshold: f64,
    pub effective_samples: f64,
    pub accepted: bool,
    /// Its calibrated value ± posterior sigma, and its prior sigma, where fitted.
    pub value: Option<f64>,
    pub sigma: Option<f64>,
    pub prior_sigma: Option<f64>,
    pub identified: Option<bool>,
    pub simulations: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct Selection {
    /// Calibrated before the selection (the load split unless `--no-load-split`, and any
    /// `--calibrate NAME`), and what it added, in order.
    pub base: Vec<String>,
    pub chosen: Vec<String>,
    pub steps: Vec<SelectionStep>,
    pub max_parameters: usize,
    /// The MAP objective of the base calibration, then after each kept parameter.
    pub costs: Vec<f64>,
    pub rule: String,
    /// Simulations the selection ran, its diagnosis's among them, and the share of the run
    /// each diagnosis simulation covered (it needs the fit half only).
    pub simulations: usize,
    pub diagnosis_simulations: usize,
    pub diagnosis_run_share: f64,
}

pub const RULE: &str = "a parameter is kept when 2 (cost before - cost after) / (s2 n / n_eff) > ln n_eff (a likelihood-ratio test with the BIC penalty at the effective sample size; s2 = max(1, 2 cost / (n - p))) and its posterior sigma is at most 0.7 of its prior; the diagnosis ranks the candidates once; the first that fails ends the search";

fn objective(c: &Calibration) -> f64 {
    c.cost_final + c.prior_cost
}

/// A calibration's fit, overrides, run and last Jacobian.
pub type Fitted = (Calibration, Vec<(String, f64)>, RunData, Linearization);

/// The selection from the base calibration (`base`: its names; `base_fit`: what it gave).
pub fn select(
    setup: &ModelSetup,
    base_fit: Fitted,
    base: &[String],
    fit: &FitSamples,
    mut progress: impl FnMut(&str),
) -> Result<
    (
        Selection,
        Calibration,
        Vec<(String, f64)>,
        RunData,
        Vec<String>,
    ),
    CompareError,
> {
    let start = setup.simulations();
    progress("auto: diagnosis, one simulation per uncalibrated parameter");
    let diagnosis = crate::diagnosis::diagnose(setup, &base_fit.1, base, fit, &base_fit.2)?;
    let mut names = base.to_vec();
    let mut current: Fitted = base_fit;
    let mut steps = Vec::new();
    let mut costs = vec![objective(&current.0)];
    for cand in diagnosis
        .parameters
        .iter()
        .filter(|s| s.cost_reduction > 0.0)
    {
        if names.len() - base.len() >= MAX_SELECTED {
            break;
        }
        let cal = &current.0;
        let n = cal.residuals as f64;
        let p = (2 * cal.pairs.len() + names.len()) as f64;
        let before = objective(cal);
        let s2 = (2.0 * cal.cost_final / (n - p)).max(1.0);
        let threshold_at = |n_eff: f64| 0.5 * s2 * (n / n_eff) * n_eff.ln();
        let forecast = cand.cost_reduction * diagnosis.cost;
        let guess = threshold_at(cal.effective_samples.max(1.0));
        let sims_before = setup.simulations();
        if forecast < FORECAST_SKIP * guess {
            steps.push(SelectionStep {
                parameter: cand.parameter.clone(),
                forecast_reduction: cand.cost_reduction,
                cost_before: before,
                cost_after: None,
                threshold: guess,
                effective_samples: cal.effective_samples,
                accepted: false,
                value: None,
                sigma: None,
                prior_sigma: None,
                identified: None,
                simulations: 0,
            });
            break;
        }
        progress(&format!("auto: calibrating with {}", cand.parameter));
        let mut trial = names.clone();
        trial.push(cand.parameter.clone());
        let pairs: Vec<(String, String, f64, f64)> = cal
            .pairs
            .iter()
            .map(|q| {
                (
                    q.left.clone(),
                    q.right.clone(),
                    q.common_mm,
                    q.difference_mm,
                )
            })
            .collect();
        // It starts from the current fit's model, which is the run in hand (the new parameter
        // at its file value): not simulated again; of its Jacobian only the new parameter's
        // column is simulated, the others are the current fit's.
        let next = calibrate(
            setup,
            &pairs,
            &trial,
            fit,
            Some(current.2.clone()),
            &current.1,
            Some(&current.3),
            &mut progress,
        )?;
        let after = objective(&next.0);
        let new = next
            .0
            .parameters
            .iter()
            .find(|q| q.name == cand.parameter)
            .expect("the new parameter is calibrated");
        let n_eff = new.effective_samples.unwrap_or(n).max(2.0);
        let threshold = threshold_at(n_eff);
        let accepted = before - after > threshold && new.identified;
        steps.push(SelectionStep {
            parameter: cand.parameter.clone(),
            forecast_reduction: cand.cost_reduction,
            cost_before: before,
            cost_after: Some(after),
            threshold,
            effective_samples: n_eff,
            accepted,
            value: Some(new.value),
            sigma: Some(new.sigma),
            prior_sigma: new.prior_sigma,
            identified: Some(new.identified),
            simulations: setup.simulations() - sims_before,
        });
        if !accepted {
            break;
        }
        names = trial;
        costs.push(after);
        current = next;
    }
    let (cal, values, run, _) = current;
    let simulations = setup.simulations() - start;
    Ok((
        Selection {
            base: base.to_vec(),
            chosen: names[base.len()..].to_vec(),
            steps,
            max_parameters: MAX_SELECTED,
            costs,
            rule: RULE.into(),
            simulations,
            diagnosis_simulations: diagnosis.simulations,
            diagnosis_run_share: diagnosis.run_share,
        },
        cal,
        values,
        run,
        names,
    ))
}
