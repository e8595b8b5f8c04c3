//! The live picture, one frame at a time: each unit's gap and current (decoded with the DBC
//! and unit map as ingest decodes them), the speed and distance, every magnet end's gap, and
//! the alerts they raise.

use crate::band::{Band, BandRule};
use crate::ends::EndGeometry;
use crate::predicted::Predicted;
use crate::silent::{Silence, SilentWatch};
use guidance_ingest::unit_channels::{reading, Reading};
use guidance_ingest::{CanFrame, Database, SignalValue, UnitMap};
use guidance_run::AlertRow;

/// The alert kinds, as `kind` names them.
pub mod kind {
    pub const WATCH: &str = "watch";
    pub const CLEARANCE: &str = "clearance";
    pub const WORSE: &str = "worse_than_predicted";
    pub const SILENT: &str = "silent";
    pub const FILE_REPLACED: &str = "file_replaced";
}

/// The thresholds and the rules of the alerts.
#[derive(Clone, Debug)]
pub struct AlertRules {
    pub clearance_mm: f64,
    pub watch_mm: f64,
    pub band: BandRule,
    /// A unit silent after this many of its update intervals without a frame.
    pub silent_intervals: f64,
    /// Worse than predicted: below the prediction by more than this many of the end's sigmas.
    pub k_sigma: f64,
}

/// What a frame was to the picture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Update {
    /// A sample of this vehicle unit.
    Unit(usize),
    Speed,
    Other,
}

/// Sensor readings kept per unit for the median that drops single-frame spikes.
const MEDIAN_OF: usize = 3;

#[derive(Clone, Debug, Default)]
pub struct UnitNow {
    pub t_s: Option<f64>,
    raw_gaps: [f64; MEDIAN_OF],
    n_gaps: usize,
    /// The gap with the calibration's offset removed, spikes dropped (mm).
    pub gap_mm: Option<f64>,
    pub current_a: Option<f64>,
    pub voltage_v: Option<f64>,
}

impl UnitNow {
    fn push_gap(&mut self, raw: f64, offset_mm: f64) {
        self.raw_gaps.rotate_right(1);
        self.raw_gaps[0] = raw;
        self.n_gaps = (self.n_gaps + 1).min(MEDIAN_OF);
        let mut g = self.raw_gaps;
        let s = &mut g[..self.n_gaps];
        s.sort_by(f64::total_cmp);
        self.gap_mm = Some(s[s.len() / 2] - offset_mm);
    }
}

#[derive(Clone, Debug, Default)]
pub struct EndNow {
    pub gap_mm: Option<f64>,
    watch: Band,
    clearance: Band,
    worse: Band,
}

/// Speed and distance from the speed message (the odometer, relative to its first reading,
/// or the speed integrated where there is none), carried forward between messages.
#[derive(Clone, Debug, Default)]
struct SpeedNow {
    t_s: Option<f64>,
    speed_mps: f64,
    distance_m: f64,
    odometer0: Option<f64>,
}

impl SpeedNow {
    fn update(&mut self, t_s: f64, speed_mps: f64, odometer_m: Option<f64>) {
        self.distance_m = match (odometer_m, self.t_s) {
            (Some(o), _) => o - *self.odometer0.get_or_insert(o),
            (None, Some(t0)) => self.distance_m + 0.5 * (self.speed_mps + speed_mps) * (t_s - t0),
            (None, None) => 0.0,
        };
        self.t_s = Some(t_s);
        self.speed_mps = speed_mps;
    }

    /// Distance at `t_s`, carried forward from the last message at its speed.
    fn distance_at(&self, t_s: f64) -> Option<f64> {
        let t0 = self.t_s?;
        Some(self.distance_m + self.speed_mps * (t_s - t0).max(0.0))
    }
}

pub struct Watcher<'a> {
    db: &'a Database,
    map: &'a UnitMap,
    geo: &'a EndGeometry,
    rules: AlertRules,
    predicted: Option<&'a Predicted>,
    /// Per map unit, the vehicle's unit of the same name.
    vehicle_unit: Vec<Option<usize>>,
    /// Per vehicle unit, the unit map's name and the sensor's installation offset (mm).
    names: Vec<String>,
    offsets_mm: Vec<f64>,
    pub units: Vec<UnitNow>,
    pub ends: Vec<[EndNow; 2]>,
    end_names: Vec<[String; 2]>,
    speed: SpeedNow,
    silent: SilentWatch,
    t0_ns: Option<i64>,
    /// Run time and log clock of the latest frame (s).
    pub t_s: f64,
    pub t_log_s: f64,
    /// (`t_s`, `t_log_s`) of the latest frame, once there is one.
    last_frame: Option<(f64, f64)>,
    decoded: Vec<SignalValue>,
}

impl<'a> Watcher<'a> {
    /// `unit_names` and `offsets_mm` are the vehicle's units in its order.
    pub fn new(
        db: &'a Database,
        map: &'a UnitMap,
        geo: &'a EndGeometry,
        unit_names: Vec<String>,
        offsets_mm: Vec<f64>,
        rules: AlertRules,
        predicted: Option<&'a Predicted>,
    ) -> Self {
        let vehicle_unit = map
            .units
            .iter()
            .map(|u| unit_names.iter().position(|n| *n == u.unit))
            .collect();
        let end_names = (0..geo.magnets.len())
            .map(|m| [geo.end_name(m, 0), geo.end_name(m, 1)])
            .collect();
        Watcher {
            db,
            map,
            geo,
            silent: SilentWatch::new(unit_names.len(), rules.silent_intervals),
            rules,
            predicted,
            vehicle_unit,
            units: vec![UnitNow::default(); unit_names.len()],
            ends: vec![Default::default(); geo.magnets.len()],
            end_names,
            names: unit_names,
            offsets_mm,
            speed: SpeedNow::default(),
            t0_ns: None,
            t_s: 0.0,
            t_log_s: 0.0,
            last_frame: None,
            decoded: Vec::with_capacity(16),
        }
    }

    pub fn speed_kmh(&self) -> Option<f64> {
        self.speed.t_s.map(|_| self.speed.speed_mps * 3.6)
    }

    pub fn distance_m(&self) -> Option<f64> {
        self.speed.distance_at(self.t_s)
    }

    /// Every end's margin (gap minus clearance, mm) where it is known.
    pub fn margins(&self) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        for (m, ends) in self.ends.iter().enumerate() {
            for (k, e) in ends.iter().enumerate() {
                if let Some(g) = e.gap_mm {
                    out.push((self.end_names[m][k].clone(), g - self.rules.clearance_mm));
                }
            }
        }
        out
    }

    pub fn end_name(&self, magnet: usize, k: usize) -> &str {
        &self.end_names[magnet][k]
    }

    pub fn unit_name(&self, unit: usize) -> &str {
        &self.names[unit]
    }

    /// An alert at the latest frame, its speed and distance filled in.
    pub fn alert(&self, kind: &str, message: String) -> AlertRow {
        AlertRow {
            kind: kind.into(),
            t_log_s: self.t_log_s,
            t_s: self.t_s,
            speed_kmh: self.speed_kmh(),
            distance_m: self.distance_m(),
            message,
            ..Default::default()
        }
    }

    /// The magnet whose ends `unit`'s sensor places.
    pub fn magnet_of(&self, unit: usize) -> Option<usize> {
        self.geo
            .magnets
            .iter()
            .position(|m| m.units.contains(&unit))
    }

    pub fn unit_now(&self, unit: usize) -> &UnitNow {
        &self.units[unit]
    }

    pub fn clearance_mm(&self) -> f64 {
        self.rules.clearance_mm
    }

    /// One frame: the picture updated; the alerts it raises pushed to `out`. Returns what it
    /// was (for the live sinks).
    pub fn frame(&mut self, f: &CanFrame, out: &mut Vec<AlertRow>) -> Update {
        let t0 = *self.t0_ns.get_or_insert(f.t_ns);
        self.t_s = (i128::from(f.t_ns) - i128::from(t0)) as f64 * 1e-9;
        self.t_log_s = f.t_ns as f64 * 1e-9;
        self.last_frame = Some((self.t_s, self.t_log_s));
        let mut update = Update::Other;
        self.decoded.clear();
        if self.db.decode(f, &mut self.decoded).is_ok() {
            if let Some(first) = self.decoded.first() {
                match reading(self.map, first.message, &self.decoded) {
                    Some(Reading::Unit {
                        unit,
                        values,
                        counter,
                    }) => {
                        if let Some(u) = self.vehicle_unit[unit] {
                            self.unit_sample(u, &values, counter, out);
                            update = Update::Unit(u);
                        }
                    }
                    Some(Reading::Speed {
                        speed_mps,
                        odometer_m,
                    }) => {
                        self.speed.update(self.t_s, speed_mps, odometer_m);
                        update = Update::Speed;
                    }
                    None => {}
                }
            }
        }
        self.check_silent(out);
        update
    }

    /// No frame for `wall_s` seconds of wall clock since the last one: the log's clock is
    /// taken to have run on as fast (a bus that stopped as a whole, a logger that stalled),
    /// and the units gone silent by then are alerted. Nothing before the first frame.
    pub fn idle(&mut self, wall_s: f64, out: &mut Vec<AlertRow>) {
        let Some(last) = self.last_frame else {
            return;
        };
        if !(wall_s > 0.0) {
            return;
        }
        self.t_s = last.0 + wall_s;
        self.t_log_s = last.1 + wall_s;
        self.check_silent(out);
        (self.t_s, self.t_log_s) = last;
    }

    fn check_silent(&mut self, out: &mut Vec<AlertRow>) {
        for (u, why) in self.silent.check(self.t_s) {
            let Silence::NoFrames { for_s, interval_s } = why else {
                continue;
            };
            let mut a = self.alert(
                kind::SILENT,
                format!(
                    "{}: silent, no frame for {for_s:.2} s ({:.0} of its {:.3} s intervals)",
                    self.names[u],
                    for_s / interval_s,
                    interval_s
                ),
            );
            a.unit = Some(self.names[u].clone());
            out.push(a);
        }
    }

    fn unit_sample(
        &mut self,
        u: usize,
        values: &guidance_run::UnitValues,
        counter: Option<u64>,
        out: &mut Vec<AlertRow>,
    ) {
        if let Some(Silence::CounterStopped { frames, counter }) =
            self.silent.frame(u, self.t_s, counter)
        {
            let mut a = self.alert(
                kind::SILENT,
                format!(
                    "{}: silent, its rolling counter stopped at {counter} for {frames} frames",
                    self.names[u]
                ),
            );
            a.unit = Some(self.names[u].clone());
            out.push(a);
        }
        let now = &mut self.units[u];
        now.t_s = Some(self.t_s);
        now.current_a = values.current_a.or(now.current_a);
        now.voltage_v = values.voltage_v.or(now.voltage_v);
        let Some(raw) = values.gap_mm.filter(|g| g.is_finite()) else {
            return;
        };
        now.push_gap(raw, self.offsets_mm[u]);
        let Some(m) = self.geo.magnets.iter().position(|m| m.units.contains(&u)) else {
            return;
        };
        let [uf, ub] = self.geo.magnets[m].units;
        let (Some(gf), Some(gb), Some(d)) = (
            self.units[uf].gap_mm,
            self.units[ub].gap_mm,
            self.distance_m(),
        ) else {
            return;
        };
        let gaps = self.geo.ends_mm(m, gf, gb, d);
        for (k, gap) in gaps.into_iter().enumerate() {
            self.end_sample(m, k, gap, out);
        }
    }

    fn end_sample(&mut self, m: usize, k: usize, gap: f64, out: &mut Vec<AlertRow>) {
        let r = self.rules.clone();
        let speed = self.speed_kmh();
        let predicted = self.predicted.and_then(|p| {
            let e = p.ends.get(&self.end_names[m][k])?;
            Some((e.gap_at(speed?)?, r.k_sigma * e.sigma_mm))
        });
        let e = &mut self.ends[m][k];
        e.gap_mm = Some(gap);
        let watch = e.watch.update(gap, r.clearance_mm + r.watch_mm, r.band);
        let clearance = e.clearance.update(gap, r.clearance_mm, r.band);
        let worse = match predicted {
            Some((p, u)) => e.worse.update(gap, p - u, r.band).then_some((p, u)),
            None => None,
        };
        let name = self.end_names[m][k].clone();
        let mut push = |kind: &str, message: String| {
            let mut a = self.alert(kind, message);
            a.end = Some(name.clone());
            a.gap_mm = Some(gap);
            a.clearance_mm = Some(r.clearance_mm);
            out.push(a);
        };
        if watch {
            push(
                kind::WATCH,
                format!(
                    "{name}: {gap:.2} mm, within the watch band ({:.2} mm margin, under {:.2})",
                    gap - r.clearance_mm,
                    r.watch_mm
                ),
            );
        }
        if clearance {
            push(
                kind::CLEARANCE,
                format!(
                    "{name}: {gap:.2} mm, within the {:.2} mm clearance",
                    r.clearance_mm
                ),
            );
        }
        if let Some((p, u)) = worse {
            push(
                kind::WORSE,
                format!(
                    "{name}: {gap:.2} mm at {:.1} km/h, worse than the predicted {p:.2} mm by more than its {u:.2} mm ({} sigma)",
                    speed.unwrap_or(f64::NAN),
                    r.k_sigma
                ),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_spike_is_dropped_by_the_median_and_the_offset_removed() {
        let mut u = UnitNow::default();
        for (raw, want) in [
            (10.0, 9.6),
            (10.2, 9.8),
            (12.7, 9.8),
            (10.1, 9.8),
            (10.0, 9.7),
        ] {
            u.push_gap(raw, 0.4);
            assert!(
                (u.gap_mm.unwrap() - want).abs() < 1e-12,
                "{raw}: {:?}",
                u.gap_mm
            );
        }
    }

    #[test]
    fn distance_from_the_odometer_or_integrated_and_carried_forward() {
        let mut s = SpeedNow::default();
        s.update(1.0, 10.0, Some(500.0));
        s.update(2.0, 12.0, Some(511.0));
        assert_eq!(s.distance_at(2.5), Some(17.0));
        let mut s = SpeedNow::default();
        s.update(0.0, 0.0, None);
        s.update(2.0, 4.0, None);
        assert_eq!(s.distance_at(2.0), Some(4.0));
        assert_eq!(SpeedNow::default().distance_at(1.0), None);
    }
}
