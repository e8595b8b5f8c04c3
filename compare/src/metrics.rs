//! Goodness-of-fit of a candidate signal (the model) against a reference (the measurement),
//! both sampled at the same instants: error statistics, MATLAB's NRMSE fit, Pearson r, Theil's
//! inequality with its decomposition, and the ISO/TS 18571 rating.

use crate::iso18571::{self, IsoError, IsoRating};
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub n: usize,
    pub rmse: f64,
    pub max_abs_error: f64,
    /// mean(candidate - reference).
    pub bias: f64,
    /// 100 (1 - ||y - ŷ|| / ||y - ȳ||), as MATLAB's `compare`; 100 is a perfect fit, it falls
    /// without bound below 0 for a fit worse than the reference's mean.
    pub nrmse_fit_pct: f64,
    pub pearson_r: f64,
    /// Theil's U1 = RMSE / (rms(y) + rms(ŷ)), 0 perfect, 1 worst.
    pub theil_u: f64,
    /// Shares of the mean squared error (they add to 1): bias, unequal variance, imperfect
    /// covariance (the unsystematic rest).
    pub theil_bias_share: f64,
    pub theil_variance_share: f64,
    pub theil_covariance_share: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Scores {
    #[serde(flatten)]
    pub error: ErrorStats,
    /// `None` when the signal is too short for the ISO rating.
    pub iso: Option<IsoRating>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MetricError {
    #[error("no samples to score")]
    Empty,
    #[error("reference has {reference} samples, candidate {candidate}")]
    LengthMismatch { reference: usize, candidate: usize },
    #[error("sample {0} is not a finite number")]
    NotFinite(usize),
    #[error("ISO 18571: {0}")]
    Iso(#[from] IsoError),
}

pub fn error_stats(reference: &[f64], candidate: &[f64]) -> Result<ErrorStats, MetricError> {
    if reference.len() != candidate.len() {
        return Err(MetricError::LengthMismatch {
            reference: reference.len(),
            candidate: candidate.len(),
        });
    }
    let n = reference.len();
    if n == 0 {
        return Err(MetricError::Empty);
    }
    if let Some(k) = (0..n).find(|&k| !reference[k].is_finite() || !candidate[k].is_finite()) {
        return Err(MetricError::NotFinite(k));
    }
    let nf = n as f64;
    let (my, mc) = (
        reference.iter().sum::<f64>() / nf,
        candidate.iter().sum::<f64>() / nf,
    );
    let (mut sse, mut sst, mut max_abs, mut syy, mut scc) = (0.0, 0.0, 0.0f64, 0.0, 0.0);
    let (mut vy, mut vc, mut cyc) = (0.0, 0.0, 0.0);
    for (y, c) in reference.iter().zip(candidate) {
        let e = c - y;
        sse += e * e;
        max_abs = max_abs.max(e.abs());
        sst += (y - my).powi(2);
        syy += y * y;
        scc += c * c;
        vy += (y - my).powi(2);
        vc += (c - mc).powi(2);
        cyc += (y - my) * (c - mc);
    }
    let mse = sse / nf;
    let rmse = mse.sqrt();
    let (sy, sc) = ((vy / nf).sqrt(), (vc / nf).sqrt());
    let r = cyc / (vy * vc).sqrt();
    let shares = |x: f64| if mse > 0.0 { x / mse } else { 0.0 };
    Ok(ErrorStats {
        n,
        rmse,
        max_abs_error: max_abs,
        bias: mc - my,
        nrmse_fit_pct: 100.0 * (1.0 - sse.sqrt() / sst.sqrt()),
        pearson_r: r,
        theil_u: if rmse == 0.0 {
            0.0
        } else {
            rmse / ((syy / nf).sqrt() + (scc / nf).sqrt())
        },
        theil_bias_share: shares((mc - my).powi(2)),
        theil_variance_share: shares((sc - sy).powi(2)),
        theil_covariance_share: shares(2.0 * (1.0 - r) * sc * sy),
    })
}

/// Every metric; the ISO rating needs both on one uniform grid (the caller's job) and at least
/// [`iso18571::MIN_SAMPLES`] samples, else it is `None`.
pub fn score(reference: &[f64], candidate: &[f64]) -> Result<Scores, MetricError> {
    let error = error_stats(reference, candidate)?;
    let iso = if reference.len() >= iso18571::MIN_SAMPLES {
        Some(iso18571::rate(reference, candidate)?)
    } else {
        None
    };
    Ok(Scores { error, iso })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_case() {
        let y = [1.0, 2.0, 3.0, 4.0];
        let c = [1.5, 2.0, 2.5, 5.0];
        let s = error_stats(&y, &c).unwrap();
        // errors 0.5, 0, -0.5, 1: sse 1.5, sst 5.
        assert!((s.rmse - (1.5f64 / 4.0).sqrt()).abs() < 1e-15);
        assert_eq!(s.max_abs_error, 1.0);
        assert!((s.bias - 0.25).abs() < 1e-15);
        assert!((s.nrmse_fit_pct - 100.0 * (1.0 - (1.5f64 / 5.0).sqrt())).abs() < 1e-12);
        // Means 2.5 and 2.75; deviations (-1.5, -0.5, 0.5, 1.5) and (-1.25, -0.75, -0.25,
        // 2.25): sums of squares 5 and 7.25, cross products 5.5.
        let r = 5.5 / (5.0f64 * 7.25).sqrt();
        assert!((s.pearson_r - r).abs() < 1e-15, "r {} for {r}", s.pearson_r);
        // U1 = RMSE / (rms y + rms c): sum y^2 = 30, sum c^2 = 37.5.
        let u = (1.5f64 / 4.0).sqrt() / ((30.0f64 / 4.0).sqrt() + (37.5f64 / 4.0).sqrt());
        assert!((s.theil_u - u).abs() < 1e-15);
        // The mean squared error 0.375 splits into bias 0.25^2, unequal spread
        // (sigma_c - sigma_y)^2 and the covariance rest 2 (1 - r) sigma_c sigma_y, with the
        // population sigmas sqrt(5 / 4) and sqrt(7.25 / 4).
        let (sy, sc) = ((5.0f64 / 4.0).sqrt(), (7.25f64 / 4.0).sqrt());
        let mse = 0.375;
        assert!((s.theil_bias_share - 0.0625 / mse).abs() < 1e-15);
        assert!((s.theil_variance_share - (sc - sy).powi(2) / mse).abs() < 1e-15);
        assert!((s.theil_covariance_share - 2.0 * (1.0 - r) * sc * sy / mse).abs() < 1e-14);
        // Which are 1/6, 0.1389 and 0.6944 of it: an identity of the three, checked last.
        assert!((s.theil_bias_share - 1.0 / 6.0).abs() < 1e-15);
        assert!((s.theil_variance_share - 0.138937).abs() < 1e-6);
        let sum = s.theil_bias_share + s.theil_variance_share + s.theil_covariance_share;
        assert!((sum - 1.0).abs() < 1e-12, "Theil shares add to {sum}");
    }

    #[test]
    fn a_pure_offset_is_all_bias() {
        let y: Vec<f64> = (0..50).map(|k| (k as f64 * 0.3).sin()).collect();
        let c: Vec<f64> = y.iter().map(|v| v + 0.2).collect();
        let s = error_stats(&y, &c).unwrap();
        assert!((s.theil_bias_share - 1.0).abs() < 1e-12);
        assert!((s.pearson_r - 1.0).abs() < 1e-12);
        assert!((s.bias - 0.2).abs() < 1e-12);
    }

    #[test]
    fn a_perfect_fit_scores_100() {
        let y: Vec<f64> = (0..50).map(|k| (k as f64 * 0.3).cos()).collect();
        let s = score(&y, &y).unwrap();
        assert_eq!(s.error.nrmse_fit_pct, 100.0);
        assert_eq!(s.error.theil_u, 0.0);
        assert_eq!(s.iso.unwrap().overall, 1.0);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert_eq!(error_stats(&[], &[]), Err(MetricError::Empty));
        assert_eq!(
            error_stats(&[1.0, f64::NAN], &[1.0, 2.0]),
            Err(MetricError::NotFinite(1))
        );
    }
}
