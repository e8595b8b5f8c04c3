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
    /// A simulation in memory: what its evaluations came closest to (over its samples so far).
    pub extremes: Option<guidance_model::Extremes>,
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
        // Per unit in the order of its first row: its (t, gap) and (t, current) pairs, a
        // missing value as NaN (dropped, and counted, by `Trace::from_samples`).
        let mut index: BTreeMap<String, usize> = BTreeMap::new();
        let mut pairs: Vec<(Vec<(f64, f64)>, Vec<(f64, f64)>)> = Vec::new();
        let mut last: Option<(String, usize)> = None;
        let mut dropped = BTreeMap::new();
        guidance_run::for_each_unit_gap_current(&units_path, |unit, t, gap, cur| {
            if unit.is_empty() {
                *dropped.entry("(no unit name)".to_string()).or_insert(0) += 1;
                return;
            }
            let k = match &last {
                Some((name, k)) if name == unit => *k,
                _ => {
                    let n = pairs.len();
                    let k = *index.entry(unit.to_string()).or_insert(n);
                    if k == n {
                        pairs.push(Default::default());
                    }
                    last = Some((unit.to_string(), k));
                    k
                }
            };
            let nan = f64::NAN;
            pairs[k].0.push((t, gap.unwrap_or(nan)));
            pairs[k].1.push((t, cur.unwrap_or(nan)));
        })
        .map_err(|e| bad(&units_path, e))?;
        let mut units = BTreeMap::new();
        let mut shared: Option<std::sync::Arc<[f64]>> = None;
        for (name, k) in index {
            let (g, c) = std::mem::take(&mut pairs[k]);
            let (mut gap_mm, dg) = Trace::from_samples(g);
            let (mut current_a, dc) = Trace::from_samples(c);
            for (what, n) in [("gap_mm", dg), ("current_a", dc)] {
                if n > 0 {
                    dropped.insert(format!("{name} {what}"), n);
                }
            }
            // One time vector where they are equal (every unit of a simulated run).
            for t in [&mut gap_mm.t_s, &mut current_a.t_s] {
                match &shared {
                    Some(s) if **s == **t => *t = s.clone(),
                    _ => shared = Some(t.clone()),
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
            extremes: None,
        })
    }

    /// A simulation held in memory, as if written and read back.
    pub fn from_sim(vehicle: &Vehicle, r: &SimResult) -> RunData {
        let mut b = SimTraces::new(vehicle, r.samples.len());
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
    /// `expected`: about how many samples will come (room is made for them at once: a vector
    /// grown by doubling holds up to twice its samples, and calibration keeps several runs).
    pub fn new(vehicle: &Vehicle, expected: usize) -> Self {
        let n = vehicle.units.len();
        let room = || Vec::with_capacity(expected);
        SimTraces {
            names: vehicle.units.iter().map(|u| u.name.clone()).collect(),
            t_s: room(),
            gap_mm: (0..n).map(|_| room()).collect(),
            current_a: (0..n).map(|_| room()).collect(),
            speed_mps: room(),
        }
    }

    /// Traces that go on from a run's samples so far (`data`, made by [`SimTraces::finish`]
    /// for the same vehicle): a paused simulation's beginning, its end to be pushed.
    pub fn continuing(vehicle: &Vehicle, data: RunData, expected: usize) -> Self {
        let mut traces = SimTraces::new(vehicle, expected);
        let RunData {
            mut units,
            speed_mps,
            ..
        } = data;
        traces.t_s.extend_from_slice(&speed_mps.t_s);
        traces.speed_mps.extend_from_slice(&speed_mps.value);
        for (u, name) in traces.names.iter().enumerate() {
            if let Some(unit) = units.remove(name) {
                traces.gap_mm[u].extend_from_slice(&unit.gap_mm.value);
                traces.current_a[u].extend_from_slice(&unit.current_a.value);
            }
        }
        traces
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
        let t: std::sync::Arc<[f64]> = self.t_s.into();
        let units = self
            .names
            .into_iter()
            .zip(self.gap_mm.into_iter().zip(self.current_a))
            .map(|(name, (mut gap, mut current))| {
                gap.shrink_to_fit();
                current.shrink_to_fit();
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
        let mut speed = self.speed_mps;
        speed.shrink_to_fit();
        let speed_mps = Trace {
            t_s: t,
            value: speed,
        };
        RunData {
            dir: PathBuf::new(),
            distance_m: speed_mps.integral(),
            units,
            speed_mps,
            manifest: None,
            dropped: BTreeMap::new(),
            extremes: None,
        }
    }
}
