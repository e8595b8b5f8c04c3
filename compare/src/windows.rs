//! Where each unit is on the line at each measured instant, and the event windows scores are
//! split into: each curved segment (entry transition, arc, exit transition) the unit passes.

use guidance_model::line::SegmentKind;
use guidance_model::{Line, Vehicle};
use serde::Serialize;

/// Each unit's sensor position behind the front frame (m, negative backwards).
pub fn unit_x_m(vehicle: &Vehicle) -> Vec<f64> {
    vehicle
        .units
        .iter()
        .map(|u| {
            let m = &vehicle.magnets[u.magnet];
            let frame = vehicle.bodies[m.body].frame;
            vehicle.frame_x_m[frame] + u.half.sign() * vehicle.params.magnet_length_m / 4.0
        })
        .collect()
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EventWindow {
    /// The segment's name in the line file (`T1`, `C`, `T2`).
    pub name: String,
    /// `transition` or `arc`.
    pub kind: String,
    pub s0_m: f64,
    pub s1_m: f64,
}

/// The line's curved segments, in order.
pub fn event_windows(line: &Line) -> Vec<EventWindow> {
    line.segments
        .iter()
        .filter(|s| s.kind != SegmentKind::Straight)
        .map(|s| EventWindow {
            name: s.name.clone(),
            kind: s.kind.to_string(),
            s0_m: s.s0,
            s1_m: s.s0 + s.length,
        })
        .collect()
}

/// True where the line is straight and level over `margin_m` either side of `s`: the model
/// predicts no lateral load there.
pub fn on_straight(line: &Line, s: f64, margin_m: f64) -> bool {
    line.segments.iter().any(|seg| {
        seg.kind == SegmentKind::Straight
            && seg.theta0 == 0.0
            && seg.theta1 == 0.0
            && s >= seg.s0 + margin_m
            && s <= seg.s0 + seg.length - margin_m
    }) || s < 0.0
        && line
            .segments
            .first()
            .is_some_and(|f| f.kind == SegmentKind::Straight)
}
