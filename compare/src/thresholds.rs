#![allow(clippy::neg_cmp_op_on_partial_ord)] // `!(x <= gate)` fails a NaN score, on purpose
//! Pass/fail gates on the scores, from a TOML file (defaults: `data/compare/thresholds.toml`).

use crate::metrics::Scores;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Gates for one signal; an absent gate is not checked.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SignalGates {
    pub max_rmse: Option<f64>,
    pub max_abs_bias: Option<f64>,
    pub min_fit_pct: Option<f64>,
    /// Fit % says little where the measured signal barely moves: gate it only when the
    /// reference's standard deviation is at least this (signal units).
    pub fit_pct_min_std: Option<f64>,
    pub min_pearson_r: Option<f64>,
    pub min_iso_rating: Option<f64>,
    /// The misfit against the measurement noise: RMSE over the signal's noise level (the
    /// difference-based estimate on the residuals). An exact model scores about 1.
    pub max_rmse_over_noise: Option<f64>,
    /// Fit % and r are gated only where the measured signal's standard deviation is at least
    /// this many noise levels (k): with residuals at the noise, an exact model's best fit is
    /// 100 (1 - 1/k) % and r = 1/sqrt(1 + 1/k^2); below k they measure the noise, not the model.
    pub fit_min_std_over_noise: Option<f64>,
}

/// The measured side of one signal that the gates are read against.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalLevel {
    /// Standard deviation of the measured signal (spikes left out), signal units.
    pub std: f64,
    /// Noise level of the measurement (difference-based, on the residuals), signal units.
    pub noise: Option<f64>,
}

#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Thresholds {
    /// Gates on the offset-corrected gap against the calibrated model.
    #[serde(default)]
    pub gap_mm: SignalGates,
    /// Gates on the current against the calibrated model.
    #[serde(default)]
    pub current_a: SignalGates,
    /// Units missing from either run that still let the run pass.
    #[serde(default)]
    pub max_skipped_units: usize,
    /// `guidance campaign`: when a unit's sensor offset has moved between consecutive runs.
    #[serde(default)]
    pub drift: DriftRule,
}

/// A sensor offset that moves between two consecutive runs of a campaign by more than
/// `k_sigma` combined sigmas (sqrt(s1^2 + s2^2)) and by more than `min_mm` is flagged.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DriftRule {
    pub k_sigma: f64,
    pub min_mm: f64,
}

impl Default for DriftRule {
    fn default() -> Self {
        DriftRule {
            k_sigma: 5.0,
            min_mm: 0.05,
        }
    }
}

impl DriftRule {
    /// Whether a change of `change_mm` with combined sigma `sigma_mm` is a drift.
    pub fn flags(&self, change_mm: f64, sigma_mm: f64) -> bool {
        change_mm.abs() > self.k_sigma * sigma_mm && change_mm.abs() > self.min_mm
    }
}

impl Thresholds {
    pub fn load(path: &Path) -> Result<Thresholds, crate::CompareError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| crate::CompareError::Missing(format!("{}: {e}", path.display())))?;
        Thresholds::parse(&text, &path.display().to_string())
    }

    /// A thresholds file's text; `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<Thresholds, crate::CompareError> {
        toml::from_str(text)
            .map_err(|e| crate::CompareError::Data(format!("{path}: {}", e.to_string().trim())))
    }
}

impl SignalGates {
    /// The gates `s` fails, each as a readable sentence, against the measured level.
    pub fn failures(&self, s: &Scores, level: SignalLevel) -> Vec<String> {
        let mut f = Vec::new();
        let e = &s.error;
        if let Some(x) = self.max_rmse {
            if !(e.rmse <= x) {
                f.push(format!("RMSE {:.3} > {x}", e.rmse));
            }
        }
        if let Some(x) = self.max_abs_bias {
            if !(e.bias.abs() <= x) {
                f.push(format!("|bias| {:.3} > {x}", e.bias.abs()));
            }
        }
        if let (Some(x), Some(noise)) = (self.max_rmse_over_noise, level.noise) {
            let ratio = e.rmse / noise;
            if !(ratio <= x) {
                f.push(format!(
                    "misfit {ratio:.1}x its noise {noise:.3} (RMSE {:.3}) > {x}x",
                    e.rmse
                ));
            }
        }
        let moves = level.std >= self.fit_pct_min_std.unwrap_or(0.0)
            && match (self.fit_min_std_over_noise, level.noise) {
                (Some(k), Some(noise)) => level.std >= k * noise,
                _ => true,
            };
        if let Some(x) = self.min_fit_pct {
            if moves && !(e.nrmse_fit_pct >= x) {
                f.push(format!("fit {:.1} % < {x} %", e.nrmse_fit_pct));
            }
        }
        if let Some(x) = self.min_pearson_r {
            if moves && !(e.pearson_r >= x) {
                f.push(format!("r {:.3} < {x}", e.pearson_r));
            }
        }
        if let Some(x) = self.min_iso_rating {
            match s.iso {
                Some(iso) if iso.overall >= x => {}
                Some(iso) => f.push(format!("ISO 18571 R {:.3} < {x}", iso.overall)),
                None => f.push("ISO 18571 R not computable (too few samples)".into()),
            }
        }
        f
    }
}
