//! A unit's measured gaps, offsets removed, placed on the line against the model's picture.

use crate::align::{pair, TimeMap};
use crate::run_data::RunData;

/// Offset-corrected measured gaps of one unit with the arc position and speed of each, spikes
/// (beyond 8 robust sigmas from the model) left out; and the residual RMSE.
pub(super) struct Corrected {
    pub(super) samples: Vec<(f64, f64, f64)>,
    pub(super) model_min: f64,
    pub(super) rmse: f64,
    pub(super) spikes: usize,
}

pub(super) fn corrected_unit(
    measured: &RunData,
    model: &RunData,
    unit: &str,
    offset_mm: f64,
    lag_s: f64,
    start_s: f64,
    x_unit: f64,
) -> Option<Corrected> {
    let mu = measured.units.get(unit)?;
    let su = model.units.get(unit)?;
    let map = TimeMap::new(measured, model, lag_s);
    let p = pair(&mu.gap_mm, &su.gap_mm, &map);
    if p.is_empty() {
        return None;
    }
    let r = p.residuals();
    let spike = crate::robust::spikes(&r, 1e-6);
    let mut samples = Vec::new();
    let (mut sse, mut n) = (0.0, 0usize);
    for k in 0..p.len() {
        if spike[k] {
            continue;
        }
        let Some(d) = map.distance_m(p.t_s[k]) else {
            continue;
        };
        let v = measured.speed_mps.at(p.t_s[k] - lag_s).unwrap_or(f64::NAN) * 3.6;
        samples.push((start_s + d + x_unit, p.measured[k] - offset_mm, v));
        sse += r[k] * r[k];
        n += 1;
    }
    let model_min = su.gap_mm.value.iter().fold(f64::INFINITY, |a, b| a.min(*b)) - offset_mm;
    Some(Corrected {
        samples,
        model_min,
        rmse: (sse / n.max(1) as f64).sqrt(),
        spikes: spike.iter().filter(|s| **s).count(),
    })
}
