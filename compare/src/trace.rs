//! A sampled signal in time order and what is asked of it: linear interpolation (the as-of
//! lookup of the sample at or before `t` plus the one after) and resampling onto a grid.

use std::sync::Arc;

/// Samples sorted by time, all finite. Equal timestamps keep arrival order. The instants are
/// shared (`Arc`): a simulated run's 48 unit traces and its speed have one time vector.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    pub t_s: Arc<[f64]>,
    pub value: Vec<f64>,
}

impl Trace {
    /// Sorts by time; drops samples whose time or value is not finite and returns how many.
    pub fn from_samples(mut pairs: Vec<(f64, f64)>) -> (Trace, usize) {
        let before = pairs.len();
        pairs.retain(|(t, v)| t.is_finite() && v.is_finite());
        let dropped = before - pairs.len();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (t_s, value): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
        (
            Trace {
                t_s: t_s.into(),
                value,
            },
            dropped,
        )
    }

    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    pub fn t_first(&self) -> f64 {
        self.t_s.first().copied().unwrap_or(f64::NAN)
    }

    pub fn t_last(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(f64::NAN)
    }

    /// Linear interpolation at `t`; `None` outside the sampled span.
    pub fn at(&self, t: f64) -> Option<f64> {
        let n = self.t_s.len();
        if n == 0 || !(t >= self.t_s[0] && t <= self.t_s[n - 1]) {
            return None;
        }
        // The first sample after t; the one before it is the as-of (backward) match.
        let k = self.t_s.partition_point(|&x| x <= t);
        if k == 0 {
            return Some(self.value[0]);
        }
        if k == n {
            return Some(self.value[n - 1]);
        }
        let (t0, t1) = (self.t_s[k - 1], self.t_s[k]);
        let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        Some(self.value[k - 1] + w * (self.value[k] - self.value[k - 1]))
    }

    /// Median interval between samples (s).
    pub fn median_interval(&self) -> f64 {
        let mut d: Vec<f64> = self
            .t_s
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| *d > 0.0)
            .collect();
        if d.is_empty() {
            return f64::NAN;
        }
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    }

    /// Cumulative trapezoidal integral from the first sample (e.g. distance from speed).
    pub fn integral(&self) -> Trace {
        let mut acc = 0.0;
        let mut value = Vec::with_capacity(self.len());
        for k in 0..self.len() {
            if k > 0 {
                acc += 0.5 * (self.value[k] + self.value[k - 1]) * (self.t_s[k] - self.t_s[k - 1]);
            }
            value.push(acc);
        }
        Trace {
            t_s: self.t_s.clone(),
            value,
        }
    }

    /// For a non-decreasing trace (distance), the first time it reaches `v`, interpolated;
    /// `None` beyond its range.
    pub fn first_time_at(&self, v: f64) -> Option<f64> {
        let n = self.len();
        if n == 0 || !(v >= self.value[0] && v <= self.value[n - 1]) {
            return None;
        }
        let k = self.value.partition_point(|&x| x < v);
        if k == 0 {
            return Some(self.t_s[0]);
        }
        let (v0, v1) = (self.value[k - 1], self.value[k]);
        let w = if v1 > v0 { (v - v0) / (v1 - v0) } else { 0.0 };
        Some(self.t_s[k - 1] + w * (self.t_s[k] - self.t_s[k - 1]))
    }
}

/// `n` uniform instants from `t0` spaced `dt`.
pub fn uniform_grid(t0: f64, t1: f64, dt: f64) -> Vec<f64> {
    if !(dt > 0.0) || !(t1 >= t0) {
        return Vec::new();
    }
    let n = ((t1 - t0) / dt + 1e-9).floor() as usize + 1;
    (0..n).map(|k| t0 + k as f64 * dt).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_inside_and_refuses_outside() {
        let (tr, dropped) =
            Trace::from_samples(vec![(2.0, 20.0), (0.0, 0.0), (1.0, f64::NAN), (1.0, 10.0)]);
        assert_eq!(dropped, 1);
        assert_eq!(*tr.t_s, [0.0, 1.0, 2.0]);
        assert_eq!(tr.at(0.25), Some(2.5));
        assert_eq!(tr.at(2.0), Some(20.0));
        assert_eq!(tr.at(-0.1), None);
        assert_eq!(tr.at(2.1), None);
    }

    #[test]
    fn distance_from_speed_and_back() {
        // 0 for 1 s, ramp to 2 m/s over 2 s, then 2 m/s: distance 0, 2 m at t=3, 4 m at t=4.
        let (v, _) = Trace::from_samples(vec![(0.0, 0.0), (1.0, 0.0), (3.0, 2.0), (4.0, 2.0)]);
        let d = v.integral();
        assert_eq!(d.value, [0.0, 0.0, 2.0, 4.0]);
        assert_eq!(d.first_time_at(0.0), Some(0.0));
        assert_eq!(d.first_time_at(3.0), Some(3.5));
        assert_eq!(d.first_time_at(5.0), None);
    }

    #[test]
    fn grid_includes_both_ends() {
        assert_eq!(uniform_grid(0.0, 1.0, 0.25), [0.0, 0.25, 0.5, 0.75, 1.0]);
        assert!(uniform_grid(1.0, 0.0, 0.1).is_empty());
    }
}
