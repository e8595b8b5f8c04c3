//! A run (measured or simulated) as compare needs it: per unit the gap and current traces,
//! the speed and the distance travelled, read from a run directory or taken from a
//! simulation in memory (calibration re-simulates without touching the disk).

use crate::trace::Trace;
use crate::CompareError;
use guidance_model::{Sample, SimResult, Vehicle};
use guidance_run::{files, Manifest};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Default)]
pub struct UnitTraces {
    pub gap_mm: Trace,
    pub current_a: Trace,
}

#[derive(Clone, Debug, Default)]
pub struct RunData {
    /// Where it was read from; empty for a simulation in memory.
    pub dir: PathBuf,
    pub units: BTreeMap<String, UnitTraces>,
    pub speed_mps: Trace,
    /// Integral of the speed from the first speed sample (m).
    pub distance_m: Trace,
    pub manifest: Option<Manifest>,
    /// Samples dropped because time or value was missing or not finite, by "unit signal".
    pub dropped: BTreeMap<String, usize>,
}

impl RunData {
    pub fn load(dir: &Path) -> Result<RunData, CompareError> {
        if !dir.is_dir() {
            return Err(CompareError::Missing(format!(
                "{}: no such run directory",
                dir.display()
            )));
        }
        let need = |f: &str| {
            let p = dir.join(f);
            if p.exists() {
                Ok(p)
            } else {
                Err(CompareError::Missing(format!(
                    "{}: missing (a run directory needs {} and {})",
                    p.display(),
                    files::UNITS,
                    files::SPEED
                )))
            }
        };
        let units_path = need(files::UNITS)?;
        let speed_path = need(files::SPEED)?;
        let bad = |p: &Path, e: guidance_run::RunDirError| {
            CompareError::Data(format!("{}: {e}", p.display()))
        };
        let rows = guidance_run::read_units(&units_path).map_err(|e| bad(&units_path, e))?;
        let mut gap: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
        let mut cur: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
        let mut dropped = BTreeMap::new();
        for r in &rows {
            if r.unit.is_empty() {
                *dropped.entry("(no unit name)".to_string()).or_insert(0) += 1;
                continue;
            }
            let nan = f64::NAN;
            gap.entry(r.unit.clone())
                .or_default()
                .push((r.t_s, r.gap_mm.unwrap_or(nan)));
            cur.entry(r.unit.clone())
                .or_default()
                .push((r.t_s, r.current_a.unwrap_or(nan)));
        }
        let mut units = BTreeMap::new();
        for (name, g) in gap {
            let (gap_mm, dg) = Trace::from_samples(g);
            let (current_a, dc) = Trace::from_samples(cur.remove(&name).unwrap_or_default());
            for (what, n) in [("gap_mm", dg), ("current_a", dc)] {
                if n > 0 {
                    dropped.insert(format!("{name} {what}"), n);
                }
            }
            units.insert(name, UnitTraces { gap_mm, current_a });
        }
        let speed = guidance_run::read_speed(&speed_path).map_err(|e| bad(&speed_path, e))?;
        let (speed_mps, ds) =
            Trace::from_samples(speed.iter().map(|s| (s.t_s, s.speed_mps)).collect());
        if ds > 0 {
            dropped.insert("speed_mps".into(), ds);
        }
        let manifest_path = dir.join(files::MANIFEST);
        let manifest = if manifest_path.exists() {
            Some(Manifest::read(&manifest_path).map_err(CompareError::Data)?)
        } else {
            None
        };
        Ok(RunData {
            dir: dir.to_path_buf(),
            distance_m: speed_mps.integral(),
            units,
            speed_mps,
            manifest,
            dropped,
        })
    }

    /// A simulation held in memory, as if written and read back.
    pub fn from_sim(vehicle: &Vehicle, r: &SimResult) -> RunData {
        let mut b = SimTraces::new(vehicle);
        r.samples.iter().for_each(|s| b.push(s));
        b.finish()
    }

    pub fn duration_s(&self) -> f64 {
        let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
        for u in self.units.values() {
            a = a.min(u.gap_mm.t_first());
            b = b.max(u.gap_mm.t_last());
        }
        if a.is_finite() {
            b - a
        } else {
            0.0
        }
    }
}

/// A simulated run's traces gathered one sample at a time, the rest of each sample dropped:
/// what calibration keeps of each re-simulation.
pub struct SimTraces {
    names: Vec<String>,
    t_s: Vec<f64>,
    gap_mm: Vec<Vec<f64>>,
    current_a: Vec<Vec<f64>>,
    speed_mps: Vec<f64>,
}

impl SimTraces {
    pub fn new(vehicle: &Vehicle) -> Self {
        let n = vehicle.units.len();
        SimTraces {
            names: vehicle.units.iter().map(|u| u.name.clone()).collect(),
            t_s: Vec::new(),
            gap_mm: vec![Vec::new(); n],
            current_a: vec![Vec::new(); n],
            speed_mps: Vec::new(),
        }
    }

    pub fn push(&mut self, s: &Sample) {
        self.t_s.push(s.t_s);
        for u in 0..self.names.len() {
            self.gap_mm[u].push(s.obs.sensor_gap_m[u] * 1e3);
            self.current_a[u].push(s.obs.current_a[u]);
        }
        self.speed_mps.push(s.obs.speed_mps);
    }

    pub fn finish(self) -> RunData {
        let t = self.t_s;
        let units = self
            .names
            .into_iter()
            .zip(self.gap_mm.into_iter().zip(self.current_a))
            .map(|(name, (gap, current))| {
                let traces = UnitTraces {
                    gap_mm: Trace {
                        t_s: t.clone(),
                        value: gap,
                    },
                    current_a: Trace {
                        t_s: t.clone(),
                        value: current,
                    },
                };
                (name, traces)
            })
            .collect();
        let speed_mps = Trace {
            t_s: t,
            value: self.speed_mps,
        };
        RunData {
            dir: PathBuf::new(),
            distance_m: speed_mps.integral(),
            units,
            speed_mps,
            manifest: None,
            dropped: BTreeMap::new(),
        }
    }
}
