//! A calibration's conclusion, once its search is over: the held-out part of the estimate's
//! run and of its last Jacobian's runs, simulated in one parallel round, then the covariance
//! of the estimate (the data's variance terms, `uncertainty.rs`, joined with the priors; the
//! data's information matrix and the effective samples, which need the fit rows only, are the
//! search's).

use super::*;
use crate::run_data::RunData;
use crate::CompareError;
use rayon::prelude::*;

impl Searched {
    /// The calibration: the estimate's whole run, the last Jacobian's held-out rows, and the
    /// covariance. `previous` is the earlier fit whose columns the last Jacobian reused,
    /// concluded; it is needed only where [`Searched::needs_previous`].
    pub fn conclude(
        self,
        setup: &ModelSetup,
        fit: &FitSamples,
        previous: Option<&Linearization>,
    ) -> Result<Fitted, CompareError> {
        let Searched {
            layout,
            theta,
            r,
            run,
            pending,
            mut jac_held,
            mut linearization,
            map_prior,
            cov_unscaled,
            hac,
            n_eff,
            converged,
            fell_short: _,
            iterations,
            jacobians,
            cost_initial,
            simulations,
        } = self;
        let Layout {
            names,
            np,
            p,
            initial_params,
            prior,
            fit_rows,
            held_rows,
            runs,
            pair_names,
            ..
        } = &layout;
        let (np, p) = (*np, *p);
        let jac = &linearization.fit;
        let n = r.len();
        let HeldColumns {
            theta: jac_theta,
            base,
            columns,
            previous: from_previous,
        } = pending;
        if !from_previous.is_empty() {
            let held = previous
                .and_then(|l| l.held.as_ref())
                .expect("the earlier fit concluded before the one that reused its columns");
            for (col, c) in from_previous {
                jac_held.set_column(col, &held.column(c));
            }
        }
        // The estimate is final: the rest of its run and of the last Jacobian's runs (the
        // held-out rows), all at once.
        let mut to_finish = Vec::new();
        let mut at = |h: Held| match h {
            Held::Run(part) => {
                to_finish.push(part);
                Held::Run(PartRun::whole(RunData::default()))
            }
            other => other,
        };
        let base = at(base);
        let columns: Vec<(usize, Held)> = columns.into_iter().map(|(k, h)| (k, at(h))).collect();
        // The others' residuals only: their runs dropped as each is finished.
        let (run, finished) = rayon::join(
            || setup.finish(run),
            || -> Vec<Result<Vec<f64>, CompareError>> {
                to_finish
                    .into_par_iter()
                    .map(|p| Ok(fit.residuals(&setup.finish(p)?)))
                    .collect()
            },
        );
        // A step is judged on the fit part: a model that fails only past it (not finite, too
        // stiff) is found here, where a whole-run step would have been refused.
        let run = run.map_err(|e| {
            CompareError::Model(format!(
                "calibration: the estimate's run fails past the fit part, which alone accepted it: {e}"
            ))
        })?;
        let mut finished = finished.into_iter();
        let r_all = fit.residuals(&run);
        debug_assert!(rows(&r_all, fit_rows)
            .iter()
            .zip(&r)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        let mut residuals_of = |h: Held| -> Result<Vec<f64>, CompareError> {
            Ok(match h {
                Held::Current => r_all.clone(),
                Held::Residuals(v) => v,
                Held::Run(_) => finished.next().expect("a finished run")?,
            })
        };
        let r_base = residuals_of(base)?;
        for (k, h) in columns {
            let rc = residuals_of(h)?;
            let change: Vec<f64> = rc.iter().zip(&r_base).map(|(a, b)| a - b).collect();
            layout.fill_column(&mut jac_held, &change, &runs[k], &jac_theta, true);
        }
        let s2 = 2.0 * huber_cost(&r) / (n - p) as f64;
        let iid = &cov_unscaled * s2;
        let mut cov = hac;
        // Model error: where the calibrated model still misses by more than the noise
        // (residuals are in noise units, an exact model's mean square is 1), the unexplained
        // part could be traded for a change of each unknown as large as that misfit over the
        // unknown's own sensitivity on the samples it moves. It is added in quadrature: no
        // correlation in time can show a bias that the whole run shares.
        let model_var = model_error_variance(jac, &r, p);
        for (j, v) in model_var.iter().enumerate() {
            cov[(j, j)] += v;
        }
        // Delete-one-block jackknife over the fit window cut in time into blocks (each block a
        // stretch of line: straight, transition, arc): a model that misses differently along
        // the line moves the estimate from block to block, which no single-block statistic
        // shows. One linear step per deleted block from the final estimate; no new simulation.
        if let Some(jack) = jackknife_variance(jac, &r, fit_rows, fit, JACKKNIFE_BLOCKS) {
            widen_to(&mut cov, jack.into_iter());
        }
        // Never below the independent-sample figure (a short series can under-count).
        widen_to(&mut cov, (0..p).map(|j| iid[(j, j)]));
        // Where the calibrated model still misses the rows an unknown moves by more than their
        // noise, the fit is inconsistent there and its sigma is scaled by the misfit ratio (the
        // Birge ratio, the Particle Data Group's scale factor, taken per unknown on its own
        // rows): a bias that the model error projects onto the unknown shows in no resampling.
        let ratio = local_misfit_ratio(jac, &r);
        let scaled: Vec<f64> = (0..p)
            .map(|j| cov[(j, j)] * ratio[j].max(1.0).powi(2))
            .collect();
        widen_to(&mut cov, scaled.into_iter());
        // Split-half check: one linear step on the held-out part alone from the final
        // estimate. The gap between the two halves' estimates sees what the covariance cannot
        // (model misfit correlated in time); each sigma is widened to it, correlations kept.
        let held = if held_rows.len() > p {
            irls_step(&jac_held, &rows(&r_all, held_rows)).map(|(d, _)| d)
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
        let pair_offsets = pair_names
            .iter()
            .enumerate()
            .map(|(k, (l, rr))| {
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
                identified: identified(
                    theta[2 * np + j],
                    sd(2 * np + j),
                    prior[2 * np + j],
                    setup
                        .vehicle
                        .table
                        .get(name)
                        .is_some_and(|q| q.sigma.is_none()),
                ),
                effective_samples: Some(n_eff[2 * np + j]),
            })
            .collect();
        let calibration = Calibration {
            parameters,
            pairs: pair_offsets,
            iterations,
            simulations,
            converged,
            cost_initial,
            cost_final: huber_cost(&r),
            prior_cost: map_prior.quadratic(&theta),
            effective_samples: n_eff.iter().copied().fold(n as f64, f64::min),
            jacobians,
            residuals: n,
            held_out_residuals: held_rows.len(),
            sample_stride: fit.stride,
        };
        let overrides = layout.overrides(&theta);
        linearization.held = Some(jac_held);
        Ok((calibration, overrides, run, linearization))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::TimeMap;
    use guidance_model::{Line, SimConfig, SpeedProfile, Vehicle};
    use std::path::Path;

    /// A calibration concluded at once: `compare`'s order without `--calibrate auto`.
    #[allow(clippy::too_many_arguments)]
    fn calibrate(
        setup: &ModelSetup,
        pairs: &[(String, String, f64, f64)],
        names: &[String],
        fit: &FitSamples,
        first: Option<RunData>,
        start_values: &[(String, f64)],
        reuse: Option<Reuse<'_>>,
        progress: impl FnMut(&str),
    ) -> Result<Fitted, CompareError> {
        let previous = reuse.as_ref().map(|r| r.linearization);
        let first = first.map(PartRun::whole);
        search(
            setup,
            pairs,
            names,
            fit,
            first,
            start_values,
            reuse,
            progress,
        )?
        .conclude(setup, fit, previous)
    }

    /// `--calibrate auto`'s order (the base searched, a trial searched from it, the base
    /// concluded only then, if at all) gives the calibrations that concluding each fit at once
    /// gives, to the bit.
    #[test]
    fn a_trial_after_a_base_left_unconcluded_is_the_one_after_a_concluded_base() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
        let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
        // Into the first transition at 40 km/h, then slower.
        let speed =
            SpeedProfile::from_samples(&[(0.0, 11.0), (5.0, 11.0), (9.0, 7.0)], 10.0).unwrap();
        // BS3: with the W-method both trials re-linearize here (measured), and the trial that
        // keeps its first Jacobian is one of the two kinds this holds to the bit.
        let cfg = SimConfig {
            settle_s: 0.5,
            start_s_m: Some(120.0),
            method: guidance_model::solver::Method::Bs3,
            ..SimConfig::default()
        };
        let setup = ModelSetup::new(vehicle, line, speed, cfg);
        let truth = [
            ("load_split".to_string(), 0.03),
            ("aux_spring_n_per_m".to_string(), 185_000.0),
            ("magnet_mass_kg".to_string(), 560.0),
        ];
        let measured = setup.simulate(&truth).unwrap();
        let simulated = setup.simulate(&[]).unwrap();
        let units: Vec<String> = measured.units.keys().cloned().collect();
        let map = TimeMap::new(&measured, &simulated, 0.0);
        let pairs =
            crate::compare::first_pair_offsets(&measured, &simulated, &map, &setup.vehicle, &units);
        let (samples, stride) =
            crate::compare::fit_samples(&measured, &simulated, &map, &units, 5.0);
        let fit = FitSamples::new(samples, &measured, 0.0, stride);
        let base = vec!["load_split".to_string()];
        let quiet = |_: &str| {};
        let json = |f: &Fitted| {
            format!(
                "{} {:?} {:?} {:?} {:?}",
                serde_json::to_string(&f.0).unwrap(),
                f.1,
                f.2.units,
                f.3.fit,
                f.3.held
            )
        };
        let b = calibrate(
            &setup,
            &pairs,
            &base,
            &fit,
            Some(simulated.clone()),
            &[],
            None,
            quiet,
        )
        .unwrap();
        // A trial that re-linearizes (the spring is off) and one whose first Jacobian, the
        // base's columns among them, is its last (the damping is right as it is).
        let mut needed = Vec::new();
        for added in ["aux_spring_n_per_m", "secondary_damping_ns_per_m"] {
            let trial = vec!["load_split".to_string(), added.to_string()];
            // Each fit concluded at once.
            let reuse = Reuse {
                linearization: &b.3,
                stepped: Vec::new(),
                needed: None,
            };
            let t = calibrate(
                &setup,
                &b.0.pair_starts(),
                &trial,
                &fit,
                Some(b.2.clone()),
                &b.1,
                Some(reuse),
                quiet,
            )
            .unwrap();
            // The base searched, the trial searched from its paused run and its Jacobian
            // without held-out rows, then each concluded.
            let bs = search(
                &setup,
                &pairs,
                &base,
                &fit,
                Some(PartRun::whole(simulated.clone())),
                &[],
                None,
                quiet,
            )
            .unwrap();
            assert!(!bs.run().is_whole(), "the base moved: its run is paused");
            assert!(bs.linearization().held.is_none());
            assert_eq!(bs.objective(), b.0.cost_final + b.0.prior_cost);
            assert_eq!(bs.effective_samples(), b.0.effective_samples);
            let reuse = Reuse {
                linearization: bs.linearization(),
                stepped: Vec::new(),
                needed: None,
            };
            let ts = search(
                &setup,
                &bs.pair_offsets(),
                &trial,
                &fit,
                Some(bs.run().clone()),
                &bs.overrides(),
                Some(reuse),
                quiet,
            )
            .unwrap();
            needed.push(ts.needs_previous());
            let b2 = bs.conclude(&setup, &fit, None).unwrap();
            let t2 = ts.conclude(&setup, &fit, Some(&b2.3)).unwrap();
            assert!(json(&b2) == json(&b), "the base differs");
            assert!(json(&t2) == json(&t), "the trial with {added} differs");
            assert_eq!(t.0.jacobians > 1, !needed[needed.len() - 1], "{added}");
        }
        assert_eq!(needed, [false, true], "one trial of each kind");
    }
}
