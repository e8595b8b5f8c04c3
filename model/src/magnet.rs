//! Half-magnet physics: attraction `F = k (i / delta)^2` and the coil `u = R i + d(L i)/dt`
//! with `L = 2 k / delta` (paper II, IV; DESIGN physics).

/// Below this gap the formulas are held at it: the magnet face is on the rail (contact is a
/// separate stiff spring), and `1/delta` must not blow up.
pub const MIN_GAP_M: f64 = 1e-3;

/// A magnet's two ends, in the order of every `[front, back]` pair the model keeps.
pub const END_NAMES: [&str; 2] = ["front", "back"];

/// Attraction of one half magnet on its rail (N), current never negative.
#[inline]
pub fn attraction_n(k: f64, current_a: f64, gap_m: f64) -> f64 {
    let i = current_a.max(0.0);
    let d = gap_m.max(MIN_GAP_M);
    k * (i / d) * (i / d)
}

#[inline]
pub fn inductance_h(k: f64, gap_m: f64) -> f64 {
    2.0 * k / gap_m.max(MIN_GAP_M)
}

/// `di/dt` from `u = R i + L di/dt + i dL/dt`, `dL/dt = -2 k delta' / delta^2`; a coil at zero
/// current cannot be driven negative (the chopper is unidirectional in current).
#[inline]
pub fn current_rate(
    k: f64,
    r_ohm: f64,
    u_v: f64,
    current_a: f64,
    gap_m: f64,
    gap_rate_mps: f64,
) -> f64 {
    let d = gap_m.max(MIN_GAP_M);
    let l = 2.0 * k / d;
    let i = current_a.max(0.0);
    let di = (u_v - r_ohm * i + 2.0 * k * i * gap_rate_mps / (d * d)) / l;
    // A step that overshoots below zero is pulled straight back (1 ms), never driven further.
    if current_a < 0.0 {
        di.max(0.0) - current_a * 1e3
    } else if current_a == 0.0 && di < 0.0 {
        0.0
    } else {
        di
    }
}

/// The gap along a straight magnet facing a curved rail: `delta(x) = a + b x + c x^2`, with `x`
/// along the magnet from its centre. A straight magnet against a rail of curvature `kappa`
/// has exactly this shape (the rail's offset from its tangent is `kappa x^2 / 2`), so the two
/// sensor gaps and the curvature fix it, and the ends lie `3 c L^2 / 16` from the sensors
/// (sensors at `+-L/4`): the chord offset, millimetres on curves of a few hundred metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GapProfile {
    pub a: f64,
    pub b: f64,
    pub c: f64,
}

impl GapProfile {
    /// Through the front sensor's gap at `+x_s` and the back sensor's at `-x_s`, with the
    /// quadratic coefficient `c` (`pull * kappa / 2`: positive where the rail curves away
    /// from the magnet's ends).
    #[inline]
    pub fn through_sensors(front_m: f64, back_m: f64, x_s: f64, c: f64) -> Self {
        GapProfile {
            a: (front_m + back_m) / 2.0 - c * x_s * x_s,
            b: (front_m - back_m) / (2.0 * x_s),
            c,
        }
    }

    #[inline]
    pub fn at(&self, x: f64) -> f64 {
        self.a + x * (self.b + x * self.c)
    }
}

/// Pieces a half magnet is cut into: the gap is linear on each (the quadratic's error is
/// `c h^2 / 8`, 0.04 mm at R = 400 m for a 1.5 m half), and `1/delta^2` is integrated exactly
/// on a linear gap, so the concentration at a closing end is kept, not averaged away.
const PIECES: usize = 4;

/// Attraction of a half magnet spanning `x0..x1` along its gap profile, and the `x` where it
/// acts: `k/l (i/delta(x))^2` per unit length, whose integral over a uniform gap is the
/// lumped `k (i/delta)^2`. `i/delta` is capped at `i_over_gap_max` where the iron saturates.
#[inline]
pub fn distributed_attraction(
    k: f64,
    current_a: f64,
    profile: &GapProfile,
    x0: f64,
    x1: f64,
    i_over_gap_max: f64,
) -> (f64, f64) {
    let i = current_a.max(0.0);
    let len = x1 - x0;
    if i == 0.0 || len <= 0.0 {
        return (0.0, (x0 + x1) / 2.0);
    }
    let floor = i / i_over_gap_max;
    let h = len / PIECES as f64;
    // The node gaps and their reciprocals once (the right-hand side runs this 24 times per
    // evaluation): each piece then costs multiplications only.
    let mut gap = [0.0; PIECES + 1];
    let mut inv = [0.0; PIECES + 1];
    for j in 0..=PIECES {
        gap[j] = profile.at(x0 + j as f64 * h).max(floor);
        inv[j] = 1.0 / gap[j];
    }
    let (mut sum0, mut sum1) = (0.0, 0.0);
    for j in 0..PIECES {
        let xa = x0 + j as f64 * h;
        // Exact on a linear gap from gap[j] to gap[j+1] over h: the integral of 1/delta^2
        // and of (x - xa)/delta^2.
        let i0 = h * inv[j] * inv[j + 1];
        let i1 = h * h * inv[j] * inv[j] * first_moment_factor(gap[j + 1] * inv[j] - 1.0);
        sum0 += i0;
        sum1 += xa * i0 + i1;
    }
    (k / len * i * i * sum0, sum1 / sum0)
}

/// `(ln(1+e) + 1/(1+e) - 1) / e^2`, by its series near `e = 0` (where the closed form cancels,
/// and which spares a logarithm on every piece: on a 400 m arc the end pieces' gaps differ by
/// about 12 %).
#[inline]
fn first_moment_factor(e: f64) -> f64 {
    if e.abs() < 0.2 {
        // sum over n >= 2 of (-1)^n (n-1)/n e^(n-2), to e^7: error below 6e-6 relative.
        0.5 + e
            * (-2.0 / 3.0
                + e * (0.75
                    + e * (-0.8
                        + e * (5.0 / 6.0 + e * (-6.0 / 7.0 + e * (0.875 + e * (-8.0 / 9.0)))))))
    } else {
        ((1.0 + e).ln() + 1.0 / (1.0 + e) - 1.0) / (e * e)
    }
}

/// Normal force where a magnet end reaches its skid clearance: a stiff spring and damper,
/// never pulling (N, pushing the magnet away from the rail).
#[inline]
pub fn contact_n(
    gap_m: f64,
    gap_rate_mps: f64,
    clearance_m: f64,
    stiffness_n_per_m: f64,
    damping_ns_per_m: f64,
) -> f64 {
    if gap_m >= clearance_m {
        return 0.0;
    }
    (stiffness_n_per_m * (clearance_m - gap_m) - damping_ns_per_m * gap_rate_mps).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attraction_and_coil_by_hand() {
        // k = 1.28e-3, 25 A at 10 mm: 1.28e-3 * 2500^2 = 8000 N
        assert!((attraction_n(1.28e-3, 25.0, 0.010) - 8000.0).abs() < 1e-9);
        assert_eq!(attraction_n(1.28e-3, -3.0, 0.010), 0.0);
        assert!((inductance_h(1.28e-3, 0.010) - 0.256).abs() < 1e-12);
        // steady state: u = R i gives di/dt = 0
        assert!(current_rate(1.28e-3, 1.2, 30.0, 25.0, 0.010, 0.0).abs() < 1e-12);
        // closing gap (rate < 0) at constant voltage: back-emf term 2 k i delta'/delta^2 / L
        let di = current_rate(1.28e-3, 1.2, 30.0, 25.0, 0.010, -0.01);
        assert!((di - (2.0 * 1.28e-3 * 25.0 * -0.01 / 1e-4) / 0.256).abs() < 1e-9);
        assert_eq!(current_rate(1.28e-3, 1.2, -400.0, 0.0, 0.010, 0.0), 0.0);
    }

    /// The coil cannot carry negative current: driven down at -440 V from 0.2 A, an explicit
    /// integration at 0.1 ms stops at zero, and a step's overshoot below zero is pulled back
    /// within a millisecond (the rate `-i / 1 ms`), even while the chopper still drives down.
    #[test]
    fn a_coil_driven_down_stops_at_zero_and_an_overshoot_is_pulled_back() {
        let (k, r, gap) = (1.28e-3, 1.2, 0.010);
        let (mut i, dt) = (0.2, 1e-4);
        let mut lowest = i;
        for _ in 0..200 {
            i += dt * current_rate(k, r, -440.0, i, gap, 0.0);
            lowest = lowest.min(i);
        }
        // The first steps overshoot (L = 0.256 H: -1719 A/s), then the rate pulls back.
        assert!(lowest > -0.2, "lowest {lowest} A");
        assert!(i.abs() < 1e-3, "after 20 ms: {i} A");
        let mut i = -0.05;
        for _ in 0..10 {
            i += dt * current_rate(k, r, -440.0, i, gap, 0.0);
        }
        assert!(
            i > -0.05 * 0.9f64.powi(10) * 1.01,
            "pulled back: {i} A after 1 ms"
        );
        assert!(i <= 0.0, "and no further than zero: {i} A");
    }

    /// Simpson's rule on 20,000 intervals: the reference the closed form must meet.
    fn simpson(f: impl Fn(f64) -> f64, x0: f64, x1: f64) -> f64 {
        let n = 20_000;
        let h = (x1 - x0) / n as f64;
        (0..=n)
            .map(|j| {
                let w = if j == 0 || j == n {
                    1.0
                } else if j % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                w * f(x0 + j as f64 * h)
            })
            .sum::<f64>()
            * h
            / 3.0
    }

    #[test]
    fn a_uniform_gap_gives_the_lumped_force_at_the_half_centre() {
        let p = GapProfile {
            a: 0.010,
            b: 0.0,
            c: 0.0,
        };
        let (f, x) = distributed_attraction(1.28e-3, 25.0, &p, 0.0, 1.5, 1e9);
        assert!((f - 8000.0).abs() < 1e-9, "{f}");
        assert!((x - 0.75).abs() < 1e-12, "{x}");
    }

    #[test]
    fn a_closing_end_concentrates_the_force_as_1_over_gap_squared() {
        // A yawed half magnet closing toward its outer end (3.9 mm at x = 1.5 m, 10.7 at x = 0),
        // on a curved rail (c from R = 400 m).
        let c = -1.0 / 400.0 / 2.0;
        let p = GapProfile::through_sensors(0.0080, 0.0120, 0.75, c);
        let (k, i, l) = (1.28e-3, 25.0, 1.5);
        let (f, x) = distributed_attraction(k, i, &p, 0.0, l, 1e9);
        let density = |x: f64| k / l * (i / p.at(x)).powi(2);
        let f_ref = simpson(density, 0.0, l);
        let x_ref = simpson(|x| x * density(x), 0.0, l) / f_ref;
        // Piecewise-linear gaps against the true quadratic: within 1 %.
        assert!((f / f_ref - 1.0).abs() < 0.01, "{f} vs {f_ref}");
        assert!((x - x_ref).abs() < 0.01, "{x} vs {x_ref}");
        // The concentration: far more than the lumped force at the half's centre gap.
        let lumped = k * (i / p.at(0.75)).powi(2);
        assert!(
            f > 1.2 * lumped && x > 0.75,
            "{f} vs lumped {lumped}, at {x}"
        );
        // The profile's ends lie 3 c L^2 / 16 from the sensors (L = 3 m) plus the slope.
        let sensors_mean = (p.at(0.75) + p.at(-0.75)) / 2.0;
        let ends_mean = (p.at(1.5) + p.at(-1.5)) / 2.0;
        assert!((ends_mean - sensors_mean - 3.0 * c * 9.0 / 16.0).abs() < 1e-15);
    }

    #[test]
    fn the_moment_series_meets_the_closed_form_where_they_hand_over() {
        let closed = |e: f64| ((1.0 + e).ln() + 1.0 / (1.0 + e) - 1.0) / (e * e);
        for e in [-0.199, -0.1, -0.01, 0.01, 0.1, 0.199] {
            let s = first_moment_factor(e);
            assert!(
                (s / closed(e) - 1.0).abs() < 6e-6,
                "e = {e}: {s} vs {}",
                closed(e)
            );
        }
        assert_eq!(first_moment_factor(0.0), 0.5);
    }

    #[test]
    fn saturation_caps_the_force_density() {
        let p = GapProfile {
            a: 0.0001,
            b: 0.0,
            c: 0.0,
        };
        let cap = 25.0 / 0.002;
        let (f, _) = distributed_attraction(1.28e-3, 25.0, &p, 0.0, 1.5, cap);
        assert!((f - 1.28e-3 * cap * cap).abs() < 1e-6, "{f}");
    }

    #[test]
    fn contact_pushes_only_inside_the_clearance() {
        assert_eq!(contact_n(0.001, 0.0, 0.0, 5e7, 1e4), 0.0);
        assert!((contact_n(-0.001, 0.0, 0.0, 5e7, 1e4) - 5e4).abs() < 1e-9);
        // closing (rate < 0) adds damping; opening fast never pulls
        assert!((contact_n(-0.001, -0.1, 0.0, 5e7, 1e4) - 5.1e4).abs() < 1e-9);
        assert_eq!(contact_n(-0.001, 10.0, 0.0, 5e7, 1e4), 0.0);
        assert!((contact_n(0.0005, 0.0, 0.001, 5e7, 0.0) - 2.5e4).abs() < 1e-9);
    }
}
