//! Frames to signal values through a [`Database`], and the reason when a frame does not decode.

use crate::dbc::{Database, Padded, Presence};
use crate::frame::CanFrame;

/// Why a well-formed frame produced no signals.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Undecoded {
    UnknownId,
    TooShort,
    BadMuxPage,
    Remote,
    ErrorFrame,
}

impl Undecoded {
    pub const ALL: [Undecoded; 5] = [
        Undecoded::UnknownId,
        Undecoded::TooShort,
        Undecoded::BadMuxPage,
        Undecoded::Remote,
        Undecoded::ErrorFrame,
    ];

    pub fn code(self) -> &'static str {
        match self {
            Undecoded::UnknownId => "unknown_id",
            Undecoded::TooShort => "too_short_for_message",
            Undecoded::BadMuxPage => "bad_mux_page",
            Undecoded::Remote => "remote_frame",
            Undecoded::ErrorFrame => "error_frame",
        }
    }
}

/// One decoded signal of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalValue {
    /// Index of the message in the database.
    pub message: u16,
    /// Index of the signal within its message.
    pub signal: u16,
    pub value: f64,
    /// Integer raw value (for value-table labels); `None` for float signals.
    pub raw: Option<i64>,
}

/// Whether a signal is in the frame, given its selectors' presence and raw values.
fn carried(p: &Presence, present: &[bool; 256], raw: &[u64; 256]) -> bool {
    match p {
        Presence::Always => true,
        Presence::When { selector, .. } => {
            *selector < 256 && present[*selector] && p.selects(raw[*selector])
        }
    }
}

impl Database {
    /// Appends the frame's signals to `out`; the multiplexor's page selects which `mN` signals.
    pub fn decode(&self, frame: &CanFrame, out: &mut Vec<SignalValue>) -> Result<(), Undecoded> {
        if frame.error {
            return Err(Undecoded::ErrorFrame);
        }
        if frame.remote {
            return Err(Undecoded::Remote);
        }
        let mi = self
            .lookup(frame.id, frame.extended)
            .ok_or(Undecoded::UnknownId)?;
        let msg = &self.messages[mi];
        let data = frame.payload();
        if data.len() < msg.size {
            return Err(Undecoded::TooShort);
        }
        let data = Padded::new(data);
        // Which signals the frame carries: a selector's pages open once it is itself present.
        // A present multiplexor whose value opens none of its pages makes the frame
        // undecodable, as cantools raises "expected multiplexer id …".
        let mut present = [true; 256];
        let n = msg.signals.len().min(256);
        let multiplexed = !msg.selectors.is_empty();
        if multiplexed {
            let mut raw = [0u64; 256];
            for &sel in &msg.selectors {
                raw[sel] = msg.signals[sel].raw_bits_padded(&data);
            }
            // Selectors are ordered parent first, so one pass settles their presence.
            for &sel in &msg.selectors {
                present[sel] = self::carried(&msg.signals[sel].presence, &present, &raw);
            }
            for (i, s) in msg.signals.iter().enumerate().take(n) {
                present[i] = carried(&s.presence, &present, &raw);
            }
            // cantools counts a multiplexor's value-table entries as pages too (a page that
            // carries no signal), so those values decode.
            for &sel in &msg.selectors {
                let labels = &msg.signals[sel].labels;
                let has_pages = !labels.is_empty()
                    || msg.signals.iter().any(|s| {
                        matches!(&s.presence, Presence::When { selector, .. } if *selector == sel)
                    });
                let opens = labels.iter().any(|l| l.0 as u64 == raw[sel])
                    || msg.signals.iter().any(|s| {
                        matches!(&s.presence, Presence::When { selector, .. } if *selector == sel)
                            && s.presence.selects(raw[sel])
                    });
                if present[sel] && has_pages && !opens {
                    return Err(Undecoded::BadMuxPage);
                }
            }
        }
        for (si, s) in msg.signals.iter().enumerate() {
            if multiplexed && !present[si] {
                continue;
            }
            let (value, raw) = s.value_of(s.raw_bits_padded(&data));
            out.push(SignalValue {
                message: mi as u16,
                signal: si as u16,
                value,
                raw,
            });
        }
        Ok(())
    }
}
