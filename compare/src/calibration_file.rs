//! `calibration.json`: what compare and validate found, written by the report and read by
//! `risk` to re-simulate the calibrated model. One type for both sides.

use crate::calibrate::Calibration;
use crate::CompareError;
use guidance_model::vehicle::sensor_offset_key;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

impl CalibrationFile {
    /// New gains or firmware come as a new vehicle file: a note that the calibration predates
    /// `vehicle_file` (whose contents hash to `sha256`), or `None` if it is the same file or the
    /// calibration does not record one.
    pub fn vehicle_changed(&self, vehicle_file: &str, sha256: &str) -> Option<String> {
        let then = self.vehicle_sha256.as_deref()?;
        (then != sha256).then(|| {
            format!(
                "{vehicle_file} has changed since the calibration (sha256 {} then, {} now): the calibrated parameters are applied to the new file",
                &then[..12.min(then.len())],
                &sha256[..12.min(sha256.len())]
            )
        })
    }
}

/// A sensor's installation offset as the calibration found it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OffsetEntry {
    pub offset_mm: f64,
    pub sigma_mm: f64,
    pub separated: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CalibrationFile {
    /// The vehicle's name and its file's sha256 (a calibration of another vehicle is refused).
    pub vehicle: String,
    #[serde(default)]
    pub vehicle_sha256: Option<String>,
    #[serde(default)]
    pub source_log_sha256: Option<String>,
    /// The run's bus lag (s) and its 1-sigma, where finite.
    #[serde(default)]
    pub lag_s: f64,
    #[serde(default)]
    pub lag_sigma_s: Option<f64>,
    /// Overrides: calibrated parameters and `sensor_offset_mm.UNIT`.
    pub parameters: BTreeMap<String, f64>,
    /// The joint fit itself (absent in files written before it was recorded).
    #[serde(default)]
    pub calibration: Option<Calibration>,
    #[serde(default)]
    pub sensor_offsets: BTreeMap<String, OffsetEntry>,
}

impl CalibrationFile {
    pub fn load(path: &Path) -> Result<CalibrationFile, CompareError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            CompareError::Missing(format!(
                "{}: cannot read the calibration: {e}",
                path.display()
            ))
        })?;
        serde_json::from_str(&text).map_err(|e| {
            CompareError::Data(format!(
                "{}: not a calibration.json of `guidance compare`: {e}",
                path.display()
            ))
        })
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a calibration serialises")
    }

    pub fn offset_mm(&self, unit: &str) -> f64 {
        self.parameters
            .get(&sensor_offset_key(unit))
            .copied()
            .unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_of_an_earlier_version_still_reads() {
        // What compare wrote before the fit and the offsets were recorded.
        let old = r#"{"vehicle": "tr08", "parameters": {"load_split": -0.04, "sensor_offset_mm.t1-lf": 0.4}, "lag_s": 0.01}"#;
        let f: CalibrationFile = serde_json::from_str(old).unwrap();
        assert_eq!(f.offset_mm("t1-lf"), 0.4);
        assert_eq!(f.offset_mm("t1-rf"), 0.0);
        assert!(f.calibration.is_none() && f.vehicle_sha256.is_none());
        // And what it writes now reads back the same.
        let back: CalibrationFile = serde_json::from_str(&f.to_json()).unwrap();
        assert_eq!(back.parameters, f.parameters);
        assert_eq!(back.lag_s, 0.01);
    }

    #[test]
    fn a_calibration_of_an_older_vehicle_file_says_so() {
        let mut f: CalibrationFile =
            serde_json::from_str(r#"{"vehicle": "tr08", "parameters": {}}"#).unwrap();
        assert_eq!(f.vehicle_changed("v.toml", "abc"), None);
        f.vehicle_sha256 = Some("0123456789abcdef".into());
        assert_eq!(f.vehicle_changed("v.toml", "0123456789abcdef"), None);
        let note = f.vehicle_changed("v.toml", "fedcba9876543210").unwrap();
        assert!(
            note.starts_with("v.toml has changed since the calibration (sha256 0123456789ab then, fedcba987654 now)"),
            "{note}"
        );
    }
}
