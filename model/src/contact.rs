//! What a run says about magnet ends touching the rail: per end, how often it started to
//! touch, for how long, and the peak contact force, from the samples' `contact_n`.
//!
//! Sampled at the output rate: a touch shorter than one sample interval can be missed (the
//! smallest end gap, which `edge_gap_m` carries, still shows how close it came).

use crate::simulate::Sample;
use crate::vehicle::Vehicle;
use serde::Serialize;

/// One magnet end's contact over a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EndContact {
    pub magnet: String,
    /// `front` or `back`.
    pub end: &'static str,
    /// Times the end went from clear to touching.
    pub events: u32,
    /// Time in contact, s (sample intervals whose start touches).
    pub time_s: f64,
    pub peak_n: f64,
    pub peak_t_s: f64,
}

/// Every end's contact over a run; `ends` lists only the ends that touched, most time first.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ContactSummary {
    pub events: u32,
    /// Time during which any end touched, s.
    pub time_s: f64,
    pub peak_n: f64,
    pub ends: Vec<EndContact>,
}

/// Accumulates contact per magnet end as samples arrive.
pub struct ContactTally {
    ends: Vec<[EndContact; 2]>,
    any_time_s: f64,
    last: Option<(f64, Vec<[bool; 2]>)>,
}

impl ContactTally {
    pub fn new(vehicle: &Vehicle) -> Self {
        let ends = vehicle
            .magnets
            .iter()
            .map(|m| {
                crate::magnet::END_NAMES.map(|end| EndContact {
                    magnet: m.name.clone(),
                    end,
                    ..EndContact::default()
                })
            })
            .collect();
        ContactTally {
            ends,
            any_time_s: 0.0,
            last: None,
        }
    }

    pub fn push(&mut self, s: &Sample) {
        let touching: Vec<[bool; 2]> = s
            .obs
            .contact_n
            .iter()
            .map(|c| [c[0] > 0.0, c[1] > 0.0])
            .collect();
        if let Some((t_prev, prev)) = &self.last {
            let dt = s.t_s - t_prev;
            let mut any = false;
            for (m, ends) in self.ends.iter_mut().enumerate() {
                for k in 0..2 {
                    if prev[m][k] {
                        ends[k].time_s += dt;
                        any = true;
                    }
                }
            }
            if any {
                self.any_time_s += dt;
            }
        }
        for (m, ends) in self.ends.iter_mut().enumerate() {
            for k in 0..2 {
                let was = self.last.as_ref().is_some_and(|(_, p)| p[m][k]);
                if touching[m][k] && !was {
                    ends[k].events += 1;
                }
                let f = s.obs.contact_n[m][k];
                if f > ends[k].peak_n {
                    ends[k].peak_n = f;
                    ends[k].peak_t_s = s.t_s;
                }
            }
        }
        self.last = Some((s.t_s, touching));
    }

    /// End `k` (0 front, 1 back) of magnet `m`.
    pub fn end(&self, m: usize, k: usize) -> &EndContact {
        &self.ends[m][k]
    }

    pub fn summary(&self) -> ContactSummary {
        let mut ends: Vec<EndContact> = self
            .ends
            .iter()
            .flatten()
            .filter(|e| e.events > 0 || e.peak_n > 0.0)
            .cloned()
            .collect();
        ends.sort_by(|a, b| b.time_s.total_cmp(&a.time_s));
        ContactSummary {
            events: ends.iter().map(|e| e.events).sum(),
            time_s: self.any_time_s,
            peak_n: ends.iter().map(|e| e.peak_n).fold(0.0, f64::max),
            ends,
        }
    }
}

/// The contact summary of a whole run.
pub fn contact_summary(vehicle: &Vehicle, samples: &[Sample]) -> ContactSummary {
    let mut t = ContactTally::new(vehicle);
    samples.iter().for_each(|s| t.push(s));
    t.summary()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::Observation;

    fn sample(t: f64, front_of_first: f64) -> Sample {
        let mut obs = Observation {
            contact_n: vec![[0.0; 2]; 12],
            ..Observation::default()
        };
        obs.contact_n[0][0] = front_of_first;
        Sample {
            t_s: t,
            obs,
            ..Sample::default()
        }
    }

    #[test]
    fn events_time_and_peak_by_hand() {
        let v = Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml").unwrap();
        // 0.2 s apart: touching at 0.4, 0.6 (two intervals), clear, touching again at 1.2.
        let forces = [0.0, 0.0, 100.0, 300.0, 0.0, 0.0, 50.0, 0.0];
        let samples: Vec<Sample> = forces
            .iter()
            .enumerate()
            .map(|(k, f)| sample(k as f64 * 0.2, *f))
            .collect();
        let s = contact_summary(&v, &samples);
        assert_eq!(s.events, 2);
        assert!((s.time_s - 0.6).abs() < 1e-12, "{}", s.time_s);
        assert_eq!(s.peak_n, 300.0);
        assert_eq!(s.ends.len(), 1);
        let e = &s.ends[0];
        assert_eq!((e.magnet.as_str(), e.end, e.events), ("t1-l", "front", 2));
        assert!((e.peak_t_s - 0.6).abs() < 1e-12);
        let none = contact_summary(&v, &samples[..2]);
        assert_eq!((none.events, none.time_s, none.ends.len()), (0, 0.0, 0));
    }
}

/// The magnet end that came closest to its rail over a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestEnd {
    pub magnet: usize,
    /// 0 front, 1 back.
    pub end: usize,
    pub gap_m: f64,
    pub t_s: f64,
}

/// The smallest end gap of any magnet over `samples` (the first, where several tie).
pub fn closest_end(samples: &[crate::Sample]) -> Option<ClosestEnd> {
    samples.iter().fold(None, closer_end)
}

/// `best` or, where `s` has an end gap below it, that end: [`closest_end`] one sample at a time.
pub fn closer_end(best: Option<ClosestEnd>, s: &crate::Sample) -> Option<ClosestEnd> {
    let mut best = best;
    for (magnet, ends) in s.obs.edge_gap_m.iter().enumerate() {
        for (end, &gap_m) in ends.iter().enumerate() {
            if best.is_none_or(|b| gap_m < b.gap_m) {
                best = Some(ClosestEnd {
                    magnet,
                    end,
                    gap_m,
                    t_s: s.t_s,
                });
            }
        }
    }
    best
}
