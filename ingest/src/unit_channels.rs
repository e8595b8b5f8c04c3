//! The unit view of a measured run: each control unit's gap, current and the rest, and the
//! train's speed, picked out of the decoded frames by the unit map (`units.parquet`,
//! `speed.parquet`), with frames lost by each unit's rolling counter.

use crate::decode::SignalValue;
use crate::unit_map::{SignalRef, UnitMap};
use guidance_run::{
    files, RunDirError, RunDirWriter, SpeedColumns, SpeedSample, Table, UnitColumns, UnitValues,
};
use std::collections::BTreeMap;

pub struct UnitChannels<'a> {
    map: &'a UnitMap,
    units: Table<UnitColumns>,
    speed: Vec<SpeedSample>,
    /// A live run's speed table (`guidance watch`), written at every flush.
    speed_live: Option<Table<SpeedColumns>>,
    speed_samples: u64,
    last_counter: Vec<Option<u64>>,
    lost: Vec<u64>,
    /// The odometer's first reading: distances start at 0.
    odometer0: Option<f64>,
    pub unit_samples: u64,
}

/// What the unit view adds to the manifest's counts.
pub struct UnitViewCounts {
    pub unit_samples: u64,
    pub speed_samples: u64,
    pub lost_frames: u64,
    pub lost_frames_per_unit: BTreeMap<String, u64>,
}

/// What one decoded frame says to the unit view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reading {
    /// A control unit's sample (`unit` indexes the map's units); its rolling counter's count
    /// within its modulus.
    Unit {
        unit: usize,
        values: UnitValues,
        counter: Option<u64>,
    },
    /// The train's speed (m/s) and the odometer as sent (m).
    Speed {
        speed_mps: f64,
        odometer_m: Option<f64>,
    },
}

/// The unit view of one decoded frame of `message`, by the unit map; `None` for a message
/// that is neither a unit's nor the speed's (or a speed message without its speed).
#[inline]
pub fn reading(map: &UnitMap, message: u16, decoded: &[SignalValue]) -> Option<Reading> {
    // Without multiplexing a message decodes every signal in order: try that slot first.
    let decoded_of = |r: &SignalRef| {
        decoded
            .get(r.signal as usize)
            .filter(|s| s.signal == r.signal)
            .or_else(|| decoded.iter().find(|s| s.signal == r.signal))
    };
    let value = |r: &SignalRef| decoded_of(r).map(|s| r.convert(s.value));
    if let Some(u) = map.unit_of_message(message) {
        let ch = &map.units[u];
        // The counter's raw bits, not its scaled value: a DBC factor or offset on it must
        // not push the count outside its modulus.
        let counter = ch
            .counter
            .as_ref()
            .and_then(|r| decoded_of(r)?.raw)
            .map(|raw| raw.rem_euclid(ch.counter_modulus as i64) as u64);
        Some(Reading::Unit {
            unit: u,
            values: UnitValues {
                gap_mm: value(&ch.gap_mm),
                current_a: value(&ch.current_a),
                voltage_v: ch.voltage_v.as_ref().and_then(&value),
                accel_mps2: ch.accel_mps2.as_ref().and_then(&value),
                status: ch
                    .status
                    .as_ref()
                    .and_then(&value)
                    .map(|v| v.round() as i64),
                force_n: None,
            },
            counter,
        })
    } else if message == map.speed.message {
        Some(Reading::Speed {
            speed_mps: value(&map.speed.speed_mps)?,
            odometer_m: map.speed.distance_m.as_ref().and_then(value),
        })
    } else {
        None
    }
}

/// Frames lost between two readings of a rolling counter (`prev`, `now` < `modulus`).
fn frames_skipped(prev: u64, now: u64, modulus: u64) -> u64 {
    (now + modulus - prev - 1) % modulus
}

impl<'a> UnitChannels<'a> {
    pub fn create(map: &'a UnitMap, dir: &RunDirWriter) -> Result<Self, RunDirError> {
        Self::create_as(map, dir, false)
    }

    /// As [`create`](Self::create), the tables written live: whole after every flush.
    pub fn create_live(map: &'a UnitMap, dir: &RunDirWriter) -> Result<Self, RunDirError> {
        Self::create_as(map, dir, true)
    }

    fn create_as(map: &'a UnitMap, dir: &RunDirWriter, live: bool) -> Result<Self, RunDirError> {
        let names = map.units.iter().map(|u| u.unit.clone()).collect();
        let n = map.units.len();
        let units_path = dir.path(files::UNITS);
        Ok(UnitChannels {
            map,
            units: if live {
                Table::create_live(&units_path, UnitColumns::new(names))?
            } else {
                Table::create(&units_path, UnitColumns::new(names))?
            },
            speed: Vec::new(),
            speed_live: if live {
                Some(Table::create_live(
                    &dir.path(files::SPEED),
                    SpeedColumns::default(),
                )?)
            } else {
                None
            },
            speed_samples: 0,
            last_counter: vec![None; n],
            lost: vec![0; n],
            odometer0: None,
            unit_samples: 0,
        })
    }

    /// Whether frames of `message` say anything to the unit view (a unit's or the speed's).
    #[inline]
    pub fn reads(&self, message: u16) -> bool {
        self.map.unit_of_message(message).is_some() || message == self.map.speed.message
    }

    /// One decoded frame of `message`: a unit's sample, the speed, or nothing of the view.
    pub fn push(&mut self, message: u16, t_s: f64, decoded: &[SignalValue]) {
        match reading(self.map, message, decoded) {
            Some(Reading::Unit {
                unit: u,
                values,
                counter,
            }) => {
                let ch = &self.map.units[u];
                if let Some(now) = counter {
                    if let Some(prev) = self.last_counter[u] {
                        self.lost[u] += frames_skipped(prev, now, ch.counter_modulus);
                    }
                    self.last_counter[u] = Some(now);
                }
                self.unit_samples += 1;
                self.units.columns().push(u as u32, t_s, &values);
            }
            Some(Reading::Speed {
                speed_mps,
                odometer_m,
            }) => {
                let distance_m = odometer_m.map(|d| d - *self.odometer0.get_or_insert(d));
                let s = SpeedSample {
                    t_s,
                    speed_mps,
                    distance_m,
                };
                self.speed_samples += 1;
                match self.speed_live.as_mut() {
                    Some(t) => t.columns().push(&s),
                    None => self.speed.push(s),
                }
            }
            None => {}
        }
    }

    /// The unit rows so far as one row group (written beside the frames' row group); a live
    /// run's speed rows too.
    pub fn flush(&mut self) -> Result<(), RunDirError> {
        self.units.flush()?;
        if let Some(t) = self.speed_live.as_mut() {
            t.flush()?;
        }
        Ok(())
    }

    /// What the view adds to the manifest's counts so far.
    pub fn counts(&self) -> UnitViewCounts {
        let mut lost_frames_per_unit = BTreeMap::new();
        for (u, ch) in self.map.units.iter().enumerate() {
            if ch.counter.is_some() {
                lost_frames_per_unit.insert(ch.unit.clone(), self.lost[u]);
            }
        }
        UnitViewCounts {
            unit_samples: self.unit_samples,
            speed_samples: self.speed_samples,
            lost_frames: self.lost.iter().sum(),
            lost_frames_per_unit,
        }
    }

    /// Closes `units.parquet` and writes `speed.parquet`.
    pub fn finish(self, dir: &RunDirWriter) -> Result<UnitViewCounts, RunDirError> {
        let counts = self.counts();
        self.units.finish()?;
        match self.speed_live {
            Some(t) => {
                t.finish()?;
            }
            None => guidance_run::write_speed(&dir.path(files::SPEED), &self.speed)?,
        }
        Ok(counts)
    }
}

#[cfg(test)]
mod tests {
    use super::frames_skipped;

    #[test]
    fn rolling_counter_gaps_wrap_at_the_modulus() {
        assert_eq!(frames_skipped(3, 4, 16), 0);
        assert_eq!(frames_skipped(15, 0, 16), 0);
        assert_eq!(frames_skipped(14, 1, 16), 2);
        // the same count again: a whole turn lost (or a repeat; a counter cannot tell)
        assert_eq!(frames_skipped(5, 5, 16), 15);
        let m = 1u64 << 63;
        assert_eq!(frames_skipped(m - 1, 0, m), 0);
        assert_eq!(frames_skipped(0, m - 1, m), m - 2);
    }
}
