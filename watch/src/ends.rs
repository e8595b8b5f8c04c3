//! Each magnet's end gaps from its two sensors, placed as the model places them: the gap along
//! a straight magnet facing a rail of curvature kappa is `a + b x + c x^2` with
//! `c = pull kappa / 2` (`guidance_model::magnet::GapProfile`), through the front sensor at
//! `+L/4` and the back one at `-L/4`, evaluated at the ends `+-L/2`. The sensor gaps are the
//! readings with the calibration's installation offsets removed, as `risk` removes them.

use guidance_model::magnet::{GapProfile, END_NAMES};
use guidance_model::{Line, Vehicle};

/// One magnet as the end placement needs it.
#[derive(Clone, Debug)]
pub struct MagnetEnds {
    /// `t1-l`
    pub name: String,
    /// The vehicle's units of its front and back half.
    pub units: [usize; 2],
    /// Its frame's position behind the front frame (m).
    pub frame_x_m: f64,
    pub pull: f64,
}

pub struct EndGeometry {
    pub magnets: Vec<MagnetEnds>,
    /// Sensor and end positions along a magnet from its centre (m).
    sensor_x_m: f64,
    end_x_m: f64,
    /// The front frame's line position when the run's distance is 0 (m).
    start_s_m: f64,
    line: Line,
}

impl EndGeometry {
    pub fn new(vehicle: &Vehicle, line: &Line, start_s_m: f64) -> Self {
        let l = vehicle.params.magnet_length_m;
        EndGeometry {
            magnets: vehicle
                .magnets
                .iter()
                .map(|m| MagnetEnds {
                    name: m.name.clone(),
                    units: m.units,
                    frame_x_m: vehicle.frame_x_m[vehicle.bodies[m.body].frame],
                    pull: m.pull,
                })
                .collect(),
            sensor_x_m: l / 4.0,
            end_x_m: l / 2.0,
            start_s_m,
            line: line.clone(),
        }
    }

    /// `t1-l front`: the names the alerts and `risk` give an end (`k` 0 front, 1 back).
    pub fn end_name(&self, magnet: usize, k: usize) -> String {
        format!("{} {}", self.magnets[magnet].name, END_NAMES[k])
    }

    /// The magnet's frame on the line when the front frame has run `distance_m`.
    pub fn frame_s_m(&self, magnet: usize, distance_m: f64) -> f64 {
        self.start_s_m + distance_m + self.magnets[magnet].frame_x_m
    }

    /// Front and back end gaps (mm) of `magnet` from its sensors' true gaps (mm), with the
    /// front frame `distance_m` along the run.
    pub fn ends_mm(&self, magnet: usize, front_mm: f64, back_mm: f64, distance_m: f64) -> [f64; 2] {
        let m = &self.magnets[magnet];
        let kappa = self.line.at(self.frame_s_m(magnet, distance_m)).kappa;
        // In metres, as the model's profile is: its curvature term is per metre.
        let p = GapProfile::through_sensors(
            front_mm * 1e-3,
            back_mm * 1e-3,
            self.sensor_x_m,
            m.pull * kappa / 2.0,
        );
        [p.at(self.end_x_m) * 1e3, p.at(-self.end_x_m) * 1e3]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a straight the ends lie on the line through the sensors, half a sensor spacing
    /// beyond each; on the arc the chord adds 3 c L^2 / 16 to both (by hand, R = 400 m).
    #[test]
    fn ends_by_hand_on_the_straight_and_on_the_arc() {
        let v = Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml").unwrap();
        let line = Line::parse(
            include_str!("../../data/line/jiading-curve.toml"),
            "jiading-curve.toml",
        )
        .unwrap();
        let g = EndGeometry::new(&v, &line, v.default_start_s_m());
        let l = v.params.magnet_length_m;
        let m = 0;
        // distance 0: the whole vehicle on L1 (straight)
        let [f, b] = g.ends_mm(m, 9.0, 10.0, 0.0);
        assert!((f - 8.5).abs() < 1e-9 && (b - 10.5).abs() < 1e-9, "{f} {b}");
        // the arc C (280-580 m): kappa = 1/400 at the magnet's frame
        let d = 400.0 - g.frame_s_m(m, 0.0);
        let c = g.magnets[m].pull / 400.0 / 2.0;
        let chord_mm = 3.0 * c * l * l / 16.0 * 1e3;
        let [f, b] = g.ends_mm(m, 10.0, 10.0, d);
        assert!(
            (f - (10.0 + chord_mm)).abs() < 1e-6,
            "{f} vs {}",
            10.0 + chord_mm
        );
        assert!((b - f).abs() < 1e-12);
        assert_eq!(g.end_name(0, 0), format!("{} front", v.magnets[0].name));
    }
}
