//! What `guidance risk` predicted for each magnet end (its `summary.json`): the closest gap over
//! the whole line at each planned speed, and how far the calibrated model and the sensors
//! disagreed at the end's two sensors. A measured end gap below the prediction at the current
//! speed by more than the end's uncertainty is worse than predicted.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum PredictedError {
    #[error("{path}: cannot read the risk summary: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a `guidance risk` summary.json: {message}")]
    Format { path: String, message: String },
}

#[derive(Deserialize)]
struct Summary {
    risk: RiskPart,
}

#[derive(Deserialize)]
struct RiskPart {
    ends: Vec<EndPart>,
    #[serde(default)]
    units: Vec<UnitPart>,
}

#[derive(Deserialize)]
struct EndPart {
    magnet: String,
    end: String,
    predicted: Vec<(f64, ClosestPart)>,
}

#[derive(Deserialize)]
struct ClosestPart {
    gap_mm: f64,
}

#[derive(Deserialize)]
struct UnitPart {
    unit: String,
    rmse_mm: f64,
}

/// One end's prediction: closest gap by planned speed, and its 1-sigma (mm).
#[derive(Clone, Debug, PartialEq)]
pub struct EndPrediction {
    /// (km/h, closest gap mm), by speed.
    pub by_speed: Vec<(f64, f64)>,
    pub sigma_mm: f64,
}

impl EndPrediction {
    /// The predicted closest gap at `kmh`, between the planned speeds (linear); `None` outside
    /// them, where the risk run says nothing.
    pub fn gap_at(&self, kmh: f64) -> Option<f64> {
        let p = &self.by_speed;
        let (first, last) = (p.first()?, p.last()?);
        if !(kmh >= first.0 && kmh <= last.0) {
            return None;
        }
        for w in p.windows(2) {
            let ((v0, g0), (v1, g1)) = (w[0], w[1]);
            if kmh <= v1 {
                return Some(g0 + (g1 - g0) * (kmh - v0) / (v1 - v0));
            }
        }
        Some(first.1)
    }
}

/// Predictions by end name (`t1-l front`).
pub struct Predicted {
    pub ends: BTreeMap<String, EndPrediction>,
    pub path: String,
}

/// An end's gap sigma from its sensors': `e = 1.5 s_near - 0.5 s_far + chord` at `L/2` from
/// sensors at `+-L/4`, so `sigma_e = sqrt((1.5 s_near)^2 + (0.5 s_far)^2)`.
pub fn end_sigma(near_mm: f64, far_mm: f64) -> f64 {
    ((1.5 * near_mm).powi(2) + (0.5 * far_mm).powi(2)).sqrt()
}

impl Predicted {
    /// `dir/summary.json` of `guidance risk`; each end's sensors are `units_of(end)` (near,
    /// far) for its sigma, from the RMSE the risk run found between sensor and model there.
    pub fn load(
        dir: &Path,
        units_of: impl Fn(&str, &str) -> Option<(String, String)>,
    ) -> Result<Predicted, PredictedError> {
        let path = dir.join("summary.json");
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(&path).map_err(|source| PredictedError::Io {
            path: shown.clone(),
            source,
        })?;
        let s: Summary = serde_json::from_str(&text).map_err(|e| PredictedError::Format {
            path: shown.clone(),
            message: e.to_string(),
        })?;
        let rmse: BTreeMap<&str, f64> = s
            .risk
            .units
            .iter()
            .filter(|u| u.rmse_mm.is_finite())
            .map(|u| (u.unit.as_str(), u.rmse_mm))
            .collect();
        // A unit the risk run had no samples of takes the largest RMSE of the others.
        let widest = rmse.values().copied().fold(0.0, f64::max);
        let mut ends = BTreeMap::new();
        for e in &s.risk.ends {
            let mut by_speed: Vec<(f64, f64)> =
                e.predicted.iter().map(|(v, c)| (*v, c.gap_mm)).collect();
            by_speed.sort_by(|a, b| a.0.total_cmp(&b.0));
            let sigma_mm = match units_of(&e.magnet, &e.end) {
                Some((near, far)) => end_sigma(
                    rmse.get(near.as_str()).copied().unwrap_or(widest),
                    rmse.get(far.as_str()).copied().unwrap_or(widest),
                ),
                None => end_sigma(widest, widest),
            };
            ends.insert(
                format!("{} {}", e.magnet, e.end),
                EndPrediction { by_speed, sigma_mm },
            );
        }
        if ends.is_empty() {
            return Err(PredictedError::Format {
                path: shown,
                message: "it names no magnet end".into(),
            });
        }
        Ok(Predicted { ends, path: shown })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predictions_interpolate_between_planned_speeds_and_sigmas_add_by_hand() {
        let dir = tempfile::tempdir().unwrap();
        let c = |g: f64| serde_json::json!({"gap_mm": g, "s_m": 1.0});
        let summary = serde_json::json!({"tool": "guidance", "risk": {
            "ends": [{"magnet": "t1-l", "end": "front",
                      "predicted": [[50.0, c(5.0)], [25.0, c(7.0)], [75.0, c(3.0)]]}],
            "units": [{"unit": "t1-lf", "rmse_mm": 0.02}, {"unit": "t1-lb", "rmse_mm": 0.04}]}});
        std::fs::write(dir.path().join("summary.json"), summary.to_string()).unwrap();
        let p = Predicted::load(dir.path(), |m, e| {
            assert_eq!((m, e), ("t1-l", "front"));
            Some(("t1-lf".into(), "t1-lb".into()))
        })
        .unwrap();
        let e = &p.ends["t1-l front"];
        assert_eq!(e.gap_at(62.5), Some(4.0));
        assert_eq!(e.gap_at(25.0), Some(7.0));
        assert_eq!(e.gap_at(75.0), Some(3.0));
        assert_eq!(e.gap_at(20.0), None);
        assert_eq!(e.gap_at(80.0), None);
        // sqrt(0.03^2 + 0.02^2)
        assert!((e.sigma_mm - 0.0013f64.sqrt()).abs() < 1e-12);
        std::fs::write(dir.path().join("summary.json"), "{}").unwrap();
        assert!(matches!(
            Predicted::load(dir.path(), |_, _| None),
            Err(PredictedError::Format { .. })
        ));
    }
}
