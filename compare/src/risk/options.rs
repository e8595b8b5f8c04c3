//! `guidance risk`'s options: the clearance file (`data/risk/clearance.toml`).

use crate::CompareError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Defaults of `guidance risk` (`data/risk/clearance.toml`).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RiskOptions {
    /// Smallest acceptable gap at a magnet end (mm).
    pub clearance_mm: f64,
    /// A margin below this (mm) is `watch`.
    pub watch_mm: f64,
    pub speeds_kmh: Vec<f64>,
    /// A unit's new minimum gap this much below the baseline's (mm) counts as worse.
    pub baseline_tolerance_mm: f64,
}

impl RiskOptions {
    pub fn load(path: &Path) -> Result<RiskOptions, CompareError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| CompareError::Missing(format!("{}: {e}", path.display())))?;
        RiskOptions::parse(&text, &path.display().to_string())
    }

    /// A clearance file's text; `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<RiskOptions, CompareError> {
        let o: RiskOptions = toml::from_str(text)
            .map_err(|e| CompareError::Data(format!("{path}: {}", e.to_string().trim())))?;
        o.check()
            .map_err(|m| CompareError::Data(format!("{path}: {m}")))?;
        Ok(o)
    }

    pub fn check(&self) -> Result<(), String> {
        if !(self.clearance_mm >= 0.0 && self.watch_mm >= 0.0) {
            return Err("clearance_mm and watch_mm must be non-negative".into());
        }
        if self.speeds_kmh.is_empty() || self.speeds_kmh.iter().any(|v| !(*v > 0.0 && *v <= 600.0))
        {
            return Err(format!(
                "speeds must be in (0, 600] km/h, got {:?}",
                self.speeds_kmh
            ));
        }
        Ok(())
    }
}
