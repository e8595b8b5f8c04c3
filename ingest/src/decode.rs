//! Frames to signal values through a [`Database`], and the reason when a frame does not decode.

use crate::dbc::{Database, MuxRole, Padded};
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
        let page = match msg.multiplexor {
            Some(m) => {
                let p = msg.signals[m].raw_bits_padded(&data);
                if !msg.signals.iter().any(|s| s.mux == MuxRole::Page(p)) {
                    return Err(Undecoded::BadMuxPage);
                }
                Some(p)
            }
            None => None,
        };
        for (si, s) in msg.signals.iter().enumerate() {
            if let MuxRole::Page(p) = s.mux {
                if Some(p) != page {
                    continue;
                }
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
