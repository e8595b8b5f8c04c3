//! Gap-sensor installation offsets: a constant per sensor, reported in mm with its
//! uncertainty.
//!
//! The differential controller (eq. 35) balances the two *readings* of a left/right pair, so
//! the common part of a pair's offsets, c = (o_l + o_r) / 2, only shifts both readings: the
//! gap residuals show it directly and robustly (Huber). The difference d = o_l - o_r moves the
//! magnets sideways until the readings balance; the gap residuals cannot show it, only what
//! the sideways shift does to the currents of this and the neighbouring units through the
//! stiff primary suspension. `calibrate` fits d by re-simulating; where its uncertainty stays
//! large the report says the pair is not separated and gives the common part only.

use crate::align::{pair, TimeMap};
use crate::calibrate::PairOffsets;
use crate::robust::{huber_location, Estimate};
use crate::run_data::RunData;
use serde::Serialize;

/// A pair whose difference is known to worse than this (mm, 1 sigma) is not separated.
pub const SEPARABLE_SIGMA_MM: f64 = 0.05;

#[derive(Clone, Debug, Serialize)]
pub struct SensorOffset {
    pub unit: String,
    pub partner: String,
    pub offset_mm: f64,
    pub sigma_mm: f64,
    /// The pair's common part (o_l + o_r) / 2 and difference o_l - o_r (mm).
    pub pair_common_mm: f64,
    pub pair_difference_mm: f64,
    pub pair_difference_sigma_mm: f64,
    /// Whether left and right are separated; if not, only `pair_common_mm` is known.
    pub separated: bool,
}

/// Robust mean gap residual (measured - simulated) of one unit.
pub fn gap_residual(
    measured: &RunData,
    simulated: &RunData,
    map: &TimeMap,
    unit: &str,
) -> Option<Estimate> {
    let (m, s) = (measured.units.get(unit)?, simulated.units.get(unit)?);
    let p = pair(&m.gap_mm, &s.gap_mm, map);
    let r = p.residuals();
    huber_location(&r)
}

/// Per-sensor offsets from the fitted pairs.
/// Units not in `present` (missing from a run) are fitted but not reported.
pub fn from_pairs(pairs: &[PairOffsets], present: &[String]) -> Vec<SensorOffset> {
    let mut out = Vec::new();
    for p in pairs {
        let separated = p.difference_sigma_mm <= SEPARABLE_SIGMA_MM;
        for (unit, partner, sign, sigma) in [
            (&p.left, &p.right, 1.0, p.left_sigma_mm),
            (&p.right, &p.left, -1.0, p.right_sigma_mm),
        ] {
            if !present.contains(unit) {
                continue;
            }
            out.push(SensorOffset {
                unit: unit.clone(),
                partner: partner.clone(),
                offset_mm: if separated {
                    p.common_mm + sign * p.difference_mm / 2.0
                } else {
                    p.common_mm
                },
                sigma_mm: if separated { sigma } else { p.common_sigma_mm },
                pair_common_mm: p.common_mm,
                pair_difference_mm: p.difference_mm,
                pair_difference_sigma_mm: p.difference_sigma_mm,
                separated,
            });
        }
    }
    out.sort_by(|a, b| a.unit.cmp(&b.unit));
    out
}
