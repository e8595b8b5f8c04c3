//! Half-magnet physics: attraction `F = k (i / delta)^2` and the coil `u = R i + d(L i)/dt`
//! with `L = 2 k / delta` (paper II, IV; DESIGN physics).

/// Below this gap the formulas are held at it: the magnet face is on the rail (contact is a
/// separate stiff spring), and `1/delta` must not blow up.
pub const MIN_GAP_M: f64 = 1e-3;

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

/// Contact spring when the gap closes: the face rubs the rail (N, pushing away from it).
pub const CONTACT_STIFFNESS_N_PER_M: f64 = 5.0e7;

#[inline]
pub fn contact_n(gap_m: f64) -> f64 {
    if gap_m < 0.0 {
        -gap_m * CONTACT_STIFFNESS_N_PER_M
    } else {
        0.0
    }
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
}
