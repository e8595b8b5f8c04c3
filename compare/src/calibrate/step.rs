//! The Huber IRLS step, the MAP objective with the priors, and `search`: Levenberg-Marquardt
//! with a trust region in prior widths over re-simulations (then `Searched::conclude`,
//! `conclusion.rs`).

use super::normal::weighted_normal;
use super::*;
use crate::run_data::RunData;
use crate::CompareError;
use guidance_model::vehicle::sensor_offset_key;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

pub(super) const HUBER_K: f64 = 3.0;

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

/// Iteratively reweighted least squares step for r + J delta under Huber's loss (the normal
/// equations of each iteration from [`weighted_normal`]).
pub(super) fn irls_step(jac: &DMatrix<f64>, r: &[f64]) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let none = MapPrior {
        sigma: vec![None; jac.ncols()],
        centre: vec![0.0; jac.ncols()],
    };
    irls_step_map(jac, r, &none, &vec![0.0; jac.ncols()], 0.0)
}

/// The IRLS iteration stops once the step's distance from its fixed point, as its last two
/// changes extrapolate it, is under this share of each unknown's standard error; it takes at
/// most [`IRLS_ITERATIONS`] either way.
const IRLS_TOLERANCE: f64 = 1e-3;
const IRLS_ITERATIONS: usize = 10;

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
pub(super) fn irls_step_map(
    jac: &DMatrix<f64>,
    r: &[f64],
    prior: &MapPrior,
    theta: &[f64],
    lambda: f64,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let p = jac.ncols();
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
    // The last change of the step, in standard errors (the largest over the unknowns).
    let mut last_change = f64::INFINITY;
    for _ in 0..IRLS_ITERATIONS {
        let pred = &rv + jac * &delta;
        let w: Vec<f64> = pred.iter().map(|x| huber_weight(*x)).collect();
        let (jtj, jtr) = weighted_normal(jac, &w, r);
        let (jtj, jtr) = finish(jtj, jtr);
        inv = jtj.try_inverse()?;
        let next = -(&inv * jtr);
        // Huber's weights k/|r| vary smoothly with the step, so the iteration converges
        // linearly (never to the last bit): at a rate q, what is left after a change c is
        // about c q / (1 - q). The standard error is the unknown's own (its unit, not scaled
        // by the misfit), from the damped matrix where lambda > 0.
        let change = (0..p)
            .map(|j| {
                let se = inv[(j, j)].max(0.0).sqrt();
                let c = (next[j] - delta[j]).abs();
                if c == 0.0 {
                    0.0
                } else {
                    c / se
                }
            })
            .fold(0.0, f64::max);
        let rate = change / last_change;
        let done = change == 0.0
            || (last_change.is_finite()
                && rate < 1.0
                && change * rate / (1.0 - rate) <= IRLS_TOLERANCE);
        last_change = change;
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
pub(super) const LM_LAMBDA_START: f64 = 1e-3;
pub(super) const LM_LAMBDA_MIN: f64 = 1e-7;
pub(super) const TRUST_RADIUS_START: f64 = 2.0;
pub(super) const TRUST_RADIUS_MAX: f64 = 8.0;
pub(super) const MAX_STEPS: usize = 12;
pub(super) const MAX_REFUSED: usize = 6;
pub(super) const TRUST_RADIUS_MIN: f64 = 0.1;
pub const MAX_JACOBIANS: usize = 3;

/// The trust region after a refused step that moved a named parameter `tried` prior widths: a
/// quarter of it; `None` below the floor (at the minimum). A calibration that has not moved
/// yet (`unmoved`) tries the floor once first: its first step refused at 0.3 widths must not
/// end the search untried below it (`--calibrate auto`'s trials start at the previous
/// minimum, where a first step is small).
fn radius_after_refusal(radius: f64, tried: f64, unmoved: bool) -> Option<f64> {
    let quarter = 0.25 * radius.min(tried);
    if quarter >= TRUST_RADIUS_MIN {
        Some(quarter)
    } else if unmoved && tried > TRUST_RADIUS_MIN {
        Some(TRUST_RADIUS_MIN)
    } else {
        None
    }
}

/// A calibration's fit, overrides, run and last Jacobian.
pub type Fitted = (Calibration, Vec<(String, f64)>, RunData, Linearization);

/// Where each unknown sits in the estimate and the Jacobian, and which sample is a row of the
/// fit part or of the held-out part: what a calibration keeps from its start to its end.
///
/// The estimate is `[c_1..c_np, d_1..d_np, params...]`: each pair's common offset, each pair's
/// difference, then each named parameter.
pub(super) struct Layout {
    pub(super) pair_names: Vec<(String, String)>,
    pub(super) names: Vec<String>,
    pub(super) np: usize,
    pub(super) p: usize,
    /// Each named parameter's value in the setup, where its prior is centred.
    pub(super) initial_params: Vec<f64>,
    /// Each unknown's prior sigma: none for the offsets, the vehicle file's for a parameter.
    pub(super) prior: Vec<Option<f64>>,
    pub(super) fit_rows: Vec<usize>,
    pub(super) held_rows: Vec<usize>,
    /// Each sample's row: in the held-out part's Jacobian (`true`) or the fit part's.
    pub(super) slot: Vec<(bool, usize)>,
    /// Each sample's unit position along the vehicle, and each pair's.
    pub(super) row_at: Vec<Option<usize>>,
    pub(super) pair_at: Vec<usize>,
    /// The Jacobian's simulations: one per group of distant pairs' differences, one per named
    /// parameter.
    pub(super) runs: Vec<JacobianRun>,
}

impl Layout {
    pub(super) fn overrides(&self, theta: &[f64]) -> Vec<(String, f64)> {
        let np = self.np;
        let mut o = Vec::new();
        for (k, (l, r)) in self.pair_names.iter().enumerate() {
            let (c, d) = (theta[k], theta[np + k]);
            o.push((sensor_offset_key(l), c + d / 2.0));
            o.push((sensor_offset_key(r), c - d / 2.0));
        }
        for (j, n) in self.names.iter().enumerate() {
            o.push((n.clone(), theta[2 * np + j]));
        }
        o
    }

    fn step_of(&self, theta: &[f64], j: usize) -> f64 {
        let at = 2 * self.np + j;
        fd_step(&self.names[j], theta[at], self.prior[at])
    }

    /// A Jacobian simulation's change of every residual into its columns, on the rows of one
    /// part (fit, or held out): a named parameter's, or each pair's difference within reach.
    pub(super) fn fill_column(
        &self,
        jac: &mut DMatrix<f64>,
        change: &[f64],
        run: &JacobianRun,
        theta: &[f64],
        held: bool,
    ) {
        let np = self.np;
        for (i, v) in change.iter().enumerate() {
            let (h, row) = self.slot[i];
            if h != held {
                continue;
            }
            match run {
                JacobianRun::Parameter(j) => jac[(row, 2 * np + j)] = v / self.step_of(theta, *j),
                JacobianRun::Differences(g) => {
                    let Some(x) = self.row_at[i] else { continue };
                    if let Some(&k) = g
                        .iter()
                        .find(|&&k| self.pair_at[k].abs_diff(x) <= DIFFERENCE_REACH)
                    {
                        jac[(row, np + k)] = v / DIFFERENCE_STEP_MM;
                    }
                }
            }
        }
    }

    /// What a Jacobian simulation runs: the estimate with its group of differences or its
    /// named parameter stepped.
    fn stepped_overrides(&self, theta: &[f64], run: &JacobianRun) -> Vec<(String, f64)> {
        let mut t = theta.to_vec();
        match run {
            JacobianRun::Differences(g) => {
                g.iter().for_each(|&k| t[self.np + k] += DIFFERENCE_STEP_MM)
            }
            JacobianRun::Parameter(j) => t[2 * self.np + j] += self.step_of(theta, *j),
        }
        self.overrides(&t)
    }
}

/// Where the Jacobian in use was taken and how many have been: a search that stops on a chord
/// taken far from its estimate has not shown it is at a minimum (see `moved_far`).
struct Taken {
    count: usize,
    /// Whether the estimate moved since it was taken.
    stale: bool,
    at: Vec<f64>,
}

/// A search's state where it stopped on a chord taken far from its estimate (see [`search`]).
struct Chord {
    objective: f64,
    theta: Vec<f64>,
    r: Vec<f64>,
    run: PartRun,
    jac: DMatrix<f64>,
    jac_held: DMatrix<f64>,
    pending: HeldColumns,
}

/// Whether a search that must remove `needed` of the MAP objective to be of use (a trial of
/// `--calibrate auto`) cannot: what it removed since `objective_start` plus the Jacobian's own
/// forecast of the rest (the Gauss-Newton step from here, undamped and unbounded) falls below
/// it. Checked where the search would take a Jacobian again because the linear model has just
/// over-forecast a step or steps were refused (not before the confirmation of a far chord's
/// stop): its forecast then usually overstates what is left, and a Jacobian costs a
/// simulation per unknown.
fn falls_short(
    needed: Option<f64>,
    objective_start: f64,
    jac: &DMatrix<f64>,
    r: &[f64],
    map_prior: &MapPrior,
    theta: &[f64],
) -> bool {
    let Some(needed) = needed else {
        return false;
    };
    let now = map_prior.cost(r, theta);
    let Some((d, _)) = irls_step_map(jac, r, map_prior, theta, 0.0) else {
        return false;
    };
    let moved = jac * &d;
    let r_lin: Vec<f64> = r.iter().zip(moved.iter()).map(|(a, b)| a + b).collect();
    let cand: Vec<f64> = theta.iter().zip(d.iter()).map(|(a, b)| a + b).collect();
    let rest = (now - map_prior.cost(&r_lin, &cand)).max(0.0);
    (objective_start - now) + rest < needed
}

/// Whether a named parameter has moved by more than its prior's width since the Jacobian was
/// taken: its columns then describe another place, and a small step they forecast is the
/// chord's, not the objective's (a five-parameter fit stopped so on its first Jacobian, the
/// gain 2.4 prior widths from the file's value, 18 units failing and its lag 12 sigma off;
/// re-linearized it went on to 24 passing).
fn moved_far(theta: &[f64], theta_jac: &[f64], prior: &[Option<f64>], np: usize) -> bool {
    (2 * np..theta.len()).any(|j| prior[j].is_some_and(|w| (theta[j] - theta_jac[j]).abs() > w))
}

pub(super) fn rows(all: &[f64], which: &[usize]) -> Vec<f64> {
    which.iter().map(|&i| all[i]).collect()
}

/// A calibration's search, finished: the estimate and its run so far, the last Jacobian on the
/// fit rows, and what its held-out rows still need. [`Searched::conclude`] finishes the runs
/// and gives the covariance; until then the estimate's fit-part figures (cost, effective
/// samples) are known, so `--calibrate auto` concludes a fit only where it is kept or a later
/// one needs its held-out columns.
pub struct Searched {
    pub(super) layout: Layout,
    pub(super) theta: Vec<f64>,
    /// The fit rows' residuals (noise units) at the estimate.
    pub(super) r: Vec<f64>,
    pub(super) run: PartRun,
    pub(super) pending: HeldColumns,
    pub(super) jac_held: DMatrix<f64>,
    /// The last Jacobian (its fit rows); its held-out rows are filled by the conclusion.
    pub(super) linearization: Linearization,
    pub(super) map_prior: MapPrior,
    /// The data's own information, the prior left out (for the covariance and each unknown's
    /// effective sample count).
    pub(super) cov_unscaled: DMatrix<f64>,
    /// Its Newey-West covariance (the data's, correlated residuals counted as fewer samples).
    pub(super) hac: DMatrix<f64>,
    pub(super) n_eff: Vec<f64>,
    pub(super) converged: bool,
    /// Ended where it could not remove what it was given as needed ([`Reuse::needed`]).
    pub(super) fell_short: bool,
    pub(super) iterations: usize,
    pub(super) jacobians: usize,
    pub(super) cost_initial: f64,
    pub(super) simulations: usize,
}

/// A calibration's search: the MAP estimate by Levenberg-Marquardt over re-simulations, each
/// step and Jacobian simulation judged on the fit part alone (and paused at its end). The
/// Jacobian is taken by finite differences in parallel (one simulation per difference group
/// and parameter; the common parts are exact and cost none), then reused while the step is
/// iterated (chord method).
///
/// `first` is the model at the first estimate where the caller has it (validate's own
/// simulation, its readings moved by each pair's common part; or the previous fit's run,
/// paused or whole); else it is simulated.
///
/// Each named parameter has its vehicle file's prior ([`guidance_model::vehicle::Param::prior_sigma`]),
/// centred on the setup's value: the estimate is the MAP one, found by Levenberg-Marquardt
/// with a trust region in prior widths, each step taken only where it lowers the MAP
/// objective, the Jacobian taken again (up to [`MAX_JACOBIANS`] in all) where the linear
/// model forecast a step badly. The covariance is the data's (Newey-West, model error,
/// jackknife, misfit ratio, split half) joined with the priors' information.
///
/// Each step is simulated beside the candidate a refusal of it would try next (the second
/// core is idle otherwise): a refused step then costs no round of its own. The search, and
/// every number it gives, are those of one step at a time; the extra simulation is wasted
/// where the step is taken.
///
/// `reuse`: the columns of an earlier calibration's last Jacobian on the same samples, taken
/// near this start (the selection's previous fit), and runs already simulated from this very
/// start with one unknown stepped (the diagnosis's): the first Jacobian simulates only the
/// columns it lacks. The search re-linearizes where its forecasts miss, as from any chord.
/// Where the earlier fit is not concluded yet, the reused columns' held-out rows are its
/// conclusion's ([`Searched::needs_previous`]).
#[allow(clippy::too_many_arguments)]
pub fn search(
    setup: &ModelSetup,
    pairs: &[(String, String, f64, f64)],
    names: &[String],
    fit: &FitSamples,
    first: Option<PartRun>,
    start_values: &[(String, f64)],
    reuse: Option<Reuse<'_>>,
    mut progress: impl FnMut(&str),
) -> Result<Searched, CompareError> {
    let start = setup.simulations();
    let np = pairs.len();
    let initial_params: Vec<f64> = names
        .iter()
        .map(|n| setup.parameter(n))
        .collect::<Result<_, _>>()?;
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
    // Difference columns by groups of distant pairs, then one column per named parameter.
    let positions = unit_positions(&setup.vehicle);
    let pair_at: Vec<usize> = pairs
        .iter()
        .map(|p| positions.get(p.0.as_str()).copied().unwrap_or(0))
        .collect();
    let mut runs: Vec<JacobianRun> = difference_groups(&pair_at)
        .into_iter()
        .map(JacobianRun::Differences)
        .collect();
    runs.extend((0..names.len()).map(JacobianRun::Parameter));
    // Each sample's row in the fit part's Jacobian or the held-out part's: the two are filled
    // directly (a whole-run matrix beside its fit rows would hold the fit part twice).
    let slot: Vec<(bool, usize)> = {
        let (mut nf, mut nh) = (0, 0);
        fit.samples
            .iter()
            .map(|f| {
                let c = if f.held_out { &mut nh } else { &mut nf };
                *c += 1;
                (f.held_out, *c - 1)
            })
            .collect()
    };
    let layout = Layout {
        pair_names: pairs.iter().map(|q| (q.0.clone(), q.1.clone())).collect(),
        names: names.to_vec(),
        np,
        p,
        initial_params,
        prior,
        fit_rows: (0..fit.samples.len())
            .filter(|&i| !fit.samples[i].held_out)
            .collect(),
        held_rows: (0..fit.samples.len())
            .filter(|&i| fit.samples[i].held_out)
            .collect(),
        slot,
        row_at: fit
            .samples
            .iter()
            .map(|f| positions.get(&*f.unit).copied())
            .collect(),
        pair_at,
        runs,
    };
    let Layout {
        fit_rows,
        held_rows,
        prior,
        runs,
        ..
    } = &layout;
    progress("calibration: model at the first estimate");
    let first = match first {
        Some(run) => run,
        None => PartRun::whole(setup.simulate(&layout.overrides(&theta))?),
    };
    let mut r_all = fit.residuals(&first.data);
    // The steps' runs, and the Jacobian's where the run is short enough to keep them, stop
    // at the fit part's end; the held-out part is simulated once the estimate is final.
    let pause_at = fit
        .fit_end_s(&first.data)
        .filter(|t| *t < setup.speed.t_end());
    let pause_jacobian = pause_at.filter(|_| setup.keeps_paused_runs());
    let mut run = first;
    let mut r = rows(&r_all, fit_rows);
    let n = r.len();
    if n <= p {
        return Err(CompareError::Data(format!(
            "calibration has {n} residuals for {p} unknowns: too little overlap between the fit window and the model"
        )));
    }
    let cost_initial = huber_cost(&r);
    let map_prior = MapPrior {
        sigma: prior.clone(),
        centre,
    };
    // Which earlier column, if any, stands for each of this layout's (by pair and name).
    let (reuse, stepped, needed) = match reuse {
        Some(r) => (Some(r.linearization), r.stepped, r.needed),
        None => (None, Vec::new(), None),
    };
    let reused_column = |col: usize| -> Option<usize> {
        let old = reuse?;
        if old.fit.nrows() != fit_rows.len() || old.held_rows != held_rows.len() {
            return None;
        }
        if col < 2 * np {
            (old.pairs == layout.pair_names).then_some(col)
        } else {
            let at = old.names.iter().position(|n| *n == names[col - 2 * np])?;
            Some(2 * old.pairs.len() + at)
        }
    };
    // Whether a Jacobian simulation's columns come from the earlier fit.
    let reused_run = |run: &JacobianRun| match run {
        JacobianRun::Differences(_) => reused_column(np).is_some(),
        JacobianRun::Parameter(j) => reused_column(2 * np + j).is_some(),
    };
    // Runs handed in that are one of the first Jacobian's simulations, bit for bit.
    let handed: Vec<Option<PartRun>> = {
        let mut stepped = stepped;
        runs.iter()
            .map(|run| {
                let o = layout.stepped_overrides(&theta, run);
                let at = stepped.iter().position(|(so, _)| same_overrides(so, &o))?;
                Some(stepped.swap_remove(at).1)
            })
            .collect()
    };
    let handed = std::sync::Mutex::new(handed);
    let jacobian_at = |theta: &[f64],
                       r_all: &[f64],
                       reuse_columns: bool|
     -> Result<(DMatrix<f64>, DMatrix<f64>, HeldColumns), CompareError> {
        let mut jac_fit = DMatrix::<f64>::zeros(fit_rows.len(), p);
        let mut jac_held = DMatrix::<f64>::zeros(held_rows.len(), p);
        let mut previous = Vec::new();
        if let Some(old) = reuse.filter(|_| reuse_columns) {
            for col in np..p {
                if let Some(c) = reused_column(col) {
                    jac_fit.set_column(col, &old.fit.column(c));
                    match &old.held {
                        Some(held) => jac_held.set_column(col, &held.column(c)),
                        None => previous.push((col, c)),
                    }
                }
            }
        }
        let todo: Vec<usize> = (0..runs.len())
            .filter(|&k| !(reuse_columns && reused_run(&runs[k])))
            .collect();
        // Common parts: exact, -1/scale on the pair's gap samples.
        for (k, (l, rr, _, _)) in pairs.iter().enumerate() {
            for (i, f) in fit.samples.iter().enumerate() {
                if f.is_gap && (*f.unit == **l || *f.unit == **rr) {
                    match layout.slot[i] {
                        (false, row) => jac_fit[(row, k)] = -1.0 / f.scale,
                        (true, row) => jac_held[(row, k)] = -1.0 / f.scale,
                    }
                }
            }
        }
        // A whole run is dropped as soon as its residuals are taken (a one-hour run's Jacobian
        // is nine runs of ~70 MB); a paused one is kept to be finished.
        let parts: Vec<Result<(Vec<f64>, Option<PartRun>), CompareError>> = todo
            .par_iter()
            .map(|&k| {
                let given = reuse_columns
                    .then(|| handed.lock().expect("not poisoned")[k].take())
                    .flatten();
                let part = match given {
                    Some(part) => part,
                    None => setup.simulate_part(
                        &layout.stepped_overrides(theta, &runs[k]),
                        pause_jacobian,
                    )?,
                };
                let rj = fit.residuals(&part.data);
                Ok((rj, (!part.is_whole()).then_some(part)))
            })
            .collect();
        let mut columns = Vec::new();
        for (&k, part) in todo.iter().zip(parts) {
            let (rj, part) = part?;
            let change: Vec<f64> = rj.iter().zip(r_all).map(|(a, b)| a - b).collect();
            layout.fill_column(&mut jac_fit, &change, &runs[k], theta, false);
            // The held-out rows once the estimate is final (the run's end, and the base's).
            columns.push((k, part.map_or(Held::Residuals(rj), Held::Run)));
        }
        Ok((
            jac_fit,
            jac_held,
            HeldColumns {
                theta: theta.to_vec(),
                base: Held::Current,
                columns,
                previous,
            },
        ))
    };
    // A Jacobian taken again: the old one freed first (a one-hour run's is hundreds of MB).
    let retake = |jac: &mut DMatrix<f64>,
                  jac_held: &mut DMatrix<f64>,
                  pending: &mut HeldColumns,
                  taken: &mut Taken,
                  theta: &[f64],
                  r_all: &[f64]|
     -> Result<(), CompareError> {
        *jac = DMatrix::zeros(0, 0);
        *jac_held = DMatrix::zeros(0, 0);
        pending.columns.clear();
        (*jac, *jac_held, *pending) = jacobian_at(theta, r_all, false)?;
        *taken = Taken {
            count: taken.count + 1,
            stale: false,
            at: theta.to_vec(),
        };
        Ok(())
    };
    let first_runs = runs.iter().filter(|run| !reused_run(run)).count();
    let given = handed
        .lock()
        .expect("not poisoned")
        .iter()
        .enumerate()
        .filter(|(k, h)| h.is_some() && !reused_run(&runs[*k]))
        .count();
    progress(&format!(
        "calibration: Jacobian ({} simulations, {} reused from the fit before, {given} from the diagnosis)",
        first_runs - given,
        runs.len() - first_runs
    ));
    let (mut jac, mut jac_held, mut pending) = jacobian_at(&theta, &r_all, true)?;
    // Runs handed in that this Jacobian did not take are of no later use.
    handed.lock().expect("not poisoned").clear();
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
    // Columns reused from the fit before were taken where it stood, not here.
    let mut taken = Taken {
        count: 1,
        stale: first_runs < runs.len(),
        at: theta.clone(),
    };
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
    // The candidate the search will try next if the step being simulated is refused, already
    // simulated beside it (its run, or `None` where the model refused it): a step is one
    // simulation, so the second core would otherwise wait.
    let mut speculated: Option<(Vec<f64>, Option<PartRun>)> = None;
    // Whether a step has been taken yet.
    let mut moved = false;
    // Where a search on a chord taken far from its estimate stopped, kept while a fresh
    // Jacobian confirms it: its answer stands unless the confirmed search lowers the objective
    // by more than the 0.1 % that ends a search.
    let mut chord: Option<Chord> = None;
    let objective_start = map_prior.cost(&r, &theta);
    let mut fell_short = false;
    // Before a Jacobian is taken again: whether it could not buy what the search needs.
    let ends_short =
        |jac: &DMatrix<f64>, r: &[f64], theta: &[f64], progress: &mut dyn FnMut(&str)| {
            let short = falls_short(needed, objective_start, jac, r, &map_prior, theta);
            if short {
                progress("calibration: ends here (it cannot remove what it needs)");
            }
            short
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
            if chord.is_none()
                && taken.stale
                && taken.count < max_jacobians
                && moved_far(&theta, &taken.at, prior, np)
            {
                progress("calibration: Jacobian again (the chord's minimum, confirmed here)");
                chord = Some(Chord {
                    objective: cost_now,
                    theta: theta.clone(),
                    r: r.clone(),
                    run: run.clone(),
                    jac: jac.clone(),
                    jac_held: jac_held.clone(),
                    pending: pending.clone(),
                });
                retake(
                    &mut jac,
                    &mut jac_held,
                    &mut pending,
                    &mut taken,
                    &theta,
                    &r_all,
                )?;
                continue;
            }
            converged = true;
            break;
        }
        progress(&format!("calibration: step {iterations}"));
        // What the refusal branch below would try next, from the same Jacobian: the damping
        // grown fourfold and the trust region cut to a quarter, unless it would stop or take
        // the Jacobian again instead.
        let if_refused = || -> Option<Vec<f64>> {
            let radius2 = radius_after_refusal(radius, widest(&delta), !moved)?;
            let refused = refused_in_a_row + 1;
            if refused >= MAX_REFUSED
                || (refused == 2 && taken.stale && taken.count < max_jacobians)
                || it + 1 >= MAX_STEPS
            {
                return None;
            }
            let mut lambda2 = lambda * 4.0;
            for _ in 0..30 {
                let (d, _) = irls_step_map(&jac, &r, &map_prior, &theta, lambda2)?;
                if widest(&d) <= radius2 {
                    return Some((0..p).map(|j| theta[j] + d[j]).collect());
                }
                lambda2 = (4.0 * lambda2).max(1.0);
            }
            None
        };
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        // A step the model refuses (a mass below 0, say) is a step refused.
        let run_of_cand = match speculated.take() {
            Some((c, run)) if same(&c, &cand) => run,
            _ => match if_refused() {
                Some(next) => {
                    let (run, run_next) = rayon::join(
                        || setup.simulate_part(&layout.overrides(&cand), pause_at).ok(),
                        || setup.simulate_part(&layout.overrides(&next), pause_at).ok(),
                    );
                    speculated = Some((next, run_next));
                    run
                }
                None => setup.simulate_part(&layout.overrides(&cand), pause_at).ok(),
            },
        };
        let tried = run_of_cand.map(|run_c| {
            let r_all_c = fit.residuals(&run_c.data);
            let r_c = rows(&r_all_c, fit_rows);
            (run_c, r_all_c, r_c)
        });
        let gain = tried.as_ref().map_or(f64::NEG_INFINITY, |(_, _, r_c)| {
            cost_now - map_prior.cost(r_c, &cand)
        });
        if gain >= 0.0 {
            let (run_c, r_all_c, r_c) = tried.expect("simulated");
            speculated = None;
            refused_in_a_row = 0;
            theta = cand;
            moved = true;
            r = r_c;
            let before = std::mem::replace(&mut run, run_c);
            let r_before = std::mem::replace(&mut r_all, r_all_c);
            // The Jacobian's base is the run it was taken at, no longer the current one.
            if matches!(pending.base, Held::Current) {
                pending.base = if before.is_whole() {
                    Held::Residuals(r_before)
                } else {
                    Held::Run(before)
                };
            }
            let quality = if forecast > 0.0 { gain / forecast } else { 1.0 };
            if quality > 0.75 {
                lambda = (lambda / 3.0).max(LM_LAMBDA_MIN);
                radius = (2.0 * radius).min(TRUST_RADIUS_MAX);
            } else if quality < 0.25 {
                lambda *= 2.0;
                radius *= 0.5;
            }
            // Converged once a step buys less than 0.1 % of the cost, on a Jacobian taken
            // near the estimate.
            // (Where the Jacobian was taken far from the estimate, the next iteration's check
            // confirms the stop on a fresh one.)
            if (gain < 1e-3 * cost_now || small)
                && !(chord.is_none()
                    && taken.count < max_jacobians
                    && moved_far(&theta, &taken.at, prior, np))
            {
                converged = true;
                break;
            }
            taken.stale = true;
            if quality < 0.5 && taken.count < max_jacobians {
                if ends_short(&jac, &r, &theta, &mut progress) {
                    fell_short = true;
                    break;
                }
                progress("calibration: Jacobian again (the linear forecast missed)");
                retake(
                    &mut jac,
                    &mut jac_held,
                    &mut pending,
                    &mut taken,
                    &theta,
                    &r_all,
                )?;
            }
        } else {
            refused_in_a_row += 1;
            lambda *= 4.0;
            let shrunk = radius_after_refusal(radius, widest(&delta), !moved);
            radius = shrunk.unwrap_or(0.0);
            if shrunk.is_none() {
                if taken.stale && taken.count < max_jacobians {
                    if ends_short(&jac, &r, &theta, &mut progress) {
                        fell_short = true;
                        break;
                    }
                    // The chord Jacobian was taken elsewhere: linearize here and go on.
                    progress("calibration: Jacobian again (no step of the old one helps)");
                    retake(
                        &mut jac,
                        &mut jac_held,
                        &mut pending,
                        &mut taken,
                        &theta,
                        &r_all,
                    )?;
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
            if refused_in_a_row == 2 && taken.stale && taken.count < max_jacobians {
                if ends_short(&jac, &r, &theta, &mut progress) {
                    fell_short = true;
                    break;
                }
                progress("calibration: Jacobian again (two steps refused)");
                retake(
                    &mut jac,
                    &mut jac_held,
                    &mut pending,
                    &mut taken,
                    &theta,
                    &r_all,
                )?;
            }
        }
    }
    if let Some(c) = chord.take() {
        if map_prior.cost(&r, &theta) > (1.0 - 1e-3) * c.objective {
            (theta, r, run, jac, jac_held, pending) =
                (c.theta, c.r, c.run, c.jac, c.jac_held, c.pending);
        }
    }
    // The data's own information on the unknowns (the prior left out, but for a ridge a
    // millionth of it so that an unknown the run does not see stays finite): every variance
    // term of the conclusion is the data's; the prior joins them at the end.
    let ridge = MapPrior {
        sigma: prior.iter().map(|s| s.map(|s| s * 1e3)).collect(),
        centre: theta.clone(),
    };
    let Some((_, cov_unscaled)) = irls_step_map(&jac, &r, &ridge, &theta, 0.0) else {
        return Err(singular());
    };
    let (n, p) = jac.shape();
    let hac = hac_covariance(&jac, &r, &fit_series(fit, fit_rows), &cov_unscaled, n, p);
    let n_eff = effective_samples(&r, &cov_unscaled, &hac);
    let linearization = Linearization {
        pairs: layout.pair_names.clone(),
        names: layout.names.clone(),
        fit: jac,
        held: None,
        held_rows: held_rows.len(),
    };
    Ok(Searched {
        layout,
        theta,
        r,
        run,
        pending,
        jac_held,
        linearization,
        map_prior,
        cov_unscaled,
        hac,
        n_eff,
        converged,
        fell_short,
        iterations,
        jacobians: taken.count,
        cost_initial,
        simulations: setup.simulations() - start,
    })
}

/// Residuals of one unit and signal are correlated in time wherever the model misses smoothly
/// (a slow bus samples smooth dynamics): the series each fit row belongs to, for the
/// Newey-West form, which sums the score contributions over each series' correlation length.
pub(super) fn fit_series<'a>(fit: &'a FitSamples, fit_rows: &[usize]) -> Vec<(&'a str, bool)> {
    fit_rows
        .iter()
        .map(|&i| (&*fit.samples[i].unit, fit.samples[i].is_gap))
        .collect()
}

/// Each unknown's effective sample count, as its Newey-West and independent-sample variances
/// have it (correlated residuals count as fewer samples): `n iid / hac`, within 1..n.
fn effective_samples(r: &[f64], cov_unscaled: &DMatrix<f64>, hac: &DMatrix<f64>) -> Vec<f64> {
    let (n, p) = (r.len(), hac.ncols());
    let s2 = 2.0 * huber_cost(r) / (n - p) as f64;
    (0..p)
        .map(|j| {
            let (a, b) = (cov_unscaled[(j, j)] * s2, hac[(j, j)]);
            if a > 0.0 && b > 0.0 {
                (n as f64 * a / b).clamp(1.0, n as f64)
            } else {
                n as f64
            }
        })
        .collect()
}

impl Searched {
    /// The MAP objective at the estimate: the fit rows' robust cost plus the priors' terms.
    pub fn objective(&self) -> f64 {
        huber_cost(&self.r) + self.map_prior.quadratic(&self.theta)
    }

    pub fn cost_final(&self) -> f64 {
        huber_cost(&self.r)
    }

    /// The fit rows.
    pub fn residuals(&self) -> usize {
        self.r.len()
    }

    /// The least effective sample count of any unknown.
    pub fn effective_samples(&self) -> f64 {
        let n = self.r.len() as f64;
        self.n_eff.iter().copied().fold(n, f64::min)
    }

    /// Each pair's names, common offset and difference at the estimate.
    pub fn pair_offsets(&self) -> Vec<(String, String, f64, f64)> {
        let np = self.layout.np;
        self.layout
            .pair_names
            .iter()
            .enumerate()
            .map(|(k, (l, r))| (l.clone(), r.clone(), self.theta[k], self.theta[np + k]))
            .collect()
    }

    /// Each named parameter: its name, its prior's centre, its estimate and its prior sigma.
    pub fn parameters(&self) -> Vec<(&str, f64, f64, Option<f64>)> {
        let np = self.layout.np;
        self.layout
            .names
            .iter()
            .enumerate()
            .map(|(j, n)| {
                let at = 2 * np + j;
                (
                    n.as_str(),
                    self.layout.initial_params[j],
                    self.theta[at],
                    self.layout.prior[at],
                )
            })
            .collect()
    }

    pub fn overrides(&self) -> Vec<(String, f64)> {
        self.layout.overrides(&self.theta)
    }

    /// The estimate's run: to the fit part's end where the search paused it.
    pub fn run(&self) -> &PartRun {
        &self.run
    }

    /// The last Jacobian: its fit rows (its held-out rows once concluded).
    pub(crate) fn linearization(&self) -> &Linearization {
        &self.linearization
    }

    /// Whether the conclusion needs the earlier fit's held-out columns: its last Jacobian is
    /// still the first, with columns of an earlier fit that was not concluded yet.
    pub fn needs_previous(&self) -> bool {
        !self.pending.previous.is_empty()
    }

    /// Whether it ended short of what it needed ([`Reuse::needed`]), before a Jacobian that
    /// could not have bought it.
    pub fn fell_short(&self) -> bool {
        self.fell_short
    }
}

/// What a calibration may take from the one before it on the same samples.
pub struct Reuse<'a> {
    /// Its last Jacobian's columns.
    pub linearization: &'a Linearization,
    /// Runs from this calibration's start with one unknown stepped, each with the overrides
    /// it ran with: used where one is exactly a first-Jacobian simulation.
    pub stepped: Vec<(Vec<(String, f64)>, PartRun)>,
    /// What the search must remove of the MAP objective to be of use (a selection trial's
    /// share of its threshold): where it would take a Jacobian again, but even the old one's
    /// forecast cannot reach this, it ends instead ([`Searched::fell_short`]).
    pub needed: Option<f64>,
}

/// The same overrides, in any order, to the bit.
fn same_overrides(a: &[(String, f64)], b: &[(String, f64)]) -> bool {
    let key = |o: &[(String, f64)]| {
        let mut v: Vec<(String, u64)> = o.iter().map(|(k, x)| (k.clone(), x.to_bits())).collect();
        v.sort();
        v
    };
    a.len() == b.len() && key(a) == key(b)
}

/// Where a Jacobian's held-out rows will come from, once the estimate is final.
#[derive(Clone)]
pub(super) enum Held {
    /// The calibration's current run (the Jacobian's base while no step has been taken since).
    Current,
    /// A whole run's residuals.
    Residuals(Vec<f64>),
    /// A run paused at the fit part's end.
    Run(PartRun),
}

/// The last Jacobian's held-out columns still to fill: its estimate, its base run and each
/// simulated column's run (reused columns came with theirs).
#[derive(Clone)]
pub(super) struct HeldColumns {
    pub(super) theta: Vec<f64>,
    pub(super) base: Held,
    pub(super) columns: Vec<(usize, Held)>,
    /// Columns (here, in the earlier fit's Jacobian) reused from an earlier fit that was not
    /// concluded yet: their held-out rows are its conclusion's.
    pub(super) previous: Vec<(usize, usize)>,
}

/// A calibration's last Jacobian (fit and held-out rows) and its column layout: the pairs'
/// common parts, their differences, then each named parameter.
pub struct Linearization {
    pub(super) pairs: Vec<(String, String)>,
    pub(super) names: Vec<String>,
    pub(super) fit: DMatrix<f64>,
    /// The held-out rows: `None` until its calibration is concluded.
    pub(super) held: Option<DMatrix<f64>>,
    pub(super) held_rows: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ten residuals of 0.5 noise units on one unknown that moves them all alike (within
    /// Huber's k: the cost is 0.5 sum r^2 = 1.25, all of it the Gauss-Newton step's to remove).
    fn case() -> (DMatrix<f64>, Vec<f64>) {
        (DMatrix::from_element(10, 1, 1.0), vec![0.5; 10])
    }

    #[test]
    fn a_search_falls_short_where_what_it_removed_and_its_forecast_are_under_what_it_needs() {
        let (jac, r) = case();
        let free = MapPrior {
            sigma: vec![None],
            centre: vec![0.0],
        };
        // 0.75 removed already (the start was at 2.0), 1.25 forecast: 2.0 within reach.
        assert!(!falls_short(Some(1.99), 2.0, &jac, &r, &free, &[0.0]));
        assert!(falls_short(Some(2.01), 2.0, &jac, &r, &free, &[0.0]));
        assert!(!falls_short(None, 2.0, &jac, &r, &free, &[0.0]));
        // A prior of sigma 1 centred where it stands: the step is -g / A = -5 / 11, the
        // forecast g^2 / (2 A) = 25 / 22 (by hand), nothing removed yet.
        let tied = MapPrior {
            sigma: vec![Some(1.0)],
            centre: vec![0.0],
        };
        let rest = 25.0 / 22.0;
        assert!(!falls_short(
            Some(rest - 1e-9),
            1.25,
            &jac,
            &r,
            &tied,
            &[0.0]
        ));
        assert!(falls_short(
            Some(rest + 1e-9),
            1.25,
            &jac,
            &r,
            &tied,
            &[0.0]
        ));
    }
}
