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
//! its prior). Before a candidate is fitted, its diagnosis column is appended to the fit's
//! last Jacobian and one linear step forecasts what it adds beside the unknowns fitted before
//! it ([`added_reduction`]): under a quarter of the reduction needed, it is not fitted (a
//! refused candidate costs a calibration; the forecast costs no simulation). The same quarter
//! ends a fitted candidate early: its search stops where it would take a Jacobian again but
//! what it removed plus the old Jacobian's forecast of the rest is under it (`Reuse::needed`);
//! such a candidate, and one that removed less than the least threshold it could face (at
//! n_eff = n), are refused without their held-out part. The first
//! candidate that fails ends the search, and at most
//! [`MAX_SELECTED`] parameters are added: each costs a calibration.

use crate::calibrate::{
    huber_weight, search, Calibration, FitSamples, Fitted, Linearization, ModelSetup, PartRun,
    Searched,
};
use crate::run_data::RunData;
use crate::CompareError;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// At most this many parameters are added by `--calibrate auto`.
pub const MAX_SELECTED: usize = 4;

/// A candidate whose forecast is below this share of the threshold is not fitted (the
/// forecast is a one-step linear one: it may be short, so only a wide miss skips).
const FORECAST_SKIP: f64 = 0.25;

/// The MAP objective a candidate parameter would remove beside the unknowns already fitted,
/// forecast with no simulation: one Gauss-Newton step of the fit's Jacobian `jac` with the
/// candidate's diagnosis `column` appended (the Schur complement of the current unknowns), at
/// the fit's residuals `r` (fit rows, noise units) and their Huber weights. Each current
/// unknown keeps its prior (`prior_info`, 1 / sigma^2 or 0, and `pull`, the prior's gradient
/// where it stands); the candidate gets its own (`candidate_sigma`, centred where it stands).
/// The diagnosis's own forecast holds every other unknown fixed, so a candidate that only
/// repeats one chosen before it (a stiffness the chosen spring already explains) still looks
/// large there and small here. `None` where the sizes differ or the matrix is singular.
pub(crate) fn added_reduction(
    jac: &DMatrix<f64>,
    r: &[f64],
    prior_info: &[f64],
    pull: &[f64],
    column: &[f32],
    candidate_sigma: Option<f64>,
) -> Option<f64> {
    let (n, p) = jac.shape();
    if r.len() != n || column.len() != n || prior_info.len() != p || pull.len() != p {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(p, p);
    let (mut g, mut b) = (DVector::<f64>::zeros(p), DVector::<f64>::zeros(p));
    let (mut jwj, mut jwr) = (0.0, 0.0);
    for i in 0..n {
        let (wi, ji) = (huber_weight(r[i]), column[i] as f64);
        jwj += wi * ji * ji;
        jwr += wi * ji * r[i];
        let row = jac.row(i);
        for k in 0..p {
            let wk = wi * row[k];
            if wk == 0.0 {
                continue;
            }
            g[k] += wk * r[i];
            b[k] += wk * ji;
            for l in k..p {
                a[(k, l)] += wk * row[l];
            }
        }
    }
    for k in 0..p {
        a[(k, k)] += prior_info[k];
        g[k] += pull[k];
        for l in 0..k {
            a[(k, l)] = a[(l, k)];
        }
    }
    let inv = a.try_inverse()?;
    let (ab, ag) = (&inv * &b, &inv * &g);
    let s = jwj + candidate_sigma.map_or(0.0, |s| 1.0 / (s * s)) - b.dot(&ab);
    let t = jwr - b.dot(&ag);
    if !(s.is_finite() && t.is_finite()) {
        return None;
    }
    // A column inside the fit's span to within its own f32 precision (and the prior's share):
    // what is left of it is rounding, not a direction the run could move.
    if s <= 1e-9 * jwj {
        return Some(0.0);
    }
    Some(t * t / (2.0 * s))
}

/// The priors of a fit's unknowns in its Jacobian's layout (the offsets' common parts and
/// differences flat, then each named parameter's): information and gradient where it stands.
/// `parameters`: each named parameter's prior centre, estimate and prior sigma.
fn prior_terms(
    offsets: usize,
    parameters: impl Iterator<Item = (f64, f64, Option<f64>)>,
) -> (Vec<f64>, Vec<f64>) {
    let mut info = vec![0.0; 2 * offsets];
    let mut pull = vec![0.0; 2 * offsets];
    for (initial, value, prior_sigma) in parameters {
        let i = prior_sigma.map_or(0.0, |s| 1.0 / (s * s));
        info.push(i);
        pull.push(i * (value - initial));
    }
    (info, pull)
}

/// The fit the next candidate starts from: the base's search, concluded only where it is the
/// selection's answer or a trial reuses its held-out columns, or a kept trial's fit.
enum Current {
    Searched(Box<Searched>),
    Fitted(Box<Fitted>),
}

impl Current {
    fn objective(&self) -> f64 {
        match self {
            Current::Searched(s) => s.objective(),
            Current::Fitted(f) => objective(&f.0),
        }
    }

    /// The fit rows, the data's robust cost and the fewest effective samples of any unknown.
    fn fit_figures(&self) -> (usize, f64, f64) {
        match self {
            Current::Searched(s) => (s.residuals(), s.cost_final(), s.effective_samples()),
            Current::Fitted(f) => (f.0.residuals, f.0.cost_final, f.0.effective_samples),
        }
    }

    fn pair_offsets(&self) -> Vec<(String, String, f64, f64)> {
        match self {
            Current::Searched(s) => s.pair_offsets(),
            Current::Fitted(f) => f.0.pair_starts(),
        }
    }

    fn prior_terms(&self) -> (Vec<f64>, Vec<f64>) {
        match self {
            Current::Searched(s) => prior_terms(
                s.pair_offsets().len(),
                s.parameters().into_iter().map(|(_, c, v, p)| (c, v, p)),
            ),
            Current::Fitted(f) => prior_terms(
                f.0.pairs.len(),
                f.0.parameters
                    .iter()
                    .map(|q| (q.initial, q.value, q.prior_sigma)),
            ),
        }
    }

    fn overrides(&self) -> Vec<(String, f64)> {
        match self {
            Current::Searched(s) => s.overrides(),
            Current::Fitted(f) => f.1.clone(),
        }
    }

    /// Its run so far (to the fit part's end where a search paused it).
    fn run(&self) -> &RunData {
        match self {
            Current::Searched(s) => &s.run().data,
            Current::Fitted(f) => &f.2,
        }
    }

    fn part_run(&self) -> PartRun {
        match self {
            Current::Searched(s) => s.run().clone(),
            Current::Fitted(f) => PartRun::whole(f.2.clone()),
        }
    }

    fn linearization(&self) -> &Linearization {
        match self {
            Current::Searched(s) => s.linearization(),
            Current::Fitted(f) => &f.3,
        }
    }

    /// Concluded (the base search's held-out part simulated), where it was not yet.
    fn concluded(
        self,
        setup: &ModelSetup,
        fit: &FitSamples,
        progress: &mut impl FnMut(&str),
    ) -> Result<Fitted, CompareError> {
        match self {
            Current::Searched(s) => {
                progress("auto: the base fit's held-out part");
                s.conclude(setup, fit, None)
            }
            Current::Fitted(f) => Ok(*f),
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct SelectionStep {
    pub parameter: String,
    /// The diagnosis's forecast of the cost it removes (share of the cost before).
    pub forecast_reduction: f64,
    /// The MAP objective the linear model forecast it would remove beside the unknowns fitted
    /// before it ([`added_reduction`]); the candidate is fitted only where this is at least a
    /// quarter of the threshold.
    pub joint_forecast: Option<f64>,
    /// MAP objective (robust cost plus the priors' terms) before and after adding it (after:
    /// `None` where the forecast was too small to fit it).
    pub cost_before: f64,
    pub cost_after: Option<f64>,
    /// The reduction it needed: s2 (n / n_eff) ln(n_eff) / 2, n_eff the new parameter's
    /// (where not concluded, the fewest of the fit before it, as for the forecast).
    pub threshold: f64,
    pub effective_samples: f64,
    pub accepted: bool,
    /// Its calibrated value ± posterior sigma, and its prior sigma, where fitted.
    pub value: Option<f64>,
    pub sigma: Option<f64>,
    pub prior_sigma: Option<f64>,
    pub identified: Option<bool>,
    /// Refused without its held-out part: its fit ended where it could not remove a quarter
    /// of the threshold, or removed less than the least threshold it could face.
    pub ended_short: bool,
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

pub const RULE: &str = "a parameter is kept when 2 (cost before - cost after) / (s2 n / n_eff) > ln n_eff (a likelihood-ratio test with the BIC penalty at the effective sample size; s2 = max(1, 2 cost / (n - p))) and its posterior sigma is at most 0.7 of its prior; the diagnosis ranks the candidates once; a candidate whose forecast beside the parameters fitted before it (its diagnosis column appended to the fit's Jacobian, one linear step) is under a quarter of the reduction needed is not fitted, and one whose fit cannot remove that quarter (what it removed plus its Jacobian's forecast, where it would re-linearize) is ended and refused, as is one that removed less than the threshold at n_eff = n; the first that fails ends the search";

fn objective(c: &Calibration) -> f64 {
    c.cost_final + c.prior_cost
}

/// The selection from the base calibration (`base`: its names; `base_fit`: its search, not
/// concluded: a kept trial makes its held-out part needless).
pub fn select(
    setup: &ModelSetup,
    base_fit: Searched,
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
    let mut diagnosis = crate::diagnosis::diagnose(
        setup,
        &base_fit.overrides(),
        base,
        fit,
        &base_fit.run().data,
        true,
    )?;
    let mut leading_run = diagnosis.leading_run.take();
    let mut names = base.to_vec();
    let mut current = Current::Searched(Box::new(base_fit));
    let mut steps = Vec::new();
    let mut costs = vec![current.objective()];
    for cand in diagnosis
        .parameters
        .iter()
        .filter(|s| s.cost_reduction > 0.0)
    {
        if names.len() - base.len() >= MAX_SELECTED {
            break;
        }
        let (residuals, cost_final, effective_samples) = current.fit_figures();
        let pairs = current.pair_offsets();
        let n = residuals as f64;
        let p = (2 * pairs.len() + names.len()) as f64;
        let before = current.objective();
        let s2 = (2.0 * cost_final / (n - p)).max(1.0);
        let threshold_at = |n_eff: f64| 0.5 * s2 * (n / n_eff) * n_eff.ln();
        // What it adds beside the unknowns fitted now (the diagnosis's figure holds them
        // fixed, and was taken before the parameters chosen since).
        let joint = diagnosis.columns.get(&cand.parameter).and_then(|column| {
            let sigma = setup
                .vehicle
                .table
                .get(&cand.parameter)
                .and_then(|q| q.prior_sigma());
            let (info, pull) = current.prior_terms();
            let r = fit.fit_part_residuals(current.run());
            added_reduction(
                &current.linearization().fit,
                &r,
                &info,
                &pull,
                column,
                sigma,
            )
        });
        let forecast = joint.unwrap_or(cand.cost_reduction * diagnosis.cost);
        let guess = threshold_at(effective_samples.max(1.0));
        let sims_before = setup.simulations();
        if forecast < FORECAST_SKIP * guess {
            steps.push(SelectionStep {
                parameter: cand.parameter.clone(),
                forecast_reduction: cand.cost_reduction,
                joint_forecast: joint,
                cost_before: before,
                cost_after: None,
                threshold: guess,
                effective_samples,
                accepted: false,
                value: None,
                sigma: None,
                prior_sigma: None,
                identified: None,
                ended_short: false,
                simulations: 0,
            });
            break;
        }
        progress(&format!("auto: calibrating with {}", cand.parameter));
        let mut trial = names.clone();
        trial.push(cand.parameter.clone());
        // It starts from the current fit's model, which is the run in hand (the new parameter
        // at its file value): not simulated again; of its Jacobian only the new parameter's
        // column is simulated, the others are the current fit's.
        let searched = search(
            setup,
            &pairs,
            &trial,
            fit,
            Some(current.part_run()),
            &current.overrides(),
            Some(crate::calibrate::Reuse {
                linearization: current.linearization(),
                // The diagnosis ran its leading candidate from the base fit: only the first
                // trial starts where it did (a later one, from the parameters chosen since).
                stepped: leading_run
                    .take()
                    .filter(|(n, _, _)| *n == cand.parameter)
                    .map(|(_, o, run)| (o, run))
                    .into_iter()
                    .collect(),
                needed: Some(FORECAST_SKIP * guess),
            }),
            &mut progress,
        )?;
        // Refused without its held-out part (which only a kept parameter's sigma needs): a
        // trial ended short, or one that removed less than the least threshold it could face
        // (the new parameter's effective samples at most n).
        let removed = before - searched.objective();
        if searched.fell_short() || removed < threshold_at(n) {
            let (_, _, value, prior_sigma) = searched
                .parameters()
                .into_iter()
                .find(|q| q.0 == cand.parameter)
                .expect("the new parameter is searched");
            steps.push(SelectionStep {
                parameter: cand.parameter.clone(),
                forecast_reduction: cand.cost_reduction,
                joint_forecast: joint,
                cost_before: before,
                cost_after: Some(searched.objective()),
                threshold: guess,
                effective_samples,
                accepted: false,
                value: Some(value),
                sigma: None,
                prior_sigma,
                identified: None,
                ended_short: true,
                simulations: setup.simulations() - sims_before,
            });
            break;
        }
        // Its held-out columns are the base's where its Jacobian was never taken again: the
        // base is concluded then (and is the answer should the trial not be kept).
        if searched.needs_previous() {
            current = Current::Fitted(Box::new(current.concluded(setup, fit, &mut progress)?));
        }
        let previous = match &current {
            Current::Fitted(f) => Some(&f.3),
            Current::Searched(_) => None,
        };
        let next = searched.conclude(setup, fit, previous)?;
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
            joint_forecast: joint,
            cost_before: before,
            cost_after: Some(after),
            threshold,
            effective_samples: n_eff,
            accepted,
            value: Some(new.value),
            sigma: Some(new.sigma),
            prior_sigma: new.prior_sigma,
            identified: Some(new.identified),
            ended_short: false,
            simulations: setup.simulations() - sims_before,
        });
        if !accepted {
            break;
        }
        names = trial;
        costs.push(after);
        current = Current::Fitted(Box::new(next));
    }
    let (cal, values, run, _) = current.concluded(setup, fit, &mut progress)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Least squares by SVD: the least of 0.5 |r + J x|^2 over x (and the priors as rows).
    fn least(j: &DMatrix<f64>, r: &DVector<f64>) -> f64 {
        let x = j.clone().svd(true, true).solve(&(-r), 1e-12).unwrap();
        0.5 * (r + j * x).norm_squared()
    }

    /// Deterministic residuals of a few noise units (all within Huber's k: weight 1).
    fn wave(n: usize, a: f64, b: f64) -> Vec<f64> {
        (0..n).map(|i| (a * i as f64 + b).sin() * 1.5).collect()
    }

    #[test]
    fn the_forecast_is_the_least_squares_gain_of_the_appended_column() {
        let n = 60;
        let cols = [wave(n, 0.31, 0.2), wave(n, 0.17, 1.1), wave(n, 0.05, 2.0)];
        let jac = DMatrix::from_fn(n, 2, |i, k| cols[k][i]);
        let cand: Vec<f64> = (0..n)
            .map(|i| 0.3 * cols[2][i] + 0.2 * cols[0][i])
            .collect();
        let r = DVector::from_vec(wave(n, 0.43, 0.7));
        let column: Vec<f32> = cand.iter().map(|&x| x as f32).collect();
        // The same gain by two least-squares fits, the candidate's column with the others and
        // without it (computed from the f32 column the forecast reads).
        let with = DMatrix::from_fn(
            n,
            3,
            |i, k| if k < 2 { jac[(i, k)] } else { column[i] as f64 },
        );
        let want = least(&jac, &r) - least(&with, &r);
        let got = added_reduction(&jac, r.as_slice(), &[0.0; 2], &[0.0; 2], &column, None).unwrap();
        assert!(want > 0.1, "a case where the column helps: {want}");
        assert!(
            (got - want).abs() < 1e-9 * want.max(1.0),
            "{got} against {want}"
        );

        // A prior on the candidate (sigma 2) and on the second unknown (sigma 0.5, its value
        // 0.3 off the prior's centre) are rows of the same least squares.
        let (s_c, s_1, off) = (2.0, 0.5, 0.3);
        let mut rows_j = DMatrix::zeros(n + 2, 3);
        let mut rows_r = DVector::zeros(n + 2);
        rows_j.view_mut((0, 0), (n, 3)).copy_from(&with);
        rows_r.rows_mut(0, n).copy_from(&r);
        rows_j[(n, 1)] = 1.0 / s_1;
        rows_r[n] = off / s_1;
        rows_j[(n + 1, 2)] = 1.0 / s_c;
        let mut base_j = DMatrix::zeros(n + 1, 2);
        base_j.view_mut((0, 0), (n, 2)).copy_from(&jac);
        base_j[(n, 1)] = 1.0 / s_1;
        let base_r = rows_r.rows(0, n + 1).into_owned();
        let want = least(&base_j, &base_r) - least(&rows_j, &rows_r);
        let info = [0.0, 1.0 / (s_1 * s_1)];
        let pull = [0.0, off / (s_1 * s_1)];
        let got = added_reduction(&jac, r.as_slice(), &info, &pull, &column, Some(s_c)).unwrap();
        assert!(
            (got - want).abs() < 1e-9 * want.max(1.0),
            "with priors {got} against {want}"
        );
    }

    #[test]
    fn a_column_the_fit_already_has_adds_nothing() {
        let n = 50;
        let cols = [wave(n, 0.29, 0.4), wave(n, 0.11, 1.7)];
        let jac = DMatrix::from_fn(n, 2, |i, k| cols[k][i]);
        // Twice the second column: what the fit explains already, though the residuals (not
        // at the fit's minimum here) lean on it.
        let column: Vec<f32> = (0..n).map(|i| (2.0 * cols[1][i]) as f32).collect();
        let other = wave(n, 0.37, 0.9);
        let r: Vec<f64> = (0..n).map(|i| 0.3 * other[i] + 0.8 * cols[1][i]).collect();
        let alone = {
            let (g, h) = (0..n).fold((0.0, 0.0), |(g, h), i| {
                let c = column[i] as f64;
                (g + c * r[i], h + c * c)
            });
            g * g / (2.0 * h)
        };
        let beside = added_reduction(&jac, &r, &[0.0; 2], &[0.0; 2], &column, None);
        assert!(alone > 1.0, "alone the column looks useful: {alone}");
        assert_eq!(beside, Some(0.0), "beside the fit");
        // A column outside the span by a share of it is seen again.
        let apart: Vec<f32> = (0..n)
            .map(|i| (2.0 * cols[1][i] + 0.5 * other[i]) as f32)
            .collect();
        let seen = added_reduction(&jac, &r, &[0.0; 2], &[0.0; 2], &apart, None).unwrap();
        assert!(seen > 1e-3 * alone, "{seen}");
        assert_eq!(
            added_reduction(&jac, &r[1..], &[0.0; 2], &[0.0; 2], &column, None),
            None
        );
    }
}
