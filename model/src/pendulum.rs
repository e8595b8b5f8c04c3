//! Secondary suspension (paper eq. 29-34): a pendulum rod under vertical load `F_p` swings with
//! stiffness `F_p / sqrt(L_p^2 - |r12|^2)` along its deformation `r12`, in parallel with the
//! y-direction auxiliary spring `C_Ys` (positions 2, 3, 6, 7). Positions 1, 4, 5, 8 have a
//! limit spring instead, acting in y only beyond the clearance.

/// Largest swing the formula is evaluated at, as a fraction of the rod length; beyond it the
/// stiffness is held (the limit springs stop the carriage long before, at 90 mm of 350 mm).
pub const MAX_SWING: f64 = 0.95;

/// Pendulum swing stiffness (N/m), eq. 33's first term.
#[inline]
pub fn swing_stiffness(load_n: f64, length_m: f64, swing_m: f64) -> f64 {
    let s = swing_m.min(MAX_SWING * length_m);
    load_n / (length_m * length_m - s * s).sqrt()
}

/// Limit-spring force (N) along y for a lateral deformation: zero within the clearance.
#[inline]
pub fn limit_force_n(stiffness: f64, clearance_m: f64, lateral_m: f64) -> f64 {
    let excess = lateral_m.abs() - clearance_m;
    if excess > 0.0 {
        stiffness * excess * lateral_m.signum()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq33_and_limit_spring_by_hand() {
        // m_c g / 14 on a 0.35 m rod: 38000 * 9.81 / 14 / 0.35 = 76,077 N/m at rest
        let load = 38000.0 * 9.81 / 14.0;
        assert!((swing_stiffness(load, 0.35, 0.0) - load / 0.35).abs() < 1e-9);
        // at 0.1 m of swing: load / sqrt(0.1225 - 0.01)
        assert!((swing_stiffness(load, 0.35, 0.1) - load / 0.1125f64.sqrt()).abs() < 1e-9);
        // plus C_Ys in parallel (eq. 33) is the caller's sum; the stiffness grows with swing
        assert!(swing_stiffness(load, 0.35, 0.2) > swing_stiffness(load, 0.35, 0.1));
        assert_eq!(limit_force_n(2e6, 0.09, 0.089), 0.0);
        assert!((limit_force_n(2e6, 0.09, 0.095) - 2e6 * 0.005).abs() < 1e-9);
        assert!((limit_force_n(2e6, 0.09, -0.1) + 2e6 * 0.01).abs() < 1e-9);
    }
}
