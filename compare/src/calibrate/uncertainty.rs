//! The estimate's covariance: the jackknife, the model-error term, the misfit ratio and the
//! Newey-West form.

use super::*;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Blocks of the jackknife: eight stretches of the fit window.
pub(super) const JACKKNIFE_BLOCKS: usize = 8;

/// Delete-one-block jackknife variance of each unknown: `(K-1)/K sum (d_k - mean d)^2`, with
/// `d_k` the IRLS step on the rows outside block `k` (blocks: equal spans of time).
pub(super) fn jackknife_variance(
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
pub(super) fn moved_rows(jac: &DMatrix<f64>, j: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
    let col = jac.column(j);
    let top = col.amax();
    col.into_iter()
        .copied()
        .enumerate()
        .filter(move |&(_, x)| top > 0.0 && x.abs() >= 0.1 * top)
}

/// Per unknown: the misfit beyond the noise on the rows it moves, over its mean squared
/// sensitivity there: `max(0, mean r^2 - 1) / mean J^2`.
pub(super) fn model_error_variance(jac: &DMatrix<f64>, r: &[f64], p: usize) -> Vec<f64> {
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
pub(super) fn local_misfit_ratio(jac: &DMatrix<f64>, r: &[f64]) -> Vec<f64> {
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
pub(super) fn autocorrelation(r: &[f64], lag: usize) -> f64 {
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
pub(super) fn widen_to(cov: &mut DMatrix<f64>, v: impl Iterator<Item = f64>) {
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
pub(super) fn hac_covariance(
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
    /// The Huber IRLS fixed point, iterated far past where `irls_step` stops.
    fn irls_by_the_book(jac: &DMatrix<f64>, r: &[f64]) -> DVector<f64> {
        let mut delta = DVector::zeros(jac.ncols());
        for _ in 0..200 {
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
    fn the_prior_holds_an_unknown_the_data_do_not_see_and_yields_to_one_they_do() {
        // Column 0 (an offset, no prior) is well seen; column 1 (a parameter, prior 2 about
        // 10, now at 10) is seen nowhere: the data alone are singular.
        let n = 50;
        let jac = DMatrix::from_fn(n, 2, |i, j| if j == 0 { 1.0 + (i % 3) as f64 } else { 0.0 });
        let r: Vec<f64> = (0..n).map(|i| -(1.0 + (i % 3) as f64) * 0.5).collect();
        assert!(
            irls_step(&jac, &r).is_none(),
            "the data alone cannot fix column 1"
        );
        let prior = MapPrior {
            sigma: vec![None, Some(2.0)],
            centre: vec![0.0, 10.0],
        };
        let (d, inv) = irls_step_map(&jac, &r, &prior, &[0.0, 10.0], 0.0).unwrap();
        assert!((d[0] - 0.5).abs() < 1e-12 && d[1].abs() < 1e-12, "{d}");
        // Its posterior variance is the prior's: not identified.
        assert!((inv[(1, 1)] - 4.0).abs() < 1e-12);
        assert!(!identified(10.0, inv[(1, 1)].sqrt(), Some(2.0), true));
        // Away from the centre, the prior pulls it back; damping (in prior widths) shortens
        // the parameter's step and leaves the offset's.
        let (d, _) = irls_step_map(&jac, &r, &prior, &[0.0, 16.0], 0.0).unwrap();
        assert!((d[1] + 6.0).abs() < 1e-12, "{d}");
        let (d, _) = irls_step_map(&jac, &r, &prior, &[0.0, 16.0], 3.0).unwrap();
        assert!(
            (d[1] + 1.5).abs() < 1e-12 && (d[0] - 0.5).abs() < 1e-12,
            "{d}"
        );
        // A column the data see well: the data's answer, nearly untouched by the prior.
        let jac = DMatrix::from_fn(
            n,
            2,
            |i, j| if j == 0 { 1.0 } else { (i as f64 - 25.0) / 5.0 },
        );
        let r: Vec<f64> = (0..n).map(|i| -3.0 * (i as f64 - 25.0) / 5.0).collect();
        let (d, inv) = irls_step_map(&jac, &r, &prior, &[0.0, 10.0], 0.0).unwrap();
        assert!((d[1] - 3.0).abs() < 0.01, "{d}");
        assert!(identified(13.0, inv[(1, 1)].sqrt(), Some(2.0), true));
        assert!(MapPrior::cost(&prior, &[0.0; 3], &[5.0, 14.0]) == 2.0);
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
            let (d, inv) = irls_step(&jac, &r).unwrap();
            let want = irls_by_the_book(&jac, &r);
            // Within the stop's thousandth of a standard error of the fixed point (twice it:
            // the stop extrapolates the rate from two changes).
            for j in 0..p {
                let se = inv[(j, j)].sqrt();
                assert!(
                    (d[j] - want[j]).abs() < 2e-3 * se,
                    "share {share}, unknown {j}: {} against {} (se {se})",
                    d[j],
                    want[j]
                );
            }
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
