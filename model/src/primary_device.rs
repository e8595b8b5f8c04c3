//! Primary guidance suspension device (paper eq. 27-28): a rigid rod between two rubber ball
//! joints, one on the magnet end and one on the bogie.
//!
//! `F_g = C_y Δr_y` on the magnet (and `-F_g` on the bogie) for the radial deformation; the two
//! ball joints in series carry the relative yaw, `M_g = C_w1 γ_g = C_w2 γ_b` with
//! `γ_g + γ_b = φ_bogie - φ_magnet`, so `M_g = C_w1 C_w2 / (C_w1 + C_w2) (φ_b - φ_g)`.
//! Simplification: the rod's own yaw is free (massless, it settles where the joint torques
//! balance), so the axial couple `F_a = (M_g + M_b) / l_0` of eq. 28 vanishes.

/// Lateral force on the magnet (N) from the radial deformation `bogie point - magnet point`
/// along the magnet's lateral axis, plus rubber damping on its rate.
#[inline]
pub fn radial_force_n(cy: f64, damping: f64, deformation_m: f64, rate_mps: f64) -> f64 {
    cy * deformation_m + damping * rate_mps
}

/// Series stiffness of the two ball joints (N m/rad).
#[inline]
pub fn torsion_stiffness(cw1: f64, cw2: f64) -> f64 {
    cw1 * cw2 / (cw1 + cw2)
}

/// Yaw torque on the magnet (N m) for absolute yaws of bogie and magnet.
#[inline]
pub fn torsion_nm(cw1: f64, cw2: f64, yaw_bogie: f64, yaw_magnet: f64) -> f64 {
    torsion_stiffness(cw1, cw2) * (yaw_bogie - yaw_magnet)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq28_by_hand() {
        // 1 mm at 16.2 kN/mm is 16.2 kN; the bogie gets the opposite (applied by the caller)
        assert!((radial_force_n(16.2e6, 0.0, 1e-3, 0.0) - 16_200.0).abs() < 1e-9);
        let deg = std::f64::consts::PI / 180.0;
        let (cw1, cw2) = (20.0 / deg, 53.4 / deg);
        // series joints: 1 deg of relative yaw -> 20*53.4/73.4 = 14.55 N m, split so that
        // gamma_g / gamma_b = C_w2 / C_w1
        let m = torsion_nm(cw1, cw2, deg, 0.0);
        assert!((m - 20.0 * 53.4 / 73.4).abs() < 1e-9);
        let (gamma_g, gamma_b) = (m / cw1, m / cw2);
        assert!((gamma_g + gamma_b - deg).abs() < 1e-15);
    }
}
