//! ISO/TS 18571 objective rating of a comparison curve against a reference curve: corridor,
//! phase, magnitude and slope scores and their weighted sum.
//!
//! Follows the standard's defaults (the same ones the TU Graz `objective-rating-metrics`
//! package uses, which `tests/iso18571_peer.rs` checks this against): both curves sampled on
//! one uniform grid and of equal length.

use serde::Serialize;

/// Inner and outer corridor half widths, relative to max |reference|.
const CORRIDOR_INNER: f64 = 0.05;
const CORRIDOR_OUTER: f64 = 0.5;
const CORRIDOR_EXPONENT: i32 = 2;
/// Largest phase shift tried, as a fraction of the curve length.
const MAX_SHIFT: f64 = 0.2;
/// Magnitude error at which the magnitude score reaches 0.
const MAGNITUDE_EPS: f64 = 0.5;
/// Sakoe-Chiba band of the dynamic time warping, as a fraction of the curve length.
const DTW_BAND: f64 = 0.1;
/// Slope error at which the slope score reaches 0.
const SLOPE_EPS: f64 = 2.0;
/// Fewest samples the slope's 9-point moving average needs.
pub const MIN_SAMPLES: usize = 10;
/// Most grid samples a curve is rated on. The phase search and the banded time warping grow
/// as N^2 in time and the warping also in memory, so a longer window is rated on a coarser
/// grid (figures: benches/README.md, the one-hour validate).
pub const MAX_GRID_SAMPLES: usize = 4096;

/// The grid interval to rate `t0..t1` on: `dt`, or coarser where the window would need more
/// than [`MAX_GRID_SAMPLES`] samples.
pub fn grid_interval(t0: f64, t1: f64, dt: f64) -> f64 {
    dt.max((t1 - t0) / (MAX_GRID_SAMPLES - 1) as f64)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Grade {
    Excellent,
    Good,
    Fair,
    Poor,
}

impl Grade {
    pub fn of(rating: f64) -> Grade {
        if rating > 0.94 {
            Grade::Excellent
        } else if rating > 0.80 {
            Grade::Good
        } else if rating > 0.58 {
            Grade::Fair
        } else {
            Grade::Poor
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Grade::Excellent => "excellent",
            Grade::Good => "good",
            Grade::Fair => "fair",
            Grade::Poor => "poor",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IsoRating {
    /// Corridor score Z.
    pub corridor: f64,
    /// Phase score E_P.
    pub phase: f64,
    /// Magnitude score E_M (on the phase-shifted curves).
    pub magnitude: f64,
    /// Slope score E_S (on the phase-shifted curves).
    pub slope: f64,
    /// R = 0.4 Z + 0.2 (E_P + E_M + E_S).
    pub overall: f64,
    pub grade: Grade,
    /// The phase shift that maximised the cross-correlation, in samples; positive when the
    /// comparison lags the reference.
    pub shift_samples: i64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IsoError {
    #[error("curves differ in length: reference {reference}, comparison {comparison}")]
    LengthMismatch { reference: usize, comparison: usize },
    #[error("{0} samples: the ISO 18571 rating needs at least {MIN_SAMPLES}")]
    TooShort(usize),
    #[error("sample {0} is not a finite number")]
    NotFinite(usize),
}

/// Rates `comparison` against `reference`, both sampled on the same uniform grid.
pub fn rate(reference: &[f64], comparison: &[f64]) -> Result<IsoRating, IsoError> {
    if reference.len() != comparison.len() {
        return Err(IsoError::LengthMismatch {
            reference: reference.len(),
            comparison: comparison.len(),
        });
    }
    let n = reference.len();
    if n < MIN_SAMPLES {
        return Err(IsoError::TooShort(n));
    }
    if let Some(k) = (0..n).find(|&k| !reference[k].is_finite() || !comparison[k].is_finite()) {
        return Err(IsoError::NotFinite(k));
    }
    let corridor = corridor_score(reference, comparison);
    let (shift, t_ts, c_ts) = best_shift(reference, comparison);
    let max_shift = n as f64 * MAX_SHIFT;
    let phase = if shift == 0 {
        1.0
    } else if (shift.unsigned_abs() as f64) >= max_shift {
        0.0
    } else {
        (max_shift - shift.unsigned_abs() as f64) / max_shift
    };
    let magnitude = magnitude_score(t_ts, c_ts);
    let slope = slope_score(t_ts, c_ts);
    let overall = 0.4 * corridor + 0.2 * (phase + magnitude + slope);
    Ok(IsoRating {
        corridor,
        phase,
        magnitude,
        slope,
        overall,
        grade: Grade::of(overall),
        shift_samples: shift,
    })
}

fn corridor_score(t: &[f64], c: &[f64]) -> f64 {
    let norm = t.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (inner, outer) = (CORRIDOR_INNER * norm, CORRIDOR_OUTER * norm);
    let sum: f64 = t
        .iter()
        .zip(c)
        .map(|(a, b)| {
            let d = (a - b).abs();
            if d < inner {
                1.0
            } else if d > outer {
                0.0
            } else {
                ((outer - d) / (outer - inner)).powi(CORRIDOR_EXPONENT)
            }
        })
        .sum();
    sum / t.len() as f64
}

/// Pearson correlation; NaN for a constant curve (then no shift ever wins, as in the peer).
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    sab / (saa * sbb).sqrt()
}

/// The shift of `c` against `t` (within 20 % of N) with the largest correlation; on a tie the
/// smallest shift, and left before right, as the standard says. Returns the overlapping parts.
fn best_shift<'a>(t: &'a [f64], c: &'a [f64]) -> (i64, &'a [f64], &'a [f64]) {
    let n = t.len();
    let window = (n as f64 * MAX_SHIFT).floor() as usize + 1;
    let mut best = (pearson(t, c), 0i64, t, c);
    for k in 1..window.min(n - 1) {
        let left = pearson(&t[..n - k], &c[k..]);
        if left > best.0 {
            best = (left, k as i64, &t[..n - k], &c[k..]);
        }
        let right = pearson(&t[k..], &c[..n - k]);
        if right > best.0 {
            best = (right, -(k as i64), &t[k..], &c[..n - k]);
        }
    }
    (best.1, best.2, best.3)
}

/// Dynamic time warping (squared cost, symmetric steps of weight 1, Sakoe-Chiba band), then
/// the L1 error of the warped curves relative to the warped reference.
fn magnitude_score(t: &[f64], c: &[f64]) -> f64 {
    let (ct, tt) = dtw_warp(c, t);
    let num: f64 = ct.iter().zip(&tt).map(|(a, b)| (a - b).abs()).sum();
    let den: f64 = tt.iter().map(|v| v.abs()).sum();
    let e = num / den;
    if e == 0.0 {
        1.0
    } else if e > MAGNITUDE_EPS {
        0.0
    } else {
        (MAGNITUDE_EPS - e) / MAGNITUDE_EPS
    }
}

/// Warps `x` against `y` (equal lengths); returns both along the optimal path. Only the band
/// |i - j| <= w is stored, so memory is N (2w + 1).
fn dtw_warp(x: &[f64], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = x.len();
    let w = ((DTW_BAND * n as f64).ceil() as usize).saturating_sub(1);
    let width = 2 * w + 1;
    let mut d = vec![f64::INFINITY; n * width];
    // Cell (i, j) lives at i * width + (j + w - i).
    let at = |i: usize, j: usize| -> Option<usize> {
        (j + w >= i && j <= i + w && j < n).then(|| i * width + (j + w - i))
    };
    let get = |d: &[f64], i: isize, j: isize| -> f64 {
        if i < 0 || j < 0 {
            return f64::INFINITY;
        }
        at(i as usize, j as usize).map_or(f64::INFINITY, |k| d[k])
    };
    for i in 0..n {
        for j in i.saturating_sub(w)..(i + w + 1).min(n) {
            let cost = (x[i] - y[j]).powi(2);
            let k = at(i, j).expect("in band");
            if i == 0 && j == 0 {
                d[k] = cost;
                continue;
            }
            let (ii, jj) = (i as isize, j as isize);
            let best = get(&d, ii - 1, jj)
                .min(get(&d, ii, jj - 1))
                .min(get(&d, ii - 1, jj - 1));
            if best.is_finite() {
                d[k] = best + cost;
            }
        }
    }
    // Backtrack from the end; on ties the first of (up, left, diagonal), as the peer does.
    let (mut i, mut j) = (n as isize - 1, n as isize - 1);
    let mut path = vec![(i as usize, j as usize)];
    while i > 0 || j > 0 {
        let steps = [(-1, 0), (0, -1), (-1, -1)];
        let mut pick = None;
        let mut best = f64::INFINITY;
        for (di, dj) in steps {
            let v = get(&d, i + di, j + dj);
            if v < best {
                best = v;
                pick = Some((di, dj));
            }
        }
        let Some((di, dj)) = pick else { break };
        i += di;
        j += dj;
        path.push((i as usize, j as usize));
    }
    path.reverse();
    (
        path.iter().map(|&(i, _)| x[i]).collect(),
        path.iter().map(|&(_, j)| y[j]).collect(),
    )
}

/// Central-difference slope (one-sided at the ends) smoothed by a 9-point moving average that
/// shrinks to 7, 5, 3, 1 points towards the ends.
fn smoothed_slope(v: &[f64]) -> Vec<f64> {
    let n = v.len();
    let mut d0 = vec![0.0; n];
    d0[0] = v[1] - v[0];
    d0[n - 1] = v[n - 1] - v[n - 2];
    for k in 1..n - 1 {
        d0[k] = (v[k + 1] - v[k - 1]) / 2.0;
    }
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let mut d = vec![0.0; n];
    for k in 4..n - 4 {
        d[k] = mean(&d0[k - 4..k + 5]);
    }
    for (k, nr) in [1usize, 3, 5, 7].into_iter().enumerate() {
        d[k] = mean(&d0[..nr]);
        d[n - 1 - k] = mean(&d0[n - nr..]);
    }
    d
}

fn slope_score(t: &[f64], c: &[f64]) -> f64 {
    let (dt, dc) = (smoothed_slope(t), smoothed_slope(c));
    let num: f64 = dc.iter().zip(&dt).map(|(a, b)| (a - b).abs()).sum();
    let den: f64 = dt.iter().map(|v| v.abs()).sum();
    let e = num / den;
    if e <= 0.0 {
        1.0
    } else if e >= SLOPE_EPS {
        0.0
    } else {
        (SLOPE_EPS - e) / SLOPE_EPS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(n: usize, shift: f64, gain: f64) -> Vec<f64> {
        (0..n)
            .map(|k| gain * ((k as f64 - shift) * 0.05).sin() + 2.0)
            .collect()
    }

    #[test]
    fn identical_curves_rate_one() {
        let a = sine(400, 0.0, 1.0);
        let r = rate(&a, &a).unwrap();
        assert_eq!(
            (r.corridor, r.phase, r.magnitude, r.slope, r.overall),
            (1.0, 1.0, 1.0, 1.0, 1.0)
        );
        assert_eq!(r.grade, Grade::Excellent);
    }

    #[test]
    fn a_delayed_copy_is_found_at_its_shift() {
        let a = sine(400, 0.0, 1.0);
        let b = sine(400, 7.0, 1.0);
        let r = rate(&a, &b).unwrap();
        assert_eq!(r.shift_samples, 7);
        // Phase score by hand: (0.2 * 400 - 7) / (0.2 * 400).
        assert!((r.phase - 73.0 / 80.0).abs() < 1e-12);
    }

    #[test]
    fn corridor_by_hand() {
        // max |T| = 10: inner 0.5, outer 5. Errors 0.1 (1), 2.75 (0.25), 6 (0): mean over 10.
        let t = vec![10.0; 10];
        let mut c = vec![10.1; 10];
        c[1] = 12.75;
        c[2] = 16.0;
        assert!((corridor_score(&t, &c) - (8.0 + 0.25) / 10.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert_eq!(rate(&[1.0; 5], &[1.0; 5]), Err(IsoError::TooShort(5)));
        assert!(matches!(
            rate(&[1.0; 12], &[1.0; 11]),
            Err(IsoError::LengthMismatch { .. })
        ));
        let mut b = vec![1.0; 12];
        b[3] = f64::NAN;
        assert_eq!(rate(&[1.0; 12], &b), Err(IsoError::NotFinite(3)));
    }

    #[test]
    fn a_long_window_is_rated_on_at_most_the_grid_cap() {
        // Ten minutes at 150 ms is 4001 samples: kept. An hour would be 24,001: 0.879 s.
        assert_eq!(grid_interval(0.0, 600.0, 0.15), 0.15);
        let dt = grid_interval(0.0, 3600.0, 0.15);
        assert!((dt - 3600.0 / 4095.0).abs() < 1e-12, "{dt}");
        assert_eq!(
            crate::trace::uniform_grid(0.0, 3600.0, dt).len(),
            MAX_GRID_SAMPLES
        );
    }

    #[test]
    fn grades_at_their_bounds() {
        assert_eq!(Grade::of(0.95), Grade::Excellent);
        assert_eq!(Grade::of(0.94), Grade::Good);
        assert_eq!(Grade::of(0.80), Grade::Fair);
        assert_eq!(Grade::of(0.58), Grade::Poor);
    }
}
