//! Frames to signal values through a [`Database`], and the reason when a frame does not decode.

use crate::dbc::{Database, MessageLayout, Padded, PageTable, Presence};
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
fn carried(p: &Presence, present: &[bool], raw: &[u64]) -> bool {
    match p {
        Presence::Always => true,
        Presence::When { selector, .. } => {
            *selector < present.len() && present[*selector] && p.selects(raw[*selector])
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
        let len = (frame.len as usize).min(frame.data.len());
        self.decode_data(frame.id, frame.extended, &frame.data[..len], out)
    }

    /// As [`decode`](Self::decode), for a data frame (neither remote nor an error frame) by
    /// its id and payload, as a stored row has them.
    pub fn decode_data(
        &self,
        id: u32,
        extended: bool,
        payload: &[u8],
        out: &mut Vec<SignalValue>,
    ) -> Result<(), Undecoded> {
        let mi = self.message_for(id, extended, payload.len())?;
        // Every signal lies within the message's size, so within the frame's payload.
        self.decode_message(mi, &Padded::new(payload).0, out)
    }

    /// The signals of a frame of message `mi` (its payload as long as the message), appended
    /// to `out`; `data` holds at least [`PADDED_LEN`](crate::dbc::PADDED_LEN) bytes from the
    /// payload's start.
    pub fn decode_message(
        &self,
        mi: usize,
        data: &[u8],
        out: &mut Vec<SignalValue>,
    ) -> Result<(), Undecoded> {
        let msg = &self.messages[mi];
        out.reserve(msg.signals.len());
        let mut emit = |si: usize, value, raw| {
            out.push(SignalValue {
                message: mi as u16,
                signal: si as u16,
                value,
                raw,
            })
        };
        if msg.selectors.is_empty() {
            for (si, s) in msg.signals.iter().enumerate() {
                let (value, raw) = s.value_of(s.raw_bits_from(data));
                emit(si, value, raw);
            }
            return Ok(());
        }
        self.decode_multiplexed(mi, data, emit)
    }

    /// The message a data frame of this id and payload length decodes as.
    #[inline]
    pub fn message_for(
        &self,
        id: u32,
        extended: bool,
        payload_len: usize,
    ) -> Result<usize, Undecoded> {
        let mi = self.lookup(id, extended).ok_or(Undecoded::UnknownId)?;
        if payload_len < self.messages[mi].size {
            return Err(Undecoded::TooShort);
        }
        Ok(mi)
    }

    /// The signals a frame of the multiplexed message `mi` carries, each to
    /// `emit(signal, value, raw)` in signal order; `data` holds at least
    /// [`PADDED_LEN`](crate::dbc::PADDED_LEN) bytes from the payload's start, and the payload
    /// is as long as the message.
    pub fn decode_multiplexed(
        &self,
        mi: usize,
        data: &[u8],
        mut emit: impl FnMut(usize, f64, Option<i64>),
    ) -> Result<(), Undecoded> {
        // Work space for the selectors' presence and raw values, on the stack: small for the
        // usual message (set up for every frame), 256 (the most a multiplexed message may
        // have) otherwise.
        let msg = &self.messages[mi];
        if let Some(t) = &msg.pages {
            let v = msg.signals[t.selector].raw_bits_from(data) as usize;
            let mut carried = t.carried[v].ok_or(Undecoded::BadMuxPage)?;
            while carried != 0 {
                let si = carried.trailing_zeros() as usize;
                carried &= carried - 1;
                let s = &msg.signals[si];
                let (value, raw) = s.value_of(s.raw_bits_from(data));
                emit(si, value, raw);
            }
            return Ok(());
        }
        if msg.signals.len() <= 8 {
            decode_multiplexed::<8>(msg, data, emit)
        } else if msg.signals.len() <= 32 {
            decode_multiplexed::<32>(msg, data, emit)
        } else {
            decode_multiplexed::<256>(msg, data, emit)
        }
    }
}

/// The signals of a multiplexed message the frame carries.
fn decode_multiplexed<const N: usize>(
    msg: &MessageLayout,
    data: &[u8],
    mut emit: impl FnMut(usize, f64, Option<i64>),
) -> Result<(), Undecoded> {
    let n = msg.signals.len().min(N);
    let mut raw = [0u64; N];
    for &sel in &msg.selectors {
        raw[sel] = msg.signals[sel].raw_bits_from(data);
    }
    let present = carried_signals::<N>(msg, &raw[..n])?;
    for (si, s) in msg.signals.iter().enumerate().take(n) {
        if !present[si] {
            continue;
        }
        let (value, raw) = s.value_of(s.raw_bits_from(data));
        emit(si, value, raw);
    }
    Ok(())
}

/// The [`PageTable`] of a message it suits: the general rule ([`carried_signals`]) for each
/// raw value of its one selector.
pub(crate) fn page_table(msg: &MessageLayout) -> Option<PageTable> {
    let [sel] = msg.selectors[..] else {
        return None;
    };
    let selector = &msg.signals[sel];
    if msg.signals.len() > 64 || selector.size > 8 || selector.presence != Presence::Always {
        return None;
    }
    let carried = (0..1u64 << selector.size)
        .map(|v| {
            let mut raw = [0u64; 64];
            raw[sel] = v;
            let present = carried_signals::<64>(msg, &raw[..msg.signals.len()]).ok()?;
            Some((0..msg.signals.len()).fold(0u64, |m, i| m | u64::from(present[i]) << i))
        })
        .collect();
    Some(PageTable {
        selector: sel,
        carried,
    })
}

/// Which of the first `raw.len()` signals a frame carries, given its selectors' raw values
/// (`raw`, indexed by signal, other entries unused): a selector's pages open once it is
/// itself present. A present multiplexor whose value opens none of its pages makes the
/// frame undecodable, as cantools raises "expected multiplexer id …".
fn carried_signals<const N: usize>(
    msg: &MessageLayout,
    raw: &[u64],
) -> Result<[bool; N], Undecoded> {
    let n = raw.len();
    let mut all = [true; N];
    let present = &mut all[..n];
    // Selectors are ordered parent first, so one pass settles their presence.
    for &sel in &msg.selectors {
        present[sel] = carried(&msg.signals[sel].presence, present, raw);
    }
    for (i, s) in msg.signals.iter().enumerate().take(n) {
        present[i] = carried(&s.presence, present, raw);
    }
    // cantools counts a multiplexor's value-table entries as pages too (a page that
    // carries no signal), so those values decode.
    for (k, &sel) in msg.selectors.iter().enumerate() {
        if !present[sel] || !msg.selector_has_pages[k] {
            continue;
        }
        let opens = msg.signals[sel]
            .labels
            .iter()
            .any(|l| l.0 as u64 == raw[sel])
            || msg.signals.iter().any(|s| {
                matches!(&s.presence, Presence::When { selector, .. } if *selector == sel)
                    && s.presence.selects(raw[sel])
            });
        if !opens {
            return Err(Undecoded::BadMuxPage);
        }
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbc::PADDED_LEN;

    /// Every multiplexed message of the DBCs here that has a page table: for each raw value
    /// of its selector, in payloads random around it, the table gives what the general rule
    /// gives (the signals, their values, or the frame undecodable).
    #[test]
    fn a_page_table_decodes_as_the_general_rule() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        let mut paths: Vec<_> = std::fs::read_dir(dir.join("cantools_corpus"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "dbc"))
            .collect();
        paths.push(dir.join("peers/peer.dbc"));
        paths.push(dir.join("paged_mux_labels.dbc"));
        paths.sort();
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let (mut tables, mut undecodable, mut values) = (0, 0, 0);
        for path in &paths {
            let Ok(db) = Database::parse_bytes(std::fs::read(path).unwrap(), "t.dbc") else {
                continue;
            };
            for (mi, msg) in db.messages.iter().enumerate() {
                let Some(t) = &msg.pages else { continue };
                tables += 1;
                let sel = &msg.signals[t.selector];
                for v in 0..1u64 << sel.size {
                    for _ in 0..16 {
                        let mut data: Vec<u8> = (0..PADDED_LEN).map(|_| next() as u8).collect();
                        sel.write_bits(&mut data, v);
                        let (mut got, mut want) = (Vec::new(), Vec::new());
                        let g = db.decode_multiplexed(mi, &data, |si, value, raw| {
                            got.push((si, value.to_bits(), raw))
                        });
                        let w = decode_multiplexed::<256>(msg, &data, |si, value, raw| {
                            want.push((si, value.to_bits(), raw))
                        });
                        assert_eq!((g, &got), (w, &want), "{path:?} {} page {v}", msg.name);
                        undecodable += usize::from(w.is_err());
                        values += want.len();
                    }
                }
            }
        }
        assert!(tables >= 5, "{tables} messages with a page table");
        assert!(
            undecodable > 0 && values > 1000,
            "{undecodable} undecodable, {values} values"
        );
    }
}
