//! Timing of `guidance replay`: when each frame of a log is due, like canplayer.
//!
//! Pure logic, so it is tested here; the socket side lives in [`crate::live`].

use std::time::Duration;

/// Replay speed: a factor on the log's own timing, or as fast as the bus takes frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rate {
    Factor(f64),
    Max,
}

/// Send times relative to the replay start, from log timestamps (ns) in arrival order.
///
/// Gaps are scaled by `1/factor`; a timestamp that goes backwards is sent at once (zero gap)
/// rather than reordering the log, which keeps the arrival order the log recorded.
#[derive(Clone, Debug)]
pub struct Schedule {
    rate: Rate,
    prev_ns: Option<i64>,
    due: Duration,
}

impl Schedule {
    pub fn new(rate: Rate) -> Self {
        Schedule {
            rate,
            prev_ns: None,
            due: Duration::ZERO,
        }
    }

    /// Offset from the replay start at which this frame is due.
    pub fn due(&mut self, t_ns: i64) -> Duration {
        if let (Rate::Factor(f), Some(prev)) = (self.rate, self.prev_ns) {
            let gap = (t_ns - prev).max(0) as f64 / f;
            self.due += Duration::from_nanos(gap.round() as u64);
        }
        if self.prev_ns.is_none_or(|p| t_ns >= p) {
            self.prev_ns = Some(t_ns);
        }
        self.due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_scales_gaps_and_never_goes_back() {
        let mut s = Schedule::new(Rate::Factor(2.0));
        let due: Vec<u128> = [
            1_000_000_000i64,
            1_100_000_000,
            1_050_000_000,
            1_300_000_000,
        ]
        .iter()
        .map(|&t| s.due(t).as_millis())
        .collect();
        // 100 ms gap at 2x is 50 ms; the backwards frame goes at once; then 200 ms from 1.1 s.
        assert_eq!(due, [0, 50, 50, 150]);
        let mut s = Schedule::new(Rate::Max);
        assert!([5i64, 10, 20].iter().all(|&t| s.due(t) == Duration::ZERO));
    }
}
