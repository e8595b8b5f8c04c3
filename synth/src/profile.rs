//! Speed profiles like the paper's fig. 20: standstill in static guidance, traction, the curve,
//! braking; as a TOML of phases or a CSV of `t_s,speed_kmh`.

use guidance_model::SpeedProfile;
use serde::Deserialize;
use std::path::Path;

/// A profile's faults are those of any input file, at its CSV line where known.
pub type ProfileError = guidance_input::FileError;

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum Phase {
    /// Standing still (static guidance).
    Hold { duration_s: f64 },
    /// Constant acceleration (or deceleration) to a speed.
    Ramp { to_kmh: f64, accel_mps2: f64 },
    /// Constant speed.
    Cruise { duration_s: f64 },
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileToml {
    phases: Vec<Phase>,
}

/// `(t_s, speed_mps)` breakpoints of a piecewise-linear profile.
pub fn samples_from_phases(phases: &[Phase]) -> Result<Vec<(f64, f64)>, String> {
    let (mut t, mut v) = (0.0f64, 0.0f64);
    let mut out = vec![(0.0, 0.0)];
    for (i, p) in phases.iter().enumerate() {
        match *p {
            Phase::Hold { duration_s } | Phase::Cruise { duration_s } => {
                if !(duration_s > 0.0) {
                    return Err(format!("phase {}: duration_s must be positive", i + 1));
                }
                if matches!(p, Phase::Hold { .. }) && v != 0.0 {
                    return Err(format!(
                        "phase {}: hold needs the train stopped; ramp to 0 first",
                        i + 1
                    ));
                }
                t += duration_s;
            }
            Phase::Ramp { to_kmh, accel_mps2 } => {
                let to = to_kmh / 3.6;
                if !(to >= 0.0 && accel_mps2 > 0.0) {
                    return Err(format!(
                        "phase {}: ramp needs to_kmh >= 0 and accel_mps2 > 0",
                        i + 1
                    ));
                }
                t += (to - v).abs() / accel_mps2;
                v = to;
            }
        }
        out.push((t, v));
    }
    Ok(out)
}

pub fn load(path: &Path) -> Result<Vec<(f64, f64)>, ProfileError> {
    let p = path.display().to_string();
    let text = guidance_input::read_text(path)?;
    if path.extension().is_some_and(|e| e == "csv") {
        let mut out = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let l = line.trim();
            if l.is_empty()
                || l.starts_with('#')
                || (i == 0 && l.chars().next().is_some_and(|c| c.is_alphabetic()))
            {
                continue;
            }
            let bad = |m: &str| ProfileError::At {
                path: p.clone(),
                line: i + 1,
                message: m.into(),
            };
            let (a, b) = l
                .split_once(',')
                .ok_or_else(|| bad("expected `t_s,speed_kmh`"))?;
            let t: f64 = a.trim().parse().map_err(|_| bad("t_s is not a number"))?;
            let v: f64 = b
                .trim()
                .parse()
                .map_err(|_| bad("speed_kmh is not a number"))?;
            out.push((t, v / 3.6));
        }
        return Ok(out);
    }
    let file: ProfileToml = guidance_input::parse_toml(&text, &p)?;
    samples_from_phases(&file.phases).map_err(|message| ProfileError::Invalid { path: p, message })
}

pub fn profile(samples: &[(f64, f64)]) -> Result<SpeedProfile, String> {
    SpeedProfile::from_samples(samples, f64::INFINITY).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_by_hand() {
        let s = samples_from_phases(&[
            Phase::Hold { duration_s: 10.0 },
            Phase::Ramp {
                to_kmh: 36.0,
                accel_mps2: 0.5,
            },
            Phase::Cruise { duration_s: 5.0 },
            Phase::Ramp {
                to_kmh: 0.0,
                accel_mps2: 1.0,
            },
        ])
        .unwrap();
        assert_eq!(
            s,
            vec![
                (0.0, 0.0),
                (10.0, 0.0),
                (30.0, 10.0),
                (35.0, 10.0),
                (45.0, 0.0)
            ]
        );
        let p = profile(&s).unwrap();
        assert!((p.distance_total() - (100.0 + 50.0 + 50.0)).abs() < 1e-9);
        assert!(samples_from_phases(&[
            Phase::Ramp {
                to_kmh: 10.0,
                accel_mps2: 1.0
            },
            Phase::Hold { duration_s: 1.0 }
        ])
        .is_err());
    }
}
