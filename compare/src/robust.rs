//! Robust location: Huber's M-estimate with a MAD scale, so single-frame CAN spikes and short
//! model misfits do not move it, with its asymptotic standard error.

use serde::Serialize;

/// Huber's tuning constant: 95 % efficiency for Gaussian noise.
const HUBER_K: f64 = 1.345;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    pub value: f64,
    /// Standard error, treating samples as independent (residuals correlated in time make
    /// the true uncertainty larger).
    pub sigma: f64,
    /// Robust scale of the samples (1.4826 MAD).
    pub scale: f64,
    pub n: usize,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

pub fn huber_location(x: &[f64]) -> Option<Estimate> {
    let x: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    let n = x.len();
    if n == 0 {
        return None;
    }
    let mut mu = median(&mut x.clone());
    let mut dev: Vec<f64> = x.iter().map(|v| (v - mu).abs()).collect();
    let scale = (1.4826 * median(&mut dev)).max(1e-12);
    for _ in 0..50 {
        let (mut sw, mut swx) = (0.0, 0.0);
        for v in &x {
            let z = ((v - mu) / scale).abs();
            let w = if z <= HUBER_K { 1.0 } else { HUBER_K / z };
            sw += w;
            swx += w * v;
        }
        let next = swx / sw;
        let done = (next - mu).abs() < 1e-12 * scale.max(1.0);
        mu = next;
        if done {
            break;
        }
    }
    let (mut psi2, mut dpsi) = (0.0, 0.0);
    for v in &x {
        let z = (v - mu) / scale;
        let p = z.clamp(-HUBER_K, HUBER_K);
        psi2 += p * p;
        if z.abs() <= HUBER_K {
            dpsi += 1.0;
        }
    }
    let nf = n as f64;
    let sigma = if dpsi > 0.0 {
        scale * ((psi2 / nf) / (dpsi / nf).powi(2) / nf).sqrt()
    } else {
        f64::INFINITY
    };
    Some(Estimate {
        value: mu,
        sigma,
        scale,
        n,
    })
}

/// Noise level of a residual series from its sample-to-sample differences (1.4826 MAD of the
/// differences / sqrt 2): model misfit varies slowly and does not inflate it.
/// The smallest noise level a signal is credited with, in its units: about the resolution a
/// guidance unit reports (a model compared with a model has none, and a misfit over a zero
/// noise would be infinite). The calibration scales its residuals by the same floors.
pub const NOISE_FLOOR_GAP_MM: f64 = 0.005;
pub const NOISE_FLOOR_CURRENT_A: f64 = 0.01;

pub fn difference_noise(r: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = r.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    if d.is_empty() {
        return None;
    }
    Some(1.4826 * median(&mut d) / std::f64::consts::SQRT_2)
}

/// Single-frame CAN spikes: samples beyond 8 robust sigmas (at least `min_scale`) of the
/// series' Huber location.
pub fn spikes(r: &[f64], min_scale: f64) -> Vec<bool> {
    match huber_location(r) {
        Some(e) => r
            .iter()
            .map(|v| ((v - e.value) / e.scale.max(min_scale)).abs() > 8.0)
            .collect(),
        None => vec![false; r.len()],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spikes_do_not_move_it() {
        // A constant 0.4 with alternating ±0.02 noise and 5 % spikes of +2.5.
        let x: Vec<f64> = (0..400)
            .map(|k| {
                0.4 + if k % 2 == 0 { 0.02 } else { -0.02 } + if k % 20 == 0 { 2.5 } else { 0.0 }
            })
            .collect();
        let e = huber_location(&x).unwrap();
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        assert!((mean - 0.4).abs() > 0.1, "the plain mean moves ({mean})");
        assert!((e.value - 0.4).abs() < 0.01, "Huber {}", e.value);
        assert!(e.sigma > 0.0 && e.sigma < 0.01);
    }

    #[test]
    fn gaussian_standard_error_is_near_sigma_over_root_n() {
        let mut r = 12345u64;
        let mut normal = || {
            // Box-Muller on a tiny LCG: deterministic.
            let mut u = || {
                r = r
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((r >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let x: Vec<f64> = (0..10_000).map(|_| 3.0 + 0.5 * normal()).collect();
        let e = huber_location(&x).unwrap();
        let expected = 0.5 / 100.0;
        assert!((e.sigma / expected - 1.0).abs() < 0.1, "sigma {}", e.sigma);
        assert!((e.value - 3.0).abs() < 4.0 * expected);
    }

    #[test]
    fn spikes_are_flagged_and_slow_drift_is_not_noise() {
        // A slow ramp with alternating ±0.01 noise and one 1.0 spike.
        let mut r: Vec<f64> = (0..200)
            .map(|k| k as f64 * 1e-3 + if k % 2 == 0 { 0.01 } else { -0.01 })
            .collect();
        r[50] += 1.0;
        let s = spikes(&r, 1e-6);
        assert_eq!(s.iter().filter(|x| **x).count(), 1);
        assert!(s[50]);
        // Differences of ±0.02 (plus the ramp's 1e-3): about 0.021 / sqrt 2 * 1.4826.
        let n = difference_noise(&r).unwrap();
        assert!(
            (n - 1.4826 * 0.021 / std::f64::consts::SQRT_2).abs() < 2e-3,
            "{n}"
        );
    }

    #[test]
    fn nothing_finite_gives_none() {
        assert!(huber_location(&[f64::NAN]).is_none());
    }
}
