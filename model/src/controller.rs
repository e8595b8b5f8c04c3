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

/// What one unit's controller commands at an instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Chopper voltage, saturated to `|u| <= u_max`.
    pub voltage_v: f64,
    /// The voltage the control law asked for, before the saturation.
    pub demand_v: f64,
    /// The differential gap error `(d_own - d_partner) / 2` the integrator integrates.
    pub error_m: f64,
    /// Integrating now would wind further into saturation.
    pub winds_up: bool,
}

impl Command {
    /// The integrator's rate for a unit of a pair: the left and right integrators of a pair
    /// integrate opposite errors, so their sum is a mode no feedback sees (a zero eigenvalue);
    /// both are held together whenever either winds up, or a saturation episode would leave
    /// that sum, and the pair's current sum, offset for ever.
    #[inline]
    pub fn integrator_rate(&self, partner: &Command) -> f64 {
        if self.winds_up || partner.winds_up {
            0.0
        } else {
            self.error_m
        }
    }
}

/// Chopper voltage (saturated) and whether integrating would wind up.
///
/// Anti-windup by conditional integration: while the chopper is saturated (or the coil sits at
/// zero current and is driven down), the integrator does not grow further into saturation.
/// Without it a long saturation in a curve entry winds the integrator up and the magnet is
/// later driven into the rail.
#[inline]
pub fn command(
    g: &ControllerGains,
    gap_own_m: f64,
    gap_partner_m: f64,
    integral: f64,
    gap_rate_mps: f64,
    current_a: f64,
) -> Command {
    let e = (gap_own_m - gap_partner_m) / 2.0;
    let u = g.u0 + g.kp * e + g.ki * integral + g.kv * gap_rate_mps + g.kc * (current_a - g.i0);
    let pushes_up = g.ki * e > 0.0;
    let winds_up = (u >= g.u_max && pushes_up)
        || ((u <= -g.u_max || current_a <= 0.0 && u < 0.0) && !pushes_up && e != 0.0);
    Command {
        voltage_v: u.clamp(-g.u_max, g.u_max),
        demand_v: u,
        error_m: e,
        winds_up,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The TR08 file's gains (u0 = i0 R with R = 1.2 Ohm).
    const GAINS: ControllerGains = ControllerGains {
        kp: 1.5e5,
        ki: 8e4,
        kv: 2e3,
        kc: -20.0,
        i0: 25.0,
        u0: 30.0,
        u_max: 440.0,
    };

    #[test]
    fn eq35_by_hand_and_saturation() {
        let g = GAINS;
        // left gap 1 mm wider than right: e = 0.5 mm -> 75 V more; rate 1 mm/s -> 2 V; 1 A over -> -20 V
        let c = command(&g, 0.0105, 0.0095, 1e-4, 1e-3, 26.0);
        assert!((c.error_m - 0.0005).abs() < 1e-15);
        assert!((c.voltage_v - (30.0 + 75.0 + 8.0 + 2.0 - 20.0)).abs() < 1e-9);
        assert!(!c.winds_up);
        let high = command(&g, 0.02, 0.0, 0.0, 0.0, 25.0);
        assert_eq!(
            (high.voltage_v, high.winds_up),
            (440.0, true),
            "saturated: no wind-up"
        );
        let low = command(&g, 0.0, 0.02, 0.0, 0.0, 25.0);
        assert_eq!((low.voltage_v, low.winds_up), (-440.0, true));
        // saturated high but the error now pulls back down: integrate
        let back = command(&g, 0.0, 0.0002, 0.1, 0.0, 25.0);
        assert_eq!((back.error_m, back.winds_up), (-0.0001, false));
    }

    #[test]
    fn a_pair_holds_both_integrators_when_either_winds_up() {
        let g = GAINS;
        // The left saturates high; the right, driven the other way, does not saturate.
        let l = command(&g, 0.0110, 0.0090, 0.004, 0.0, 25.0);
        let r = command(&g, 0.0090, 0.0110, -0.004, 0.0, 10.0);
        assert!(l.winds_up && !r.winds_up, "{l:?} {r:?}");
        assert_eq!(l.integrator_rate(&r), 0.0);
        assert_eq!(r.integrator_rate(&l), 0.0, "the pair's sum stays put");
        let (l, r) = (
            command(&g, 0.0101, 0.0099, 0.0, 0.0, 25.0),
            command(&g, 0.0099, 0.0101, 0.0, 0.0, 25.0),
        );
        assert_eq!(l.integrator_rate(&r) + r.integrator_rate(&l), 0.0);
    }
}
