//! The truth file: how a synthetic run perturbs the model and the measurement. Unset fields
//! mean none.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    /// Unix time of the run's t = 0 on the bus (s).
    pub bus_start_unix_s: Option<f64>,
    /// Head/tail vertical load split (model parameter `load_split`).
    pub load_split: Option<f64>,
    /// Eddy-current brake yaw torque on the bogies next to j2 (`eddy_brake_yaw_nm_m`).
    pub eddy_brake_yaw_nm_m: Option<f64>,
    /// Gap-sensor installation offset per unit (mm): sensor reads true gap + offset.
    #[serde(default)]
    pub sensor_offset_mm: BTreeMap<String, f64>,
    /// A gap reading that drifts (mm at the run's end, linear from 0 at its start) in the
    /// reporting path only: the controller still sees the true reading, so only the logged gap
    /// moves, as a failing sensor converter or a drifting telemetry scale would.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub reported_gap_drift_mm: BTreeMap<String, f64>,
    /// Any other vehicle parameter the run differs in (e.g. controller gains `kp_v_per_m`).
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// Gaussian noise (1 sigma) on the transmitted gap (mm) and current (A).
    pub gap_noise_mm: Option<f64>,
    pub current_noise_a: Option<f64>,
    /// Each unit's update interval, uniform in [min, max] ms; unset: every model sample.
    pub update_interval_ms: Option<[f64; 2]>,
    /// Speed message interval (ms); unset: every model sample.
    pub speed_interval_ms: Option<f64>,
    /// Fraction of unit frames lost on the bus (their rolling counter still advances).
    pub dropped_fraction: Option<f64>,
    /// How late the unit frames reach the bus after their values were sampled (s), while the
    /// speed message is on time: the residual lag `compare` must find.
    pub unit_delay_s: Option<f64>,
    /// Number of single-frame gap spikes and their size (mm, sign random).
    pub spikes: Option<u32>,
    pub spike_mm: Option<f64>,
}

/// A truth file's faults are those of any input file.
pub type TruthError = guidance_input::FileError;

impl Truth {
    pub fn load(path: &Path) -> Result<Truth, TruthError> {
        let p = path.display().to_string();
        let text = guidance_input::read_text(path)?;
        let t: Truth = guidance_input::parse_toml(&text, &p)?;
        t.check()
            .map_err(|message| TruthError::Invalid { path: p, message })?;
        Ok(t)
    }

    pub fn check(&self) -> Result<(), String> {
        if let Some([a, b]) = self.update_interval_ms {
            if !(a > 0.0 && b >= a) {
                return Err(format!(
                    "update_interval_ms = [{a}, {b}]: need 0 < min <= max"
                ));
            }
        }
        if let Some(f) = self.dropped_fraction {
            if !(0.0..0.5).contains(&f) {
                return Err(format!("dropped_fraction = {f}: need 0 <= f < 0.5"));
            }
        }
        for (k, v) in [
            ("gap_noise_mm", self.gap_noise_mm),
            ("current_noise_a", self.current_noise_a),
            ("spike_mm", self.spike_mm),
            ("speed_interval_ms", self.speed_interval_ms),
            ("unit_delay_s", self.unit_delay_s),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("{k} = {v}: need a non-negative number"));
                }
            }
        }
        Ok(())
    }
}
