//! A control unit that falls silent: no frame for `intervals` of its own update interval (the
//! median of its recent intervals, by the log's clock, so a followed log replayed at any rate
//! reads the same), or frames whose rolling counter has stopped.

/// Intervals kept per unit for its median.
const KEEP: usize = 9;

#[derive(Clone, Debug, Default)]
struct UnitClock {
    last_t_s: Option<f64>,
    recent: Vec<f64>,
    next: usize,
    median_s: Option<f64>,
    counter: Option<u64>,
    same_counter: u32,
    silent: bool,
}

/// Why a unit is silent.
#[derive(Clone, Debug, PartialEq)]
pub enum Silence {
    /// No frame for this long (s), against its usual interval (s).
    NoFrames { for_s: f64, interval_s: f64 },
    /// The rolling counter has read the same for this many frames.
    CounterStopped { frames: u32, counter: u64 },
}

pub struct SilentWatch {
    units: Vec<UnitClock>,
    intervals: f64,
}

impl SilentWatch {
    pub fn new(units: usize, intervals: f64) -> Self {
        SilentWatch {
            units: vec![UnitClock::default(); units],
            intervals,
        }
    }

    /// A frame of `unit` at run time `t_s` with its counter; `Some` when it shows the counter
    /// stopped (raised once until the counter moves again).
    pub fn frame(&mut self, unit: usize, t_s: f64, counter: Option<u64>) -> Option<Silence> {
        let u = &mut self.units[unit];
        if let Some(prev) = u.last_t_s {
            let dt = t_s - prev;
            if dt > 0.0 {
                if u.recent.len() < KEEP {
                    u.recent.push(dt);
                } else {
                    u.recent[u.next] = dt;
                    u.next = (u.next + 1) % KEEP;
                }
                let mut s = u.recent.clone();
                s.sort_by(f64::total_cmp);
                u.median_s = Some(s[s.len() / 2]);
            }
        }
        u.last_t_s = Some(t_s);
        let stopped = match (counter, u.counter) {
            (Some(now), Some(prev)) if now == prev => {
                u.same_counter += 1;
                (u.same_counter as f64 >= self.intervals).then_some(Silence::CounterStopped {
                    frames: u.same_counter + 1,
                    counter: now,
                })
            }
            _ => {
                u.same_counter = 0;
                None
            }
        };
        u.counter = counter;
        match stopped {
            Some(s) if !u.silent => {
                u.silent = true;
                Some(s)
            }
            Some(_) => None,
            None => {
                u.silent = false;
                None
            }
        }
    }

    /// At run time `now_s` (the latest frame's), the units that have just fallen silent.
    pub fn check(&mut self, now_s: f64) -> Vec<(usize, Silence)> {
        let mut out = Vec::new();
        for (k, u) in self.units.iter_mut().enumerate() {
            let (Some(last), Some(interval)) = (u.last_t_s, u.median_s) else {
                continue;
            };
            let quiet = now_s - last;
            if !u.silent && quiet > self.intervals * interval {
                u.silent = true;
                out.push((
                    k,
                    Silence::NoFrames {
                        for_s: quiet,
                        interval_s: interval,
                    },
                ));
            }
        }
        out
    }

    pub fn is_silent(&self, unit: usize) -> bool {
        self.units[unit].silent
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_unit_that_stops_is_silent_once_and_again_after_it_resumes() {
        let mut w = SilentWatch::new(2, 5.0);
        let mut counter = 0;
        for k in 0..20 {
            let t = k as f64 * 0.1;
            counter = (counter + 1) % 16;
            assert!(w.frame(0, t, Some(counter)).is_none());
            assert!(w.frame(1, t + 0.05, Some(counter)).is_none());
            assert!(w.check(t + 0.05).is_empty());
        }
        // unit 1 stops at 1.95 s; unit 0 goes on: silent once 5 intervals (0.5 s) have passed
        let mut raised = Vec::new();
        for k in 20..40 {
            let t = k as f64 * 0.1;
            w.frame(0, t, Some(k % 16));
            for (u, why) in w.check(t) {
                raised.push((u, t, why));
            }
        }
        assert_eq!(raised.len(), 1, "{raised:?}");
        let (u, t, why) = &raised[0];
        assert_eq!(*u, 1);
        assert!((t - 2.5).abs() < 1e-9, "at {t}");
        assert!(
            matches!(why, Silence::NoFrames { interval_s, .. } if (interval_s - 0.1).abs() < 1e-9)
        );
        assert!(w.is_silent(1));
        // it resumes, then its counter stops: five repeats make it silent again, once
        assert!(w.frame(1, 4.0, Some(3)).is_none());
        assert!(!w.is_silent(1));
        let stops: Vec<_> = (1..9)
            .filter_map(|k| w.frame(1, 4.0 + k as f64 * 0.1, Some(3)))
            .collect();
        assert_eq!(
            stops,
            [Silence::CounterStopped {
                frames: 6,
                counter: 3
            }]
        );
    }
}
