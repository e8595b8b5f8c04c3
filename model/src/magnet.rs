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
    current_rate_held(k, r_ohm, u_v, current_a, gap_m, gap_rate_mps).0
}

/// [`current_rate`], and whether the coil is held at zero current: at or below it and driven
/// down, the rate is the pull-back's alone, not the coil equation's (a switch of the
/// right-hand side, which a solver's mode must name: the coil equation's Jacobian row no
/// longer holds there). Below zero and driven up it is the coil equation's plus the pull-back:
/// not held, the coil is leaving zero.
#[inline]
pub fn current_rate_held(
    k: f64,
    r_ohm: f64,
    u_v: f64,
    current_a: f64,
    gap_m: f64,
    gap_rate_mps: f64,
) -> (f64, bool) {
    let d = gap_m.max(MIN_GAP_M);
    let l = 2.0 * k / d;
    let i = current_a.max(0.0);
    let di = (u_v - r_ohm * i + 2.0 * k * i * gap_rate_mps / (d * d)) / l;
    // A step that overshoots below zero is pulled straight back (1 ms), never driven further.
    if current_a < 0.0 {
        (di.max(0.0) - current_a * 1e3, di < 0.0)
    } else if current_a == 0.0 && di < 0.0 {
        (0.0, true)
    } else {
        (di, false)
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

/// The half magnets of a vehicle laid out as arrays (struct of arrays), so
/// [`HalfMagnets::attract`] runs [`distributed_attraction`]'s arithmetic across all of them in
/// loops the compiler vectorises, instead of one half at a time. Sized once for a vehicle and
/// reused: no allocation or clearing per evaluation.
#[derive(Clone, Debug, Default)]
pub struct HalfMagnets {
    len: usize,
    current_a: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    x0: Vec<f64>,
    x1: Vec<f64>,
    /// Work space: per half its current (at least 0), piece length and saturation floor;
    /// per piece `j` of half `l`, at `j * len + l`, node gaps, their reciprocals and the
    /// piece's two integrals.
    i: Vec<f64>,
    h: Vec<f64>,
    floor: Vec<f64>,
    gap: Vec<f64>,
    inv: Vec<f64>,
    i0: Vec<f64>,
    i1: Vec<f64>,
    /// Each half's attraction (N) and the `x` where it acts, after [`HalfMagnets::attract`].
    pub force_n: Vec<f64>,
    pub x_at: Vec<f64>,
}

impl HalfMagnets {
    pub fn new(len: usize) -> Self {
        let v = |n: usize| vec![0.0; n * len];
        HalfMagnets {
            len,
            current_a: v(1),
            a: v(1),
            b: v(1),
            c: v(1),
            x0: v(1),
            x1: v(1),
            i: v(1),
            h: v(1),
            floor: v(1),
            gap: v(PIECES + 1),
            inv: v(PIECES + 1),
            i0: v(PIECES),
            i1: v(PIECES),
            force_n: v(1),
            x_at: v(1),
        }
    }

    /// Half `l` spans `x0..x1` of `profile` and carries `current_a`.
    #[inline(always)]
    pub fn set(&mut self, l: usize, current_a: f64, profile: &GapProfile, x0: f64, x1: f64) {
        self.current_a[l] = current_a;
        self.a[l] = profile.a;
        self.b[l] = profile.b;
        self.c[l] = profile.c;
        self.x0[l] = x0;
        self.x1[l] = x1;
    }

    /// Each half's attraction and where it acts, into `force_n` and `x_at`: the same numbers,
    /// bit for bit, as [`distributed_attraction`] half by half (the same operations in the
    /// same order, lane by lane).
    pub fn attract(&mut self, k: f64, i_over_gap_max: f64) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.attract_avx2(k, i_over_gap_max) };
        }
        self.attract_portable(k, i_over_gap_max)
    }

    /// Four lanes instead of two; no FMA, so the same bits as the portable build.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn attract_avx2(&mut self, k: f64, i_over_gap_max: f64) {
        self.attract_portable(k, i_over_gap_max)
    }

    #[inline(always)]
    fn attract_portable(&mut self, k: f64, i_over_gap_max: f64) {
        let n = self.len;
        let (cur, a, b, c) = (
            &self.current_a[..n],
            &self.a[..n],
            &self.b[..n],
            &self.c[..n],
        );
        let (x0, x1) = (&self.x0[..n], &self.x1[..n]);
        let (ip, hp, floor) = (&mut self.i[..n], &mut self.h[..n], &mut self.floor[..n]);
        for l in 0..n {
            ip[l] = cur[l].max(0.0);
            hp[l] = (x1[l] - x0[l]) / PIECES as f64;
            floor[l] = ip[l] / i_over_gap_max;
        }
        let (gap, inv) = (
            &mut self.gap[..(PIECES + 1) * n],
            &mut self.inv[..(PIECES + 1) * n],
        );
        let (i0, i1) = (&mut self.i0[..PIECES * n], &mut self.i1[..PIECES * n]);
        for j in 0..=PIECES {
            let (g, r) = (&mut gap[j * n..][..n], &mut inv[j * n..][..n]);
            for l in 0..n {
                let x = x0[l] + j as f64 * hp[l];
                g[l] = (a[l] + x * (b[l] + x * c[l])).max(floor[l]);
                r[l] = 1.0 / g[l];
            }
        }
        let mut far = false;
        for j in 0..PIECES {
            let (r0, r1, g1) = (
                &inv[j * n..][..n],
                &inv[(j + 1) * n..][..n],
                &gap[(j + 1) * n..][..n],
            );
            let (p0, p1) = (&mut i0[j * n..][..n], &mut i1[j * n..][..n]);
            for l in 0..n {
                let h = hp[l];
                p0[l] = h * r0[l] * r1[l];
                let e = g1[l] * r0[l] - 1.0;
                far |= !(e.abs() < 0.2);
                p1[l] = h * h * r0[l] * r0[l] * moment_series(e);
            }
        }
        // The rare piece whose gap changes by 20 % or more (a closing end): the closed form.
        if far {
            for j in 0..PIECES {
                for l in 0..n {
                    let e = gap[(j + 1) * n + l] * inv[j * n + l] - 1.0;
                    if !(e.abs() < 0.2) && cur[l] > 0.0 && x1[l] > x0[l] {
                        let (h, r0) = ((x1[l] - x0[l]) / PIECES as f64, inv[j * n + l]);
                        i1[j * n + l] = h * h * r0 * r0 * first_moment_factor(e);
                    }
                }
            }
        }
        for l in 0..n {
            let (h, i) = (hp[l], ip[l]);
            let (mut sum0, mut sum1) = (0.0, 0.0);
            for j in 0..PIECES {
                let xa = x0[l] + j as f64 * h;
                sum0 += i0[j * n + l];
                sum1 += xa * i0[j * n + l] + i1[j * n + l];
            }
            let len = x1[l] - x0[l];
            if i == 0.0 || len <= 0.0 {
                self.force_n[l] = 0.0;
                self.x_at[l] = (x0[l] + x1[l]) / 2.0;
            } else {
                self.force_n[l] = k / len * i * i * sum0;
                self.x_at[l] = sum1 / sum0;
            }
        }
    }
}

/// `(ln(1+e) + 1/(1+e) - 1) / e^2`, by its series near `e = 0` (where the closed form cancels,
/// and which spares a logarithm on every piece: on a 400 m arc the end pieces' gaps differ by
/// about 12 %).
#[inline]
fn first_moment_factor(e: f64) -> f64 {
    if e.abs() < 0.2 {
        moment_series(e)
    } else {
        ((1.0 + e).ln() + 1.0 / (1.0 + e) - 1.0) / (e * e)
    }
}

/// [`first_moment_factor`] for `|e| < 0.2`: the sum over n >= 2 of (-1)^n (n-1)/n e^(n-2), to
/// e^7 (error below 6e-6 relative). Branch-free, so a loop over half magnets vectorises.
#[inline]
fn moment_series(e: f64) -> f64 {
    0.5 + e
        * (-2.0 / 3.0
            + e * (0.75
                + e * (-0.8 + e * (5.0 / 6.0 + e * (-6.0 / 7.0 + e * (0.875 + e * (-8.0 / 9.0)))))))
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

    /// Held where the rate is the pull-back's alone or zero by the clamp: at or below zero
    /// while driven down. Driven up from below zero, the coil equation plus the pull-back; from
    /// zero or above it, the coil equation.
    #[test]
    fn a_coil_is_held_at_or_below_zero_while_driven_down() {
        let (k, r, gap) = (1.28e-3, 1.2, 0.010);
        let held = |u: f64, i: f64| current_rate_held(k, r, u, i, gap, 0.0);
        assert_eq!(held(-100.0, 0.0), (0.0, true));
        assert_eq!(held(100.0, -0.01).1, false);
        // -0.01 A pulled back at 10 A/s, plus the coil equation at i = 0: 100 V / 0.256 H.
        assert!((held(100.0, -0.01).0 - (10.0 + 100.0 / 0.256)).abs() < 1e-9);
        assert_eq!(held(-100.0, -0.01), (10.0, true));
        let (up, up_held) = held(100.0, 0.0);
        assert!(!up_held && (up - 100.0 / 0.256).abs() < 1e-9);
        // Above zero the coil equation, driven down or not: (-100 - 1.2 x 0.5) / 0.256.
        let (down, down_held) = held(-100.0, 0.5);
        assert!(!down_held && (down - (-100.6 / 0.256)).abs() < 1e-9);
        assert_eq!(held(0.0, 0.0), (0.0, false));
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

    /// The batch over half magnets gives what the function gives half by half, bit for bit,
    /// through either build (AVX2 where the CPU has it, and the portable one): uniform gaps,
    /// closing and opening ends (pieces past the series' 20 %), saturation, a coil at zero
    /// current and one driven below zero.
    #[test]
    fn the_half_magnet_batch_gives_each_halfs_own_bits() {
        let c = -1.0 / 400.0 / 2.0;
        let cases = [
            (25.0, GapProfile::through_sensors(0.010, 0.010, 0.775, 0.0)),
            (25.0, GapProfile::through_sensors(0.0080, 0.0120, 0.775, c)),
            (31.0, GapProfile::through_sensors(0.0120, 0.0035, 0.775, -c)),
            (18.0, GapProfile::through_sensors(0.0101, 0.0099, 0.775, c)),
            (
                25.0,
                GapProfile::through_sensors(0.0015, 0.0002, 0.775, 0.0),
            ),
            (0.0, GapProfile::through_sensors(0.010, 0.009, 0.775, c)),
            (-0.3, GapProfile::through_sensors(0.010, 0.009, 0.775, c)),
        ];
        let (k, cap) = (1.28e-3, 25.0 / 0.002);
        let mut batch = HalfMagnets::new(2 * cases.len());
        for (m, (i, p)) in cases.iter().enumerate() {
            batch.set(2 * m, *i, p, 0.0, 1.55);
            batch.set(2 * m + 1, *i, p, -1.55, 0.0);
        }
        let mut portable = batch.clone();
        batch.attract(k, cap);
        portable.attract_portable(k, cap);
        for (m, (i, p)) in cases.iter().enumerate() {
            for (h, (x0, x1)) in [(0.0, 1.55), (-1.55, 0.0)].into_iter().enumerate() {
                let (f, x) = distributed_attraction(k, *i, p, x0, x1, cap);
                let l = 2 * m + h;
                for b in [&batch, &portable] {
                    assert_eq!(
                        (b.force_n[l].to_bits(), b.x_at[l].to_bits()),
                        (f.to_bits(), x.to_bits()),
                        "case {m} half {h}: {} {} vs {f} {x}",
                        b.force_n[l],
                        b.x_at[l]
                    );
                }
            }
        }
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
