//! The speed the model is driven by: constant, or measured samples `(t, V)` interpolated
//! linearly, with the distance travelled integrated exactly (trapezoids of a piecewise-linear V).

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SpeedError {
    #[error("speed profile is empty")]
    Empty,
    #[error("speed profile sample {index} (t = {t_s} s): {message}")]
    Sample {
        index: usize,
        t_s: f64,
        message: String,
    },
    #[error("speed profile has a gap of {gap_s:.3} s at t = {t_s:.3} s (more than {max_gap_s} s without a sample)")]
    Gap {
        t_s: f64,
        gap_s: f64,
        max_gap_s: f64,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct SpeedProfile {
    t: Vec<f64>,
    v: Vec<f64>,
    /// Distance at each sample from the first.
    d: Vec<f64>,
}

impl SpeedProfile {
    pub fn constant(v_mps: f64, duration_s: f64) -> Result<Self, SpeedError> {
        Self::from_samples(
            &[(0.0, v_mps), (duration_s.max(1e-9), v_mps)],
            f64::INFINITY,
        )
    }

    /// A constant speed from `start_s_m` (the front frame's line position) until the vehicle's
    /// front is 1 m before the line's end.
    pub fn constant_to_line_end(
        vehicle: &crate::Vehicle,
        line: &crate::Line,
        v_mps: f64,
        start_s_m: f64,
    ) -> Result<Self, SpeedError> {
        let (_, front) = vehicle.extent_m();
        let secs = ((line.length() - start_s_m - front - 1.0) / v_mps).max(0.0);
        Self::constant(v_mps, secs)
    }

    /// Samples in time order; repeated timestamps keep the last value. `max_gap_s` bounds the
    /// time between samples (a measured profile with holes is refused, not bridged).
    pub fn from_samples(samples: &[(f64, f64)], max_gap_s: f64) -> Result<Self, SpeedError> {
        if samples.is_empty() {
            return Err(SpeedError::Empty);
        }
        let (mut t, mut v) = (
            Vec::with_capacity(samples.len()),
            Vec::with_capacity(samples.len()),
        );
        for (index, &(ts, vs)) in samples.iter().enumerate() {
            let bad = |message: &str| SpeedError::Sample {
                index,
                t_s: ts,
                message: message.into(),
            };
            if !ts.is_finite() || !vs.is_finite() {
                return Err(bad("time and speed must be finite numbers"));
            }
            if vs < 0.0 {
                return Err(bad("speed is negative (the model runs forwards only)"));
            }
            if let Some(&last) = t.last() {
                if ts < last {
                    return Err(bad("time goes backwards"));
                }
                if ts - last > max_gap_s {
                    return Err(SpeedError::Gap {
                        t_s: last,
                        gap_s: ts - last,
                        max_gap_s,
                    });
                }
                if ts == last {
                    *v.last_mut().unwrap() = vs;
                    continue;
                }
            }
            t.push(ts);
            v.push(vs);
        }
        if t.len() == 1 {
            t.push(t[0] + 1e-9);
            v.push(v[0]);
        }
        let mut d = vec![0.0; t.len()];
        for k in 1..t.len() {
            d[k] = d[k - 1] + (t[k] - t[k - 1]) * (v[k] + v[k - 1]) / 2.0;
        }
        Ok(SpeedProfile { t, v, d })
    }

    /// The profile up to `t_end_s`: its samples to the first at or after it, as they are (the
    /// same `at` for every earlier `t`, bit for bit), so a run driven by it is the full run's
    /// beginning (`simulate` steps identically until its last step).
    pub fn until(&self, t_end_s: f64) -> SpeedProfile {
        let n = self.t.partition_point(|&t| t < t_end_s).max(1) + 1;
        let n = n.min(self.t.len());
        SpeedProfile {
            t: self.t[..n].to_vec(),
            v: self.v[..n].to_vec(),
            d: self.d[..n].to_vec(),
        }
    }

    pub fn t_start(&self) -> f64 {
        self.t[0]
    }

    pub fn t_end(&self) -> f64 {
        *self.t.last().unwrap()
    }

    pub fn distance_total(&self) -> f64 {
        *self.d.last().unwrap()
    }

    pub fn max_speed(&self) -> f64 {
        self.v.iter().copied().fold(0.0, f64::max)
    }

    /// Distance since the start, speed and acceleration at `t` (held at the ends).
    #[inline]
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        if t <= self.t[0] {
            return (self.v[0] * (t - self.t[0]), self.v[0], 0.0);
        }
        let n = self.t.len();
        if t >= self.t[n - 1] {
            return (
                self.d[n - 1] + self.v[n - 1] * (t - self.t[n - 1]),
                self.v[n - 1],
                0.0,
            );
        }
        let k = self.t.partition_point(|&x| x <= t) - 1;
        let dt = self.t[k + 1] - self.t[k];
        let a = (self.v[k + 1] - self.v[k]) / dt;
        let u = t - self.t[k];
        (
            self.d[k] + self.v[k] * u + 0.5 * a * u * u,
            self.v[k] + a * u,
            a,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A profile cut at `t` answers every earlier instant with the same bits, and still
    /// reaches `t`.
    #[test]
    fn a_profile_until_t_is_the_profile_before_t() {
        let samples: Vec<(f64, f64)> = (0..400)
            .map(|k| (k as f64 * 0.1, (k as f64 * 0.037).sin().abs() * 7.0))
            .collect();
        let full = SpeedProfile::from_samples(&samples, 1.0).unwrap();
        for cut in [0.0, 0.05, 12.3, 20.0, 39.9, 50.0] {
            let part = full.until(cut);
            assert!(
                part.t_end() >= cut.min(full.t_end()),
                "cut {cut}: ends {}",
                part.t_end()
            );
            let mut t = -0.5;
            while t < cut {
                let (a, b) = (full.at(t), part.at(t));
                assert_eq!(
                    (a.0.to_bits(), a.1.to_bits(), a.2.to_bits()),
                    (b.0.to_bits(), b.1.to_bits(), b.2.to_bits()),
                    "cut {cut}, t {t}"
                );
                t += 0.0173;
            }
        }
    }

    #[test]
    fn distance_is_the_exact_integral_of_linear_speed() {
        let p = SpeedProfile::from_samples(
            &[(0.0, 0.0), (10.0, 10.0), (20.0, 10.0), (25.0, 0.0)],
            30.0,
        )
        .unwrap();
        assert_eq!(p.at(5.0), (12.5, 5.0, 1.0));
        assert_eq!(p.at(15.0).0, 50.0 + 50.0);
        assert!((p.distance_total() - (50.0 + 100.0 + 25.0)).abs() < 1e-12);
        assert_eq!(p.at(30.0), (175.0, 0.0, 0.0));
    }

    #[test]
    fn bad_profiles_are_refused_with_the_sample() {
        assert_eq!(
            SpeedProfile::from_samples(&[], 1.0).unwrap_err(),
            SpeedError::Empty
        );
        let e = SpeedProfile::from_samples(&[(0.0, 1.0), (1.0, -2.0)], 5.0).unwrap_err();
        assert!(e.to_string().contains("sample 1") && e.to_string().contains("negative"));
        let e = SpeedProfile::from_samples(&[(0.0, 1.0), (10.0, 1.0)], 2.0).unwrap_err();
        assert!(matches!(e, SpeedError::Gap { .. }));
        assert!(SpeedProfile::from_samples(&[(0.0, f64::NAN)], 2.0).is_err());
        assert!(SpeedProfile::from_samples(&[(1.0, 1.0), (0.5, 1.0)], 2.0).is_err());
    }
}
