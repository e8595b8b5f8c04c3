//! Guidance control unit (paper eq. 35): differential PI on the left/right gap difference, gap
//! rate and current feedback, chopper saturation.
//!
//! `u_l = u0 + k_p (d_l - d_r)/2 + k_i ∫(d_l - d_r)/2 dt + k_v d_l' + k_c (i_l - i0)`, and the
//! mirror for the right unit. `d` is the gap the unit's sensor reads (true gap + installation
//! offset): the controller regulates what it measures.

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerGains {
    pub kp: f64,
    pub ki: f64,
    pub kv: f64,
    pub kc: f64,
    pub i0: f64,
    pub u0: f64,
    pub u_max: f64,
}

/// Chopper voltage (saturated) and the integrator's rate.
///
/// Anti-windup by conditional integration: while the chopper is saturated (or the coil sits at
/// zero current and is driven down), the integrator does not grow further into saturation.
/// Without it a long saturation in a curve entry winds the integrator up and the magnet is
/// later driven into the rail.
#[inline]
pub fn voltage(
    g: &ControllerGains,
    gap_own_m: f64,
    gap_partner_m: f64,
    integral: f64,
    gap_rate_mps: f64,
    current_a: f64,
) -> (f64, f64) {
    let e = (gap_own_m - gap_partner_m) / 2.0;
    let u = g.u0 + g.kp * e + g.ki * integral + g.kv * gap_rate_mps + g.kc * (current_a - g.i0);
    let pushes_up = g.ki * e > 0.0;
    let wound = (u >= g.u_max && pushes_up)
        || ((u <= -g.u_max || current_a <= 0.0 && u < 0.0) && !pushes_up && e != 0.0);
    (u.clamp(-g.u_max, g.u_max), if wound { 0.0 } else { e })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq35_by_hand_and_saturation() {
        let g = ControllerGains {
            kp: 1.5e5,
            ki: 8e4,
            kv: 2e3,
            kc: -20.0,
            i0: 25.0,
            u0: 30.0,
            u_max: 440.0,
        };
        // left gap 1 mm wider than right: e = 0.5 mm -> 75 V more; rate 1 mm/s -> 2 V; 1 A over -> -20 V
        let (u, e) = voltage(&g, 0.0105, 0.0095, 1e-4, 1e-3, 26.0);
        assert!((e - 0.0005).abs() < 1e-15);
        assert!((u - (30.0 + 75.0 + 8.0 + 2.0 - 20.0)).abs() < 1e-9);
        assert_eq!(
            voltage(&g, 0.02, 0.0, 0.0, 0.0, 25.0),
            (440.0, 0.0),
            "saturated: no wind-up"
        );
        assert_eq!(voltage(&g, 0.0, 0.02, 0.0, 0.0, 25.0), (-440.0, 0.0));
        // saturated high but the error now pulls back down: integrate
        assert_eq!(voltage(&g, 0.0, 0.0002, 0.1, 0.0, 25.0).1, -0.0001);
    }
}
