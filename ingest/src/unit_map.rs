//! The unit map (`data/can/units.toml`): which DBC message is which control unit, which
//! signal is its gap, current, … and which message carries the train speed.
//!
//! ```toml
//! [speed]
//! message = "TrainSpeed"
//! speed = { signal = "Speed", scale = 0.2777777777777778 }   # km/h to m/s
//! distance = { signal = "Odometer" }
//!
//! [unit_signals]          # the same signal names in every unit's message
//! gap_mm = { signal = "Gap" }
//! current_a = { signal = "Current" }
//! counter = { signal = "Counter" }
//!
//! [units]
//! t1-lf = "GCU_T1_LF"
//! ```

use crate::dbc::{Database, MessageLayout};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use toml::Spanned;

/// A unit map's faults are those of any input file, at its TOML line where known.
pub type UnitMapError = guidance_input::FileError;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SignalRefToml {
    signal: Spanned<String>,
    #[serde(default = "one")]
    scale: f64,
    #[serde(default)]
    offset: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpeedToml {
    message: Spanned<String>,
    speed: SignalRefToml,
    distance: Option<SignalRefToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct UnitSignalsToml {
    gap_mm: SignalRefToml,
    current_a: SignalRefToml,
    voltage_v: Option<SignalRefToml>,
    accel_mps2: Option<SignalRefToml>,
    status: Option<SignalRefToml>,
    counter: Option<SignalRefToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct UnitMapToml {
    speed: SpeedToml,
    unit_signals: UnitSignalsToml,
    units: BTreeMap<Spanned<String>, Spanned<String>>,
}

/// A signal of a message with the conversion to the run table's unit: `value * scale + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalRef {
    pub signal: u16,
    pub scale: f64,
    pub offset: f64,
}

impl SignalRef {
    pub fn convert(&self, v: f64) -> f64 {
        v * self.scale + self.offset
    }

    /// Run-table value back to the DBC's physical value (for encoding).
    pub fn invert(&self, v: f64) -> f64 {
        (v - self.offset) / self.scale
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct UnitChannel {
    pub unit: String,
    pub message: u16,
    pub gap_mm: SignalRef,
    pub current_a: SignalRef,
    pub voltage_v: Option<SignalRef>,
    pub accel_mps2: Option<SignalRef>,
    pub status: Option<SignalRef>,
    pub counter: Option<SignalRef>,
    /// Counter modulus (2^bits) when the unit has a rolling counter.
    pub counter_modulus: u64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SpeedChannel {
    pub message: u16,
    pub speed_mps: SignalRef,
    pub distance_m: Option<SignalRef>,
}

/// A unit map resolved against a DBC: every name is an index into the [`Database`].
#[derive(Clone, Debug, PartialEq)]
pub struct UnitMap {
    pub units: Vec<UnitChannel>,
    pub speed: SpeedChannel,
    /// Message index to unit index, for the hot path.
    by_message: Vec<Option<u16>>,
}

impl UnitMap {
    pub fn load(path: &Path, db: &Database) -> Result<Self, UnitMapError> {
        let p = path.display().to_string();
        let text = guidance_input::read_text(path)?;
        Self::parse(&text, &p, db)
    }

    pub fn parse(text: &str, path: &str, db: &Database) -> Result<Self, UnitMapError> {
        let at = |span: std::ops::Range<usize>, message: String| {
            UnitMapError::at_offset(path, text, span.start, message)
        };
        let raw: UnitMapToml = toml::from_str(text).map_err(|e| match e.span() {
            Some(span) => at(span, e.message().to_string()),
            None => UnitMapError::Invalid {
                path: path.to_string(),
                message: e.message().to_string(),
            },
        })?;

        let message =
            |name: &Spanned<String>, what: &str| -> Result<(u16, &MessageLayout), UnitMapError> {
                db.message_by_name(name.get_ref())
                    .map(|(i, m)| (i as u16, m))
                    .ok_or_else(|| {
                        at(
                            name.span(),
                            format!("{what}: message \"{}\" is not in the DBC", name.get_ref()),
                        )
                    })
            };
        let signal =
            |m: &MessageLayout, r: &SignalRefToml, what: &str| -> Result<SignalRef, UnitMapError> {
                let s = m.signal_index(r.signal.get_ref()).ok_or_else(|| {
                    at(
                        r.signal.span(),
                        format!(
                            "{what}: signal \"{}\" is not in message {}",
                            r.signal.get_ref(),
                            m.name
                        ),
                    )
                })?;
                if !(r.scale.is_finite() && r.scale != 0.0 && r.offset.is_finite()) {
                    return Err(at(
                        r.signal.span(),
                        format!("{what}: scale must be finite and non-zero, offset finite"),
                    ));
                }
                Ok(SignalRef {
                    signal: s as u16,
                    scale: r.scale,
                    offset: r.offset,
                })
            };

        let (sm, smsg) = message(&raw.speed.message, "speed")?;
        let speed = SpeedChannel {
            message: sm,
            speed_mps: signal(smsg, &raw.speed.speed, "speed")?,
            distance_m: raw
                .speed
                .distance
                .as_ref()
                .map(|d| signal(smsg, d, "distance"))
                .transpose()?,
        };

        let us = &raw.unit_signals;
        let mut units = Vec::new();
        let mut by_message = vec![None; db.messages.len()];
        if raw.units.is_empty() {
            return Err(UnitMapError::Invalid {
                path: path.to_string(),
                message: "[units] lists no control unit".into(),
            });
        }
        for (name, msg_name) in &raw.units {
            if !is_unit_name(name.get_ref()) {
                return Err(at(name.span(), format!("unit \"{}\" is not a control-unit name like t1-lf or j3-rb (POSITION-{{l|r}}{{f|b}})", name.get_ref())));
            }
            let what = format!("unit \"{}\"", name.get_ref());
            let (mi, m) = message(msg_name, &what)?;
            if let Some(other) = by_message[mi as usize] {
                let other: &UnitChannel = &units[other as usize];
                return Err(at(
                    msg_name.span(),
                    format!(
                        "{what}: message {} already belongs to unit {}",
                        m.name, other.unit
                    ),
                ));
            }
            let opt =
                |r: &Option<SignalRefToml>| r.as_ref().map(|r| signal(m, r, &what)).transpose();
            let counter = opt(&us.counter)?;
            let counter_modulus = counter
                .map(|c| 1u64 << m.signals[c.signal as usize].size.min(63))
                .unwrap_or(0);
            by_message[mi as usize] = Some(units.len() as u16);
            units.push(UnitChannel {
                unit: name.get_ref().clone(),
                message: mi,
                gap_mm: signal(m, &us.gap_mm, &what)?,
                current_a: signal(m, &us.current_a, &what)?,
                voltage_v: opt(&us.voltage_v)?,
                accel_mps2: opt(&us.accel_mps2)?,
                status: opt(&us.status)?,
                counter,
                counter_modulus,
            });
        }
        Ok(UnitMap {
            units,
            speed,
            by_message,
        })
    }

    #[inline]
    pub fn unit_of_message(&self, message: u16) -> Option<usize> {
        self.by_message
            .get(message as usize)
            .copied()
            .flatten()
            .map(|u| u as usize)
    }

    pub fn unit(&self, name: &str) -> Option<&UnitChannel> {
        self.units.iter().find(|u| u.unit == name)
    }
}

/// `POSITION-{l|r}{f|b}`, e.g. `t1-lf`, `j3-rb`.
pub fn is_unit_name(name: &str) -> bool {
    match name.split_once('-') {
        Some((pos, side)) => {
            !pos.is_empty()
                && pos
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit())
                && matches!(side, "lf" | "lb" | "rf" | "rb")
        }
        None => false,
    }
}
